"""Scale-out: synthesis and simulation throughput on local processes and on Ray, with 1
and 2 workers, measured side by side in one run, and Ray's overhead against local
processes for the same work.

    python benchmarks/scaling.py [--objects 4] [--grasps 6] [--sim-grasps 48] [--data DIR]

(a) Task overhead: 200 tasks that do nothing, on each backend with 2 workers (ms per
    task), and what starting each backend costs (a pool of spawned processes; a local Ray
    instance of 2 CPUs, joined by every Ray run below).
(b) Synthesis: `make_dataset` of the first --objects household objects (each object one
    task), --grasps grasps each, with the quick preset's synthesizer settings: wall time,
    candidates simulated per second and kept grasps per second. Every run must give the
    same dataset (the sha256 of every experience file), and the script says whether it did.
(c) Simulation: the headline success test of --sim-grasps grasps in chunks of 8: held
    grasps from the first experience of --data (a `nicag data make` folder; the quick
    preset's if given), else grasps at random wrist poses. Grasps per second; the same
    verdicts on every run.
(d) The paper preset (278 objects x 3600 grasps) extrapolated from (b)'s CPU-seconds per
    kept grasp and, with --data, from that dataset's own record of its synthesis: an
    extrapolation, labelled as one, on N machines of C cores at (b)'s measured 2-worker
    efficiency.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("OMP_NUM_THREADS", "1")

PAPER_OBJECTS, PAPER_GRASPS = 278, 3600


def noop(x):
    return x


def task_overhead(backend_name: str, n: int = 200) -> tuple[float, float]:
    """(seconds to start the backend with 2 workers, ms per no-op task once started)."""
    from nicag.execution import make_backend

    start = time.perf_counter()
    with make_backend(backend_name, workers=2) as backend:
        backend.submit(noop, 0).result()  # the workers are up
        started = time.perf_counter() - start
        t0 = time.perf_counter()
        futures = [backend.submit(noop, k) for k in range(n)]
        assert [f.result() for f in futures] == list(range(n))
        per_task = (time.perf_counter() - t0) / n * 1000
    return started, per_task


@contextmanager
def _fresh(backend_name: str):
    """For Ray: a new local instance around the block, so no run finds workers another warmed."""
    if backend_name != "ray":
        yield
        return
    import ray

    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR")
    try:
        yield
    finally:
        ray.shutdown()


def synthesis(objects, grasps: int, workers: int, backend_name: str) -> dict:
    from nicag.data.make import make_dataset

    folder = Path(tempfile.mkdtemp(prefix="nicag_scaling_"))
    try:
        start = time.perf_counter()
        dataset = make_dataset(folder / "d", "dlr_hit2", objects, objects_limit=len(objects), grasps=grasps,
                               min_grasps=1, workers=workers, execution=backend_name, progress=False)
        wall = time.perf_counter() - start
        manifest = dataset.manifest
        records = manifest["experiences"] + manifest["skipped"]
        return {"wall": wall, "attempts": sum(r["attempts"] for r in records),
                "grasps": sum(r.get("grasps", 0) for r in manifest["experiences"]),
                "cpu": sum(r["seconds"] for r in records), "longest": max(r["seconds"] for r in records),
                "digest": [(e["name"], e["sha256"]) for e in manifest["experiences"]]}
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def simulation(simulator, grasps, workers: int, backend_name: str) -> dict:
    start = time.perf_counter()
    results = simulator.evaluate(grasps, workers=workers, execution=backend_name, chunk_size=8)
    wall = time.perf_counter() - start
    return {"wall": wall, "held": sum(r.success for r in results), "verdicts": [(r.success, r.reason) for r in results]}


def sim_grasps(data: str | None, n: int):
    import torch

    import nicag
    from nicag.evaluate import random_wrist_grasps
    from nicag.grasp import Grasp
    from nicag.objects import load_object_set

    hand = nicag.load_hand("dlr_hit2")
    if data:
        from nicag.data.storage import open_dataset

        dataset = open_dataset(data)
        experience = dataset.experience(dataset.names[0])
        g = experience.grasps
        repeat = torch.arange(n) % len(g)  # the held grasps over again when n is more than there are
        grasps = Grasp(g.t[repeat], g.q[repeat], g.theta[repeat])
        return hand, experience.object(), grasps, (f"{n} held grasps of {experience.name} from {data} (its "
                                                   f"{len(g)} grasps, repeated)")
    obj = load_object_set("household")["cylinder_00"]
    return hand, obj, random_wrist_grasps(hand, obj, n, seed=0), f"{n} grasps at random wrist poses on {obj.name}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=4)
    parser.add_argument("--grasps", type=int, default=6)
    parser.add_argument("--sim-grasps", type=int, default=48)
    parser.add_argument("--data", help="a dataset folder: its first experience's grasps are simulated, its record extrapolated")
    parser.add_argument("--parts", default="abcd", help="which parts to run (default abcd; d needs b)")
    args = parser.parse_args()

    import ray
    import torch

    import nicag
    from _machine import cpu_name

    print(f"# {cpu_name()}, {os.cpu_count()} CPU cores, Python {sys.version.split()[0]}, torch {torch.__version__}, "
          f"ray {ray.__version__}, nicag {nicag.__version__}")
    if "a" in args.parts:
        overheads()
    if "b" in args.parts:
        runs = synthesis_part(args)
    if "c" in args.parts:
        simulation_part(args)
    if "b" in args.parts and "d" in args.parts:
        extrapolation(args, runs)


def overheads() -> None:
    print("\n## (a) task overhead, 2 workers")
    print(f"{'backend':<8}{'start (s)':>11}{'ms per task':>13}")
    for name in ("local", "ray"):
        started, per_task = task_overhead(name)
        print(f"{name:<8}{started:>11.2f}{per_task:>13.2f}")


def synthesis_part(args) -> dict:
    from nicag.objects import load_object_set

    print("\nevery Ray run below starts its own local Ray instance of 2 CPUs first (its start is not in the wall "
          "time; its workers start cold, as local processes do) and stops it after")

    household = load_object_set("household")
    objects = [household[name] for name in household.names()[: args.objects]]
    print(f"\n## (b) synthesis: {len(objects)} household objects ({', '.join(o.name for o in objects)}), "
          f"{args.grasps} grasps each, the quick preset's optimize settings")
    print(f"{'backend':<8}{'workers':>8}{'wall (s)':>10}{'candidates/s':>14}{'grasps/s':>10}{'speed-up':>10}"
          f"{'Ray / local':>13}{'task-s':>8}{'longest task (s)':>18}")
    runs = {}
    for workers in (1, 2):
        for name in ("local", "ray"):
            with _fresh(name):
                runs[name, workers] = r = synthesis(objects, args.grasps, workers, name)
            speedup = runs[name, 1]["wall"] / r["wall"]
            ratio = f"{r['wall'] / runs['local', workers]['wall']:.3f}" if name == "ray" else "-"
            print(f"{name:<8}{workers:>8}{r['wall']:>10.1f}{r['attempts'] / r['wall']:>14.2f}"
                  f"{r['grasps'] / r['wall']:>10.3f}{speedup:>10.2f}{ratio:>13}{r['cpu']:>8.0f}{r['longest']:>18.1f}")
    print("task-s: the tasks' own seconds summed; with 2 workers the wall time cannot fall below the longest task")
    same = len({json.dumps(r["digest"]) for r in runs.values()}) == 1
    print(f"the same dataset (every experience file's sha256) from all {len(runs)} runs: {'yes' if same else 'NO'}")
    return runs


def simulation_part(args) -> None:
    from nicag.sim.simulator import GraspSimulator

    hand, obj, grasps, what = sim_grasps(args.data, args.sim_grasps)
    simulator = GraspSimulator(hand, obj)
    print(f"\n## (c) simulation, the headline success test: {what}, chunks of 8")
    print(f"{'backend':<8}{'workers':>8}{'wall (s)':>10}{'grasps/s':>10}{'speed-up':>10}{'Ray / local':>13}")
    sims = {}
    for workers in (1, 2):
        for name in ("local", "ray"):
            with _fresh(name):
                sims[name, workers] = s = simulation(simulator, grasps, workers, name)
            speedup = sims[name, 1]["wall"] / s["wall"]
            ratio = f"{s['wall'] / sims['local', workers]['wall']:.3f}" if name == "ray" else "-"
            print(f"{name:<8}{workers:>8}{s['wall']:>10.1f}{len(grasps) / s['wall']:>10.2f}{speedup:>10.2f}{ratio:>13}")
    alone = simulator.evaluate(grasps)
    same = all(s["verdicts"] == [(r.success, r.reason) for r in alone] for s in sims.values())
    print(f"held {sims['local', 1]['held']} of {len(grasps)}; the same verdicts as one simulator's on every run: "
          f"{'yes' if same else 'NO'}")
    print("with 1 local worker the grasps are judged here, by a simulator already built; each other worker first "
          "imports nicag and builds its own (scene, contact evaluator): a fixed cost per worker in the wall time")


def extrapolation(args, runs) -> None:
    print(f"\n## (d) EXTRAPOLATION to the paper preset ({PAPER_OBJECTS} objects x {PAPER_GRASPS} grasps = "
          f"{PAPER_OBJECTS * PAPER_GRASPS:,} grasps): an estimate, not a measurement")
    one = runs["local", 1]
    efficiency = runs["local", 1]["wall"] / runs["local", 2]["wall"] / 2
    per_candidate = one["cpu"] / max(one["attempts"], 1)
    print(f"2-worker efficiency measured in (b): {efficiency:.2f}; CPU-s per candidate in (b): {per_candidate:.3f}")
    sources = []
    if args.data:
        from nicag.data.storage import open_dataset

        m = open_dataset(args.data).manifest
        records = m["experiences"] + m["skipped"]
        kept = max(sum(e["grasps"] for e in m["experiences"]), 1)
        candidates = sum(r["attempts"] for r in records) / kept
        sources.append((f"{args.data}'s own record", sum(r["seconds"] for r in records) / kept))
        sources.append((f"(b)'s rate x {candidates:.2f} candidates per grasp", per_candidate * candidates))
    else:
        print("give --data DIR (a dataset made with the preset) for candidates per kept grasp: (b) keeps too few "
              "grasps per object to say")
    total_grasps = PAPER_OBJECTS * PAPER_GRASPS
    print(f"{'CPU-s per kept grasp from':<46}{'CPU-s':>7}{'CPU-hours':>11}  hours on N machines x C cores")
    for label, per_grasp in sources:
        hours = per_grasp * total_grasps / 3600
        cells = [f"{n} x {c}: {hours / (n * c * efficiency):.1f}" for n, c in ((1, 2), (1, 32), (8, 32), (32, 32))]
        print(f"{label:<46}{per_grasp:>7.2f}{hours:>11.0f}  " + ", ".join(cells))


if __name__ == "__main__":
    main()
