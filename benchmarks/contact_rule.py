"""What synthesis's cheap rejection turns away: one fresh batch of annealed poses of the
`optimize` synthesizer, every pose simulated whatever its pads, and how many of the
poses that hold each contact rule would have passed.

    python benchmarks/contact_rule.py [--hand dlr_hit2] [--objects box_00 sphere_00] [--batch 128]

Objects are household names. Rules: the shipped one (every chosen pad within 5 mm), the
opposing finger's pad and one other within 5 mm, every pad within 1 cm, the opposing pad
and one other within 1 cm, none. Every rule also keeps the shipped field-depth check.
Judged as synthesis judges (penetration under `max_penetration_depth`, fingers apart,
the success test, `min_fingers` fingers at the end), at the quick preset's config. The
rate that decides a rule is kept grasps per CPU-second: `benchmarks/synthesis.py
--baseline`.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from _machine import cpu_name  # benchmarks/_machine.py, beside this script

RULES = (("every pad within 5 mm (shipped)", "all", 0.005), ("opposing and one other within 5 mm", "two", 0.005),
         ("every pad within 1 cm", "all", 0.01), ("opposing and one other within 1 cm", "two", 0.01),
         ("no pad rule", "none", 0.0))


def judge_batch(hand, obj, batch: int, seed: int = 1, overrides: dict | None = None) -> np.ndarray:
    """(batch, 5): opposing pad distance, nearest other, farthest chosen, field depth, held
    (0/1); overrides: OptimizeConfig fields changed from the quick preset's."""
    from nicag.contact import ContactEvaluator
    from nicag.data.make import PRESETS
    from nicag.data.optimize import GraspOptimizer
    from nicag.data.synthesis import judge_candidate
    from nicag.grasp import Grasp
    from nicag.rotations import matrix_to_quat, rot6d_to_matrix
    from nicag.sim import GraspSimulator

    config = PRESETS["quick"].optimize.replace(**(overrides or {}))
    optimizer, spec = GraspOptimizer(hand, config), hand.spec
    energy = optimizer.energy(obj)
    contact = ContactEvaluator(hand, obj, pitch=config.penetration_pitch)
    simulator = GraspSimulator(hand, obj, config.sim_config(), contact=contact)
    result = optimizer.optimize(energy, obj, batch, torch.Generator().manual_seed(seed))
    with torch.no_grad():
        pads = energy.field.distance(energy.pads(result["t"].float(), result["r6"].float(), result["free"].float(),
                                                 result["contacts"])).abs().numpy()
    quats = matrix_to_quat(rot6d_to_matrix(result["r6"])).numpy()
    theta = np.zeros((batch, spec.dof))
    theta[:, [spec.index(n) for n in spec.free_joints]] = result["free"].numpy()
    theta = spec.couple(np.clip(theta, spec.lower, spec.upper))
    rows = []
    for k in range(batch):
        t = result["t"][k].numpy()
        grasp = Grasp(torch.tensor(t[None]), torch.tensor(quats[k][None]), torch.tensor(theta[k][None]))
        held = False
        if float(contact.penetration_depth(grasp)[0]) < config.max_penetration_depth and \
                float(result["spen"][k]) <= config.max_self_penetration:
            held = not judge_candidate(simulator, optimizer.frames, config.min_fingers, t, quats[k], theta[k])[2]
        rows.append((pads[k, 0], pads[k, 1:].min(), pads[k].max(), float(result["field_depth"][k]), float(held)))
    return np.array(rows)


def passes(rows: np.ndarray, kind: str, limit: float, field_depth: float) -> np.ndarray:
    near = {"all": rows[:, 2] <= limit, "two": (rows[:, 0] <= limit) & (rows[:, 1] <= limit),
            "none": np.ones(len(rows), bool)}[kind]
    return near & (rows[:, 3] <= field_depth)


def main() -> None:
    import nicag
    from nicag.data.make import PRESETS
    from nicag.objects import load_object_set

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hand", default="dlr_hit2")
    parser.add_argument("--objects", nargs="+", default=["box_00", "sphere_00", "bottle_00"])
    parser.add_argument("--batch", type=int, default=128)
    args = parser.parse_args()
    torch.set_num_threads(1)
    hand = nicag.load_hand(args.hand)
    objects = {o.name.split("/")[-1]: o for o in load_object_set("household")}
    depth = PRESETS["quick"].optimize.max_field_depth
    print(f"hand {hand.spec.name}, one batch of {args.batch} poses per object, {cpu_name()}\n")
    print("| object | rule | poses passed | held among them | held, turned away |")
    print("|---|---|---:|---:|---:|")
    for name in args.objects:
        start = time.perf_counter()
        rows = judge_batch(hand, objects[name], args.batch)
        held = rows[:, 4] > 0
        for label, kind, limit in RULES:
            ok = passes(rows, kind, limit, depth)
            print(f"| {name} | {label} | {ok.sum()} | {held[ok].sum()} | {held[~ok].sum()} |")
        print(f"| {name} | ({held.sum()} of {args.batch} held; {time.perf_counter() - start:.0f} s) | | | |", flush=True)


if __name__ == "__main__":
    main()
