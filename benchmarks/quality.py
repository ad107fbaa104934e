"""Grasp quality of a trained model, as the paper measures it: 20 generated grasps per
object, simulated with the headline success test (the paper's reading beside it) and
measured for penetration, on seen objects
(the dataset's, household) and unseen ones (adversarial), side by side with the dataset's
own grasps and with random wrist poses around each object.

    python benchmarks/quality.py --data DATA --run RUN [--unseen 8] [-n 20] [--oversample K] [--test headline|paper]
                                 [--render DIR]

DATA is a dataset folder (`nicag data make`) or a standard dataset's name (default
household-300-v1, `nicag data standard`), RUN a run folder of `nicag train` on it.
With --render, the generated grasps of the first few seen and unseen objects are drawn
after simulation, each captioned with its verdict, into DIR/<seen|unseen>_<object>.png.
"generated" grasps are drawn as `nicag generate` draws them (K codes per grasp, the most
self-consistent kept); when K > 1 the row "every draw" shows the same model with K = 1.
"spread" is the mean distance between the wrists of two grasps of one object.
"""

from __future__ import annotations

import argparse
import time

import torch

from nicag.evaluate import evaluate_grasps, random_wrist_grasps, summarize
from nicag.model import load_checkpoint
from nicag.model.cvae import DEFAULT_OVERSAMPLE
from nicag.model.generate import generate_grasps

PAPER = {"seen": (62.0, 0.64), "unseen": (73.0, 0.56)}  # IID-Offline, SR % and depth cm: YCB, EGAD!


def rows_for(model, hand, objects, n, seed, sim_config, temperature, oversample, dataset_grasps=None):
    draws = {"generated": oversample, **({"every draw": 1} if oversample > 1 else {})}
    rows = {name: [] for name in draws} | {"random wrist": []}
    if dataset_grasps is not None:
        rows["dataset (test split)"] = []
    spreads = {name: [] for name in rows}

    def score(name, obj, grasps):
        rows[name].append(evaluate_grasps(hand, obj, grasps, sim_config=sim_config))
        spreads[name].append(wrist_spread_cm(grasps))

    for k, obj in enumerate(objects):
        for name, count in draws.items():
            score(name, obj, generate_grasps(model, obj, n=n, seed=seed + k, temperature=temperature, oversample=count))
        score("random wrist", obj, random_wrist_grasps(hand, obj, n, seed=seed + k))
        if dataset_grasps is not None:
            score("dataset (test split)", obj, dataset_grasps[k][: n])
    return {name: summarize(q) | {"wrist_spread_cm": sum(spreads[name]) / len(spreads[name])} for name, q in rows.items()}


def wrist_spread_cm(grasps) -> float:
    """Mean distance between the wrists of two of an object's grasps, in cm: how varied they are."""
    return 100 * float(torch.pdist(grasps.t.double()).mean()) if len(grasps) > 1 else 0.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=None, metavar="DIR|NAME",
                        help="a dataset folder or a standard dataset's name (default: household-300-v1, shipped)")
    parser.add_argument("--run", required=True)
    parser.add_argument("--unseen", type=int, default=8, help="adversarial objects to test on")
    parser.add_argument("-n", type=int, default=20, help="grasps per object (the paper: 20)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--temperature", type=float, default=1.0, help="prior scale when generating")
    parser.add_argument("--oversample", type=int, default=DEFAULT_OVERSAMPLE,
                        help=f"codes drawn per generated grasp, the most self-consistent kept (default {DEFAULT_OVERSAMPLE})")
    parser.add_argument("--test", default="headline", choices=("headline", "paper"),
                        help="the success test of the SR column (default headline; paper SR is always beside it)")
    parser.add_argument("--render", metavar="DIR", help="draw simulated generated grasps into this folder")
    parser.add_argument("--render-objects", type=int, default=3, help="objects per split to draw")
    parser.add_argument("--render-grasps", type=int, default=8, help="grasps per object to draw")
    args = parser.parse_args()

    from nicag.data.standard import resolve_data
    from nicag.data.storage import open_dataset
    from nicag.objects import load_object_set

    start = time.perf_counter()
    from nicag.sim import with_rules

    dataset = open_dataset(resolve_data(args.data))
    # every row is judged here by one test, the dataset's scene with the chosen test's rules
    sim_config = with_rules(dataset.sim_config(), args.test)
    made = (dataset.success_test() or {}).get("preset", "an unrecorded test")
    if made != args.test:
        print(f"note: the dataset's grasps passed {made!r} when they were made; every row here is judged by "
              f"{args.test!r}")
    model = load_checkpoint(args.run)
    hand = model.hand
    experiences = [dataset.experience(name) for name in dataset.order]
    seen = [e.object() for e in experiences]
    tests = [e.grasps_of("test") for e in experiences]
    unseen = list(load_object_set("adversarial", n=args.unseen, seed=args.seed + 1))
    results = {
        "seen": rows_for(model, hand, seen, args.n, args.seed, sim_config, args.temperature, args.oversample, tests),
        "unseen": rows_for(model, hand, unseen, args.n, args.seed, sim_config, args.temperature, args.oversample),
    }
    print(f"model {args.run} on {len(seen)} seen (dataset) and {len(unseen)} unseen (adversarial) objects, "
          f"{args.n} grasps each")
    print(f"SR: the success test {sim_config.label()!r}: held in "
          f"{len(sim_config.gravity_directions)} gravity directions through the shake by "
          f"{sim_config.min_fingers} fingers" + (f", initial overlap under {1000 * sim_config.max_initial_depth:g} mm and "
          f"{1e6 * sim_config.max_initial_volume:g} cm^3 on the real meshes" if sim_config.needs_overlap else ""))
    print("paper SR: the paper's protocol read literally (gravity along -z only, any contact, no overlap check)")
    print(f"{'objects':<8}{'grasps':<22}{'SR %':>8}{'paper SR %':>12}{'dirs held':>11}{'depth cm':>10}"
          f"{'volume cm3':>12}{'spread cm':>11}")
    for split, rows in results.items():
        for name, row in rows.items():
            print(f"{split:<8}{name:<22}{100 * row['success_rate']:>8.1f}{100 * row['paper_success_rate']:>12.1f}"
                  f"{row['directions_held']:>11.2f}{row['penetration_depth_cm']:>10.2f}"
                  f"{row['penetration_volume_cm3']:>12.2f}{row['wrist_spread_cm']:>11.1f}")
        sr, depth = PAPER[split]
        print(f"{split:<8}{'paper IID-Offline':<22}{'':>8}{sr:>12.1f}{'':>11}{depth:>10.2f}")
    for split, rows in results.items():
        for name, row in rows.items():
            why = ", ".join(f"{k} {v}" for k, v in sorted(row["reasons"].items(), key=lambda kv: -kv[1]))
            print(f"failures, {split} {name}: {why or 'none'}")
    if args.render:
        for split, objects in (("seen", seen), ("unseen", unseen)):
            for path in render_generated(model, hand, objects[: args.render_objects], args, sim_config, split):
                print(f"wrote {path}")
    print(f"({time.perf_counter() - start:.0f} s)")


def render_generated(model, hand, objects, args, sim_config, split):
    """The grasps rows_for scored (same seeds), simulated and drawn, one PNG per object."""
    from pathlib import Path

    from nicag.sim.render import render_grasps

    folder = Path(args.render)
    folder.mkdir(parents=True, exist_ok=True)
    for k, obj in enumerate(objects):
        grasps = generate_grasps(model, obj, n=args.n, seed=args.seed + k, temperature=args.temperature,
                                 oversample=args.oversample)
        name = obj.name.replace("/", "_")
        yield render_grasps(hand, obj, grasps[: args.render_grasps], folder / f"{split}_{name}.png",
                            simulate=True, config=sim_config)


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
