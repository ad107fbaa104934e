"""Synthesis throughput of this checkout against an earlier revision, side by side in one run.

    python benchmarks/synthesis_revisions.py --baseline-rev REV [--hand dlr_hit2]
        [--objects household] [--preset quick] [--objects-limit N] [--keep DIR]

Both arms run `nicag data make --preset PRESET --workers 1` at the same time, one process
each (so each has one of the machine's cores and both see the same load): the baseline from
`git archive REV` unpacked in a temporary folder, this checkout from its own files, with
the same Python and packages. Each arm's CPU time is its process tree's user + system
time (os.wait4, so the worker's time is counted); its kept grasps and skipped objects come
from the dataset manifest it wrote. Each arm is judged by its own revision's success test
and preset, as a user of that revision would have got it. Prints a markdown section for
benchmarks/README.md.
"""

from __future__ import annotations

from _machine import cpu_name  # benchmarks/_machine.py, beside this script
import argparse
import datetime
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def unpack_revision(rev: str, into: Path) -> str:
    """The files of `rev` unpacked under `into`; returns the revision's short hash."""
    short = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", rev], check=True,
                           capture_output=True, text=True).stdout.strip()
    archive = into / "rev.tar"
    subprocess.run(["git", "-C", str(REPO), "archive", "--format=tar", "-o", str(archive), rev], check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(into / "tree", filter="data")
    archive.unlink()
    return short


def start_arm(source: Path, out: Path, args) -> subprocess.Popen:
    """`nicag data make` from the package under `source`, one worker, quiet."""
    command = [sys.executable, "-m", "nicag", "data", "make", "--hand", args.hand, "--objects", args.objects,
               "--preset", args.preset, "--out", str(out), "--workers", "1", "--quiet"]
    if args.objects_limit:
        command += ["--objects-limit", str(args.objects_limit)]
    env = dict(os.environ, PYTHONPATH=str(source))
    log = open(out.parent / f"{out.name}.log", "w")
    return subprocess.Popen(command, cwd=str(out.parent), env=env, stdout=log, stderr=subprocess.STDOUT)


def wait_arms(processes: dict) -> dict:
    """{arm: (returncode, cpu seconds, wall seconds)} as each arm's process ends."""
    start, pending, done = time.perf_counter(), {p.pid: arm for arm, p in processes.items()}, {}
    while pending:
        pid, status, usage = os.wait4(-1, 0)
        if pid in pending:
            done[pending.pop(pid)] = (os.waitstatus_to_exitcode(status), usage.ru_utime + usage.ru_stime,
                                      time.perf_counter() - start)
    for arm, process in processes.items():
        process.returncode = done[arm][0]
    return done


def manifest_figures(folder: Path) -> dict:
    manifest = json.loads((folder / "manifest.json").read_text())
    kept = manifest["experiences"]
    skipped = manifest.get("skipped", [])
    return {"objects_kept": len(kept), "objects_tried": len(kept) + len(skipped),
            "grasps": sum(int(e["grasps"]) for e in kept),
            "worker_seconds": sum(float(e.get("seconds", 0.0)) for e in kept + skipped),
            "skipped_seconds": sum(float(e.get("seconds", 0.0)) for e in skipped),
            "skipped": [e["name"] for e in skipped]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline-rev", required=True, help="the git revision to compare with")
    parser.add_argument("--hand", default="dlr_hit2")
    parser.add_argument("--objects", default="household")
    parser.add_argument("--preset", default="quick")
    parser.add_argument("--objects-limit", type=int, default=None)
    parser.add_argument("--keep", metavar="DIR", help="keep both datasets and logs in DIR")
    args = parser.parse_args(argv)

    work = Path(tempfile.mkdtemp(prefix="nicag_synth_revs_"))
    try:
        short = unpack_revision(args.baseline_rev, work)
        head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], check=True,
                              capture_output=True, text=True).stdout.strip()
        arms = {"baseline": (work / "tree", work / "baseline"), "this checkout": (REPO, work / "current")}
        processes = {arm: start_arm(source, out, args) for arm, (source, out) in arms.items()}
        results = wait_arms(processes)
        figures = {}
        for arm, (source, out) in arms.items():
            code, cpu, wall = results[arm]
            if code != 0:
                print((out.parent / f"{out.name}.log").read_text()[-3000:], file=sys.stderr)
                raise SystemExit(f"{arm}: nicag data make exited {code}")
            figures[arm] = manifest_figures(out) | {"cpu_seconds": cpu, "wall_seconds": wall}
        if args.keep:
            keep = Path(args.keep)
            keep.mkdir(parents=True, exist_ok=True)
            for arm, (_, out) in arms.items():
                shutil.copytree(out, keep / out.name, dirs_exist_ok=True)
                shutil.copy(out.parent / f"{out.name}.log", keep / f"{out.name}.log")
    finally:
        shutil.rmtree(work, ignore_errors=True)

    base = figures["baseline"]
    rate = {arm: f["grasps"] / max(f["cpu_seconds"], 1e-9) for arm, f in figures.items()}
    print(f"### {datetime.date.today()}, {cpu_name()}, {os.cpu_count()} cores, both arms at once (one process each)\n")
    print(f"`python benchmarks/synthesis_revisions.py --baseline-rev {args.baseline_rev}` ({args.hand}, "
          f"{args.objects}, preset {args.preset}{', ' + str(args.objects_limit) + ' objects' if args.objects_limit else ''})\n")
    print("| arm | revision | objects kept / tried | kept grasps | CPU s | kept grasps per CPU s | "
          "worker s per kept grasp | worker s on skipped objects | wall | vs baseline |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for arm, f in figures.items():
        rev = short if arm == "baseline" else head
        print(f"| {arm} | {rev} | {f['objects_kept']} / {f['objects_tried']} | {f['grasps']:,} | "
              f"{f['cpu_seconds']:,.0f} | {rate[arm]:.3f} | {f['worker_seconds'] / max(f['grasps'], 1):.2f} | "
              f"{f['skipped_seconds']:,.0f} | {f['wall_seconds'] / 60:.1f} min | {rate[arm] / rate['baseline']:.2f}x |")
    for arm, f in figures.items():
        if f["skipped"]:
            print(f"\n{arm} skipped: {', '.join(f['skipped'])}")
    if not base["grasps"]:
        print("\nThe baseline kept no grasps: no ratio.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
