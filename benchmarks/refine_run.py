"""Refinement budgets on a finished run's model: its own grasps, refined with each number of
steps and candidates, and random wrists refined the same way, on the run's unseen objects
(and, with --seen K, the first K objects it learned), side by side in one run.

    python benchmarks/refine_run.py --run RUN [--hand URDF] [--steps 10 25 150] [--candidates 1 8]
                                    [-n 20] [--seen K]

Every set is judged by the headline test (`load_run(...).evaluate`). The model's grasps
are drawn as `Run.generate` draws them (seed 0); refined rows call
`Run.generate(..., refine=STEPS, candidates=C)`, random wrists `nicag.refine.refine_drawn`
over `nicag.evaluate.random_wrist_grasps` with the same steps and candidates. The run's
default is 150 steps and its preset's candidates (quick: 8). --hand: the URDF a run on a
hand given as a file was made with, where the run folder's record of it has moved.
"""

from __future__ import annotations

import argparse
import time

import torch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, help="a finished `nicag run` folder")
    parser.add_argument("--hand", help="the run's hand URDF, where its recorded path has moved")
    parser.add_argument("--steps", type=int, nargs="+", default=[10, 25, 150])
    parser.add_argument("--candidates", type=int, nargs="+", default=[1, 8])
    parser.add_argument("-n", type=int, default=20, help="grasps per object (default 20)")
    parser.add_argument("--seen", type=int, default=0, help="also judge the first K objects the run learned")
    args = parser.parse_args()
    if min(args.steps) < 1 or min(args.candidates) < 1 or args.n < 1:
        parser.error("--steps, --candidates and -n must be 1 or more")

    import json
    from pathlib import Path

    from nicag.evaluate import random_wrist_grasps
    from nicag.objects import load_object, load_object_set
    from nicag.run.inputs import UNSEEN_SEED
    from nicag.refine import refine_drawn
    from nicag.run import load_run

    run = load_run(args.run, hand=args.hand)
    config = json.loads((Path(args.run) / "config.json").read_text())
    summary = run.summary or {}
    learned = [row if isinstance(row, str) else row.get("object") for row in summary.get("experiences", [])]
    names = {"unseen": config.get("unseen", [])}
    if args.seen:
        names["seen"] = list(dict.fromkeys(learned))[: args.seen]
    # the run judged the adversarial set made with UNSEEN_SEED; a bare name gives seed 0's shape
    unseen_set = {o.name: o for o in load_object_set("adversarial", n=max(2, len(names["unseen"])), seed=UNSEEN_SEED)}
    hand = run.hand
    print(f"run {args.run}, hand {hand.spec.name}; {args.n} grasps an object; the headline test")
    print(f"{'split':<8}{'object':<26}{'grasps':<30}{'held':>7}{'seconds':>9}")
    totals: dict = {}
    for split, objects in names.items():
        for k, name in enumerate(objects):
            obj = unseen_set[name] if split == "unseen" and name in unseen_set else load_object(name)
            rows = [("own", lambda: run.generate(obj, args.n, seed=0))]
            for steps in args.steps:
                for c in args.candidates:
                    rows.append((f"refined {steps} steps, c{c}",
                                 lambda steps=steps, c=c: run.generate(obj, args.n, seed=0, refine=steps, candidates=c)))
                    rows.append((f"random wrists {steps} steps, c{c}",
                                 lambda steps=steps, c=c, k=k: refine_drawn(
                                     hand, obj, lambda m: random_wrist_grasps(hand, obj, m, seed=k), args.n,
                                     candidates=c, steps=steps, seed=k)))
            for label, make in rows:
                start = time.process_time()
                held = run.evaluate(obj, make()).success_rate
                totals.setdefault((split, label), []).append(held)
                print(f"{split:<8}{name:<26}{label:<30}{100 * held:>6.1f}%{time.process_time() - start:>9.0f}",
                      flush=True)
    print(f"\n| split | grasps | held (mean over objects) |\n|---|---|---:|")
    for (split, label), held in totals.items():
        print(f"| {split} | {label} | {100 * sum(held) / len(held):.1f}% |")


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
