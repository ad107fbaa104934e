"""Where the `optimize` synthesizer starts its poses: the uniform start beside the start
that turns the open grip across a side the hand spans (and centres half the poses' grip
on the object), on the same objects, seeds and budget, in one run.

    python benchmarks/synthesis_starts.py [--objects household/box_00 ...] [--grasps 100]
                                          [--budget 1024] [--reach-from 128] [--out results.json]

Each object is synthesized alone in this process by `GraspOptimizer` with the quick data
preset's budget (`--budget` poses at most, the goal judged out of reach from
`--reach-from` poses on), once per start:

- uniform: `direction_draws=1, centred_share=0` (the start before the grip was fitted);
- fitted: the shipped defaults (`direction_draws=8, centred_share=0.5`).

Columns: grasps kept (each holds under the synthesizer's success test), poses spent, CPU
seconds of this process, kept grasps per CPU second, the most common rejections. The
default objects are the household set's boxes and cylinders (the quick preset skipped
them all) with a sphere and a bottle as controls.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from _machine import cpu_name  # noqa: E402  (benchmarks/_machine.py, beside this script)

STARTS = {"uniform": {"direction_draws": 1, "centred_share": 0.0}, "fitted": {}}
DEFAULT_OBJECTS = ("household/box_00", "household/box_01", "household/box_02", "household/cylinder_00",
                   "household/cylinder_01", "household/cylinder_02", "household/sphere_00", "household/bottle_00")


def synthesize(hand, obj, start: str, grasps: int, budget: int, reach_from: int, seed: int) -> dict:
    from nicag.data.optimize import GraspOptimizer, OptimizeConfig

    config = OptimizeConfig(max_attempts=budget, give_up_after=reach_from, **STARTS[start])
    cpu = time.process_time()
    result = GraspOptimizer(hand, config).synthesize(obj, grasps, seed=seed, progress=False, required=grasps)
    cpu = time.process_time() - cpu
    common = sorted(result.rejections.items(), key=lambda kv: -kv[1])[:3]
    return {"object": obj.name, "start": start, "grasps": len(result), "attempts": result.attempts, "cpu_s": cpu,
            "grasps_per_cpu_s": len(result) / cpu, "stopped": result.stopped, "rejections": dict(common),
            "extents_cm": [round(100 * float(x), 1) for x in obj.extents]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", nargs="+", default=list(DEFAULT_OBJECTS))
    parser.add_argument("--hand", default="dlr_hit2")
    parser.add_argument("--grasps", type=int, default=100)
    parser.add_argument("--budget", type=int, default=1024)
    parser.add_argument("--reach-from", type=int, default=128)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out")
    args = parser.parse_args()

    import torch

    from nicag.hand import load_hand
    from nicag.objects import load_object

    torch.set_num_threads(1)
    hand = load_hand(args.hand)
    rows = []
    print("| object | extents (cm) | start | kept | poses | CPU-s | kept / CPU-s | stopped | most common rejections |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in args.objects:
        obj = load_object(name)
        obj.convex_parts()  # the decomposition outside the timing (cached on disk)
        for start in STARTS:
            row = synthesize(hand, obj, start, args.grasps, args.budget, args.reach_from, args.seed)
            rows.append(row)
            reasons = ", ".join(f"{k} {v}" for k, v in row["rejections"].items())
            print(f"| {name} | {' x '.join(str(x) for x in row['extents_cm'])} | {start} | {row['grasps']} | "
                  f"{row['attempts']} | {row['cpu_s']:.0f} | {row['grasps_per_cpu_s']:.2f} | {row['stopped']} | "
                  f"{reasons} |", flush=True)
    for start in STARTS:
        mine = [r for r in rows if r["start"] == start]
        kept, cpu = sum(r["grasps"] for r in mine), sum(r["cpu_s"] for r in mine)
        print(f"{start}: {kept} grasps in {cpu:.0f} CPU-s ({kept / cpu:.2f} per CPU-s), "
              f"{sum(r['grasps'] >= args.grasps for r in mine)} of {len(mine)} objects reach {args.grasps}")
    if args.out:
        Path(args.out).write_text(json.dumps({"date": datetime.date.today().isoformat(), "machine": cpu_name(),
                                              "args": vars(args), "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
