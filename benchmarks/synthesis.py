"""Grasp synthesis speed: kept grasps per CPU second and acceptance on household and
adversarial objects, scaling from 1 to 2 processes, and the quick preset end to end.

    python benchmarks/synthesis.py [--hand dlr_hit2] [--synthesizer sample_and_close|optimize]
                                   [--test default|paper] [--budget N] [--objects 6] [--grasps 100]
                                   [--skip-scaling] [--skip-quick] [--out results.json]
                                   [--baseline KEY=VALUE ...]

Rates: each object alone in this process (the synthesizer's `synthesize`), CPU seconds of
this process, judged by the default success test or a named SimConfig preset. Scaling: `make_dataset` over the same household objects with 1 and with 2
worker processes, wall clock. Quick preset: `make_dataset(..., preset="quick")` from an
empty folder, wall clock (convex decompositions cached on disk beforehand are reused).
Prints a markdown section for benchmarks/README.md.

--baseline KEY=VALUE ... [--set KEY=VALUE ...] (config fields of the synthesizer, e.g.
`max_pad_distance=0.01`, a looser contact rule): the rates are measured for
the defaults and for that baseline, object by object in turn in this one process, and
printed side by side; --set changes fields for both; scaling and the quick preset are
skipped.
"""

from __future__ import annotations

from _machine import cpu_name  # benchmarks/_machine.py, beside this script
import argparse
import datetime
import json
import os
import platform
import tempfile
import time
from pathlib import Path


def synthesizer_for(hand, name: str, test: str, budget: int | None, overrides: dict | None = None):
    """The synthesizer `name` judging by the success test `test` ("default" or a SimConfig
    preset), with config fields `overrides` changed."""
    import dataclasses

    from nicag import plugins
    from nicag.sim import SimConfig

    factory = plugins.load(plugins.SYNTHESIZERS, name)
    default = SimConfig()
    chosen = default if test == "default" else SimConfig.preset(test)
    sim = {f.name: getattr(chosen, f.name) for f in dataclasses.fields(SimConfig)
           if getattr(chosen, f.name) != getattr(default, f.name)}
    changes = {"sim": sim} | ({"max_attempts": budget} if budget else {}) | dict(overrides or {})
    return factory(hand, factory.config_class().replace(**changes))


def palm_spread(hand, grasps) -> dict:
    """Shares of kept grasps with the palm up (< 45 degrees from +z), sideways, down (> 135)."""
    from nicag.data.hand_frames import hand_frames, palm_angles

    angles = palm_angles(hand_frames(hand), grasps.q.numpy()) if len(grasps) else []
    n = max(1, len(angles))
    return {"up": int(sum(a < 45 for a in angles)), "sideways": int(sum(45 <= a <= 135 for a in angles)),
            "down": int(sum(a > 135 for a in angles)), "n": len(angles), "of": n}


def rates(hand, set_name: str, count: int, grasps: int, synthesizer_name: str = "sample_and_close",
          test: str = "default", budget: int | None = None) -> list[dict]:
    from nicag.objects import load_object_set

    synthesizer = synthesizer_for(hand, synthesizer_name, test, budget)
    rows = []
    objects = load_object_set(set_name)
    for k in range(min(count, len(objects))):
        obj = objects[k]
        obj.convex_parts()  # decomposition outside the timing (cached on disk after the first run)
        cpu, wall = time.process_time(), time.perf_counter()
        result = synthesizer.synthesize(obj, grasps, seed=k, progress=False)
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        rows.append({"object": obj.name, "grasps": len(result), "attempts": result.attempts,
                     "simulated": result.simulated, "cpu_s": cpu, "wall_s": wall,
                     "grasps_per_cpu_s": len(result) / cpu, "acceptance": result.acceptance,
                     "simulated_acceptance": result.simulated_acceptance, "palm": palm_spread(hand, result.grasps),
                     "stopped": result.stopped})
        print(f"{obj.name:<28} {len(result):>4} grasps {result.attempts:>6} candidates "
              f"{len(result) / cpu:6.2f} grasps/CPU-s  accept {result.acceptance:6.1%}", flush=True)
    return rows


def _rate(synthesizer, obj, grasps: int, seed: int) -> dict:
    cpu = time.process_time()
    result = synthesizer.synthesize(obj, grasps, seed=seed, progress=False)
    cpu = time.process_time() - cpu
    return {"grasps": len(result), "attempts": result.attempts, "simulated": result.simulated, "cpu_s": cpu,
            "stopped": result.stopped, "rejections": result.rejections}


def compare_rates(hand, set_name: str, count: int, grasps: int, name: str, test: str, budget: int | None,
                  baseline: dict, common: dict) -> list[dict]:
    """Per object: the defaults' and the baseline's kept grasps, candidates, CPU seconds."""
    from nicag.objects import load_object_set

    pair = {"defaults": synthesizer_for(hand, name, test, budget, common),
            "baseline": synthesizer_for(hand, name, test, budget, common | baseline)}
    rows = []
    objects = load_object_set(set_name)
    for k in range(min(count, len(objects))):
        obj = objects[k]
        obj.convex_parts()
        row = {"object": obj.name} | {label: _rate(s, obj, grasps, k) for label, s in pair.items()}
        rows.append(row)
        print(f"{obj.name:<28} " + "  ".join(f"{label} {r['grasps']:>4} grasps {r['attempts']:>5} candidates "
                                              f"{r['grasps'] / r['cpu_s']:5.2f}/CPU-s"
                                              for label, r in ((lb, row[lb]) for lb in pair)), flush=True)
    return rows


def compare_markdown(rows: list[dict], baseline: dict, header: str) -> str:
    given = " ".join(f"{k}={v}" for k, v in baseline.items())
    lines = [header, "", f"Defaults against the baseline `{given}`, the same objects and seeds, in turn in one process.", "",
             "| object | grasps (defaults / baseline) | candidates | CPU s | grasps / CPU-s |",
             "|---|---:|---:|---:|---:|"]

    def cell(key, fmt="{}"):
        return lambda r: f"{fmt.format(r['defaults'][key])} / {fmt.format(r['baseline'][key])}"

    for r in rows:
        lines.append(f"| {r['object']} | {cell('grasps')(r)} | {cell('attempts')(r)} | {cell('cpu_s', '{:.0f}')(r)} | "
                     f"{r['defaults']['grasps'] / r['defaults']['cpu_s']:.2f} / {r['baseline']['grasps'] / r['baseline']['cpu_s']:.2f} |")
    total = {label: {k: sum(r[label][k] for r in rows) for k in ("grasps", "attempts", "cpu_s")} for label in ("defaults", "baseline")}
    lines.append(f"| **all** | {total['defaults']['grasps']} / {total['baseline']['grasps']} | "
                 f"{total['defaults']['attempts']} / {total['baseline']['attempts']} | "
                 f"{total['defaults']['cpu_s']:.0f} / {total['baseline']['cpu_s']:.0f} | "
                 f"**{total['defaults']['grasps'] / total['defaults']['cpu_s']:.2f} / "
                 f"{total['baseline']['grasps'] / total['baseline']['cpu_s']:.2f}** |")
    return "\n".join(lines) + "\n"


def _overrides(pairs: list[str]) -> dict:
    """{field: value} from KEY=VALUE strings (numbers as numbers, anything else as text)."""
    out = {}
    for pair in pairs:
        key, _, value = pair.partition("=")
        for kind in (int, float, str):
            try:
                out[key] = kind(value)
                break
            except ValueError:
                continue
    return out


def scaling(hand, objects: int, grasps: int) -> list[dict]:
    from nicag.data.make import make_dataset

    rows = []
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            dataset = make_dataset(Path(tmp) / "d", hand, "household", objects_limit=objects, grasps=grasps,
                                   min_grasps=1, workers=workers, progress=False)
            wall = time.perf_counter() - start
            total = dataset.summary()["grasps"]
        rows.append({"workers": workers, "objects": len(dataset), "grasps": total, "wall_s": wall,
                     "grasps_per_s": total / wall, "load": os.getloadavg()[0]})
        print(f"{workers} worker(s): {total} grasps on {len(dataset)} objects in {wall:.1f} s", flush=True)
    return rows


def quick_preset(hand) -> dict:
    from nicag.data.make import make_dataset

    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        dataset = make_dataset(Path(tmp) / "quick", hand, "household", preset="quick", progress=False,
                               log=lambda message: print("  " + message, flush=True))
        wall = time.perf_counter() - start
        summary = dataset.summary()
        grasps = [dataset.entry(n)["grasps"] for n in dataset.names]
        attempts = sum(e["attempts"] for e in dataset.manifest["experiences"]) + sum(
            s.get("attempts", 0) for s in dataset.manifest["skipped"])
    row = {"wall_s": wall, "load": os.getloadavg()[1], "objects": summary["experiences"], "grasps": summary["grasps"],
           "min_grasps_per_object": min(grasps) if grasps else 0, "skipped": summary["skipped"],
           "candidates": attempts, "workers": os.cpu_count()}
    print(f"quick preset: {row['objects']} objects, {row['grasps']} grasps, {row['skipped']} skipped, "
          f"{wall:.0f} s", flush=True)
    return row


def markdown(results: dict) -> str:
    lines = [f"### {results['date']}, {results['machine']}", "",
             f"`python benchmarks/synthesis.py --synthesizer {results['synthesizer']} --test {results['test']} "
             f"--objects {results['objects']} --grasps {results['grasps']}`", "",
             f"Synthesizer `{results['synthesizer']}`, success test `{results['test']}` "
             f"(six gravity directions: {results['six_directions']}), one object at a time in one process; "
             "rates per CPU second; palm up / sideways / down: the palm's approach axis within 45 degrees of "
             "+z, between, beyond 135.", "",
             "| object | grasps | candidates | simulated | grasps / CPU-s | acceptance | per simulated | palm up / side / down |",
             "|---|---:|---:|---:|---:|---:|---:|---|"]
    for set_name in ("household", "adversarial"):
        for r in results["rates"][set_name]:
            lines.append(f"| {r['object']} | {r['grasps']} | {r['attempts']} | {r['simulated']} | "
                         f"{r['grasps_per_cpu_s']:.2f} | {r['acceptance']:.1%} | {r['simulated_acceptance']:.1%} | "
                         f"{r['palm']['up']} / {r['palm']['sideways']} / {r['palm']['down']} |")
        rows = results["rates"][set_name]
        if rows:
            grasps = sum(r["grasps"] for r in rows)
            lines.append(f"| **{set_name}, all** | {grasps} | {sum(r['attempts'] for r in rows)} | "
                         f"{sum(r['simulated'] for r in rows)} | {grasps / sum(r['cpu_s'] for r in rows):.2f} | "
                         f"{grasps / sum(r['attempts'] for r in rows):.1%} | "
                         f"{grasps / max(1, sum(r['simulated'] for r in rows)):.1%} | "
                         + " / ".join(str(sum(r['palm'][k] for r in rows)) for k in ("up", "sideways", "down")) + " |")
    if results.get("scaling"):
        lines += ["", "| processes | objects | grasps | wall s | grasps / s | speedup | load average (1 min) after |",
                  "|---:|---:|---:|---:|---:|---:|---:|"]
        base = results["scaling"][0]["grasps_per_s"]
        for r in results["scaling"]:
            lines.append(f"| {r['workers']} | {r['objects']} | {r['grasps']} | {r['wall_s']:.1f} | "
                         f"{r['grasps_per_s']:.2f} | {r['grasps_per_s'] / base:.2f}x | {r.get('load', float('nan')):.1f} |")
    if results.get("quick"):
        q = results["quick"]
        lines += ["", f"Quick preset end to end (`nicag data make --preset quick`, {q['workers']} processes): "
                      f"{q['objects']} objects x at least {q['min_grasps_per_object']} grasps = {q['grasps']} grasps, "
                      f"{q['skipped']} objects skipped, {q['candidates']} candidates, **{q['wall_s']:.0f} s** "
                      f"(load average over 5 min: {q.get('load', float('nan')):.1f})."]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hand", default="dlr_hit2")
    parser.add_argument("--synthesizer", default="sample_and_close", help="a name in nicag.synthesizers")
    parser.add_argument("--test", default="default", help="success test: default (SimConfig()) or a preset name")
    parser.add_argument("--budget", type=int, help="candidates per object at most (the synthesizer's max_attempts)")
    parser.add_argument("--objects", type=int, default=6, help="household objects for the rates")
    parser.add_argument("--adversarial", type=int, help="adversarial objects for the rates (default: --objects)")
    parser.add_argument("--grasps", type=int, default=100, help="grasps per object for the rates")
    parser.add_argument("--scaling-objects", type=int, default=4)
    parser.add_argument("--scaling-grasps", type=int, default=40)
    parser.add_argument("--skip-rates", action="store_true")
    parser.add_argument("--skip-scaling", action="store_true")
    parser.add_argument("--skip-quick", action="store_true")
    parser.add_argument("--out", help="also write the figures as JSON here")
    parser.add_argument("--baseline", nargs="+", metavar="KEY=VALUE", help="compare the defaults with these config fields")
    parser.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE",
                        help="with --baseline: config fields changed for both (e.g. the quick preset's give_up_after=128)")
    args = parser.parse_args()

    import torch

    import nicag
    from nicag.sim import SimConfig

    torch.set_num_threads(1)
    hand = nicag.load_hand(args.hand)
    if args.baseline:
        baseline = _overrides(args.baseline)
        header = (f"### {datetime.date.today().isoformat()}, {cpu_name()}, {os.cpu_count()} CPU cores (shared)\n\n"
                  f"`python benchmarks/synthesis.py --hand {args.hand} --synthesizer {args.synthesizer} --objects {args.objects} "
                  f"--grasps {args.grasps}{f' --budget {args.budget}' if args.budget else ''} --baseline {' '.join(args.baseline)}"
                  f"{' --set ' + ' '.join(args.set) if args.set else ''}`")
        for set_name, count in (("household", args.objects), ("adversarial", args.adversarial or 0)):
            if count:
                rows = compare_rates(hand, set_name, count, args.grasps, args.synthesizer, args.test, args.budget, baseline,
                                     _overrides(args.set))
                print()
                print(compare_markdown(rows, baseline, header + f" ({set_name})"))
        return
    results = {
        "date": datetime.date.today().isoformat(),
        "machine": f"{cpu_name()}, {os.cpu_count()} CPU cores (shared), Python {platform.python_version()}",
        "objects": args.objects, "grasps": args.grasps, "synthesizer": args.synthesizer, "test": args.test,
        "six_directions": len(getattr(SimConfig() if args.test == "default" else SimConfig.preset(args.test),
                                      "gravity_directions", ())) == 6,
        "rates": {s: [] if args.skip_rates else rates(hand, s, n, args.grasps, args.synthesizer, args.test, args.budget)
                  for s, n in (("household", args.objects),
                               ("adversarial", args.objects if args.adversarial is None else args.adversarial))},
    }
    if not args.skip_scaling:
        results["scaling"] = scaling(hand, args.scaling_objects, args.scaling_grasps)
    if not args.skip_quick:
        results["quick"] = quick_preset(hand)
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=1))
    print()
    print(markdown(results))


if __name__ == "__main__":
    main()
