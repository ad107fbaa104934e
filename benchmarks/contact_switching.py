"""Contact switching in synthesis: the `optimize` synthesizer with the pads drawn at the
start fixed (`switch_contacts=0`, every dataset before 2026-12-25) beside the shipped
default (pads offered in turn during the annealing), on the same hand, objects, seeds and
budget, in one run.

    python benchmarks/contact_switching.py [--hand dlr_hit2|URDF] [--objects household/mug_00 ...]
                                           [--grasps 100] [--preset-budget run|data] [--seed 0]

Each object is synthesized alone in this process by `GraspOptimizer` under the budget of
`nicag run`'s quick preset (`--preset-budget run`: batches of 64, 512 poses at most, out of
reach judged from 64 on) or of `nicag data make --preset quick` (`data`: 128, 1024, 128).
Columns: grasps kept (each holds under the synthesizer's success test), poses spent, poses
simulated, CPU seconds of this process, kept grasps per CPU second, the most common
rejections.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from _machine import cpu_name  # noqa: E402  (benchmarks/_machine.py, beside this script)

ARMS = {"fixed pads": {"switch_contacts": 0.0}, "switching (default)": {}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hand", default="dlr_hit2", help="a registered hand or a URDF file")
    parser.add_argument("--objects", nargs="+", default=["household/mug_00", "household/box_00"])
    parser.add_argument("--grasps", type=int, default=100)
    parser.add_argument("--preset-budget", choices=("run", "data"), default="run")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    import torch

    from nicag.data.make import synthesis_config
    from nicag.data.optimize import GraspOptimizer
    from nicag.hand import load_hand
    from nicag.objects import load_object
    from nicag.run.presets import RUN_PRESETS

    torch.set_num_threads(1)
    hand = load_hand(args.hand)
    base = RUN_PRESETS["quick"].optimize if args.preset_budget == "run" else synthesis_config("quick")
    print(f"hand {hand.spec.name}; {cpu_name()}; budget of the {args.preset_budget} quick preset "
          f"({base.batch_size} a batch, at most {base.max_attempts} poses, reach judged from {base.give_up_after})")
    print("| object | pads | kept | poses | simulated | CPU-s | kept / CPU-s | stopped | most common rejections |")
    print("|---|---|---:|---:|---:|---:|---:|---|---|")
    totals = {arm: [0, 0.0] for arm in ARMS}
    for name in args.objects:
        obj = load_object(name)
        obj.convex_parts()  # the decomposition outside the timing (cached on disk)
        for arm, changes in ARMS.items():
            cpu = time.process_time()
            result = GraspOptimizer(hand, base.replace(**changes)).synthesize(obj, args.grasps, seed=args.seed,
                                                                            progress=False)
            cpu = time.process_time() - cpu
            totals[arm][0] += len(result)
            totals[arm][1] += cpu
            common = ", ".join(f"{k} {v}" for k, v in sorted(result.rejections.items(), key=lambda kv: -kv[1])[:3])
            print(f"| {name} | {arm} | {len(result)} | {result.attempts} | {result.simulated} | {cpu:.1f} | "
                  f"{len(result) / cpu:.3f} | {result.stopped} | {common} |", flush=True)
    for arm, (kept, cpu) in totals.items():
        print(f"{arm}: {kept} grasps in {cpu:.1f} CPU-s, {kept / max(cpu, 1e-9):.3f} kept per CPU-s")


if __name__ == "__main__":
    main()
