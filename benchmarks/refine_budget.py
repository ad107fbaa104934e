"""Does a longer or bolder refinement hold more grasps? One model's own grasps on a
dataset's objects, refined with each budget named, every set judged by the headline test.

    python benchmarks/refine_budget.py --data DATA --model MODEL.pt [-n 10] [--budgets 150:0.5 400:0.5 150:1.0]

A budget is STEPS:STEP, the annealing steps of `nicag.refine.refine_grasps` and their
size as a share of the synthesizer's (the default is 150:0.5). The own grasps are drawn
once (`generate_grasps`, seed 0) and refined from the same start for every budget; the
refinement's CPU seconds are printed beside each row.
"""

from __future__ import annotations

import argparse
import time

import torch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--model", required=True)
    parser.add_argument("-n", type=int, default=10, help="grasps per object")
    parser.add_argument("--budgets", nargs="+", default=["150:0.5", "400:0.5", "150:1.0"], metavar="STEPS:STEP")
    args = parser.parse_args()

    from nicag.data.storage import open_dataset
    from nicag.evaluate import evaluate_grasps, summarize
    from nicag.model import load_checkpoint
    from nicag.model.generate import generate_grasps
    from nicag.refine import refine_grasps
    from nicag.sim import with_rules

    dataset = open_dataset(args.data)
    model = load_checkpoint(args.model)
    sim_config = with_rules(dataset.sim_config(), "headline")
    hand = dataset.hand()
    objects = [dataset.experience(name).object() for name in dataset.order]
    own = [generate_grasps(model, obj, n=args.n, seed=0) for obj in objects]

    def judged(grasp_sets):
        return summarize([evaluate_grasps(hand, obj, g, sim_config=sim_config) for obj, g in zip(objects, grasp_sets)])

    print(f"| refinement | SR | paper reading | start depth (cm) | refinement CPU-s |\n|---|---:|---:|---:|---:|")
    s = judged(own)
    print(f"| own grasps, not refined | {100 * s['success_rate']:.1f}% | {100 * s['paper_success_rate']:.1f}% "
          f"| {s['penetration_depth_cm']:.2f} | |", flush=True)
    for budget in args.budgets:
        steps, step = budget.split(":")
        start = time.process_time()
        refined = [refine_grasps(hand, obj, g, steps=int(steps), step=float(step), seed=k)
                   for k, (obj, g) in enumerate(zip(objects, own))]
        seconds = time.process_time() - start
        s = judged(refined)
        print(f"| {steps} steps at {step} | {100 * s['success_rate']:.1f}% | {100 * s['paper_success_rate']:.1f}% "
              f"| {s['penetration_depth_cm']:.2f} | {seconds:.0f} |", flush=True)


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
