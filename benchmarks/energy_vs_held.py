"""Does the grasp energy tell refined grasps that hold from ones that slip? A finished run's
own grasps on its unseen objects, refined (`nicag.refine` with the optimizer's energy), each
simulated with the headline test, and every term of the energy (and a few geometric
measures) set against the verdicts: the mean over grasps that held and over those that
failed, and Spearman's rank correlation with holding.

    python benchmarks/energy_vs_held.py --run RUN [--hand URDF] [--steps 10] [-n 80]

Refinement chooses among candidates by the total energy (`refine_drawn`); a total whose
rank correlation with holding is near zero chooses at random, and one below zero chooses
against holding.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, help="a finished `nicag run` folder")
    parser.add_argument("--hand", help="the run's hand URDF, where its recorded path has moved")
    parser.add_argument("--steps", type=int, default=10, help="refinement steps (default 10)")
    parser.add_argument("-n", type=int, default=80, help="grasps per object (default 80)")
    args = parser.parse_args()

    from scipy.stats import spearmanr

    from nicag.contact import ContactEvaluator
    from nicag.data.optimize import GraspOptimizer, OptimizeConfig
    from nicag.grasp import Grasp
    from nicag.objects import load_object_set
    from nicag.rotations import matrix_to_quat, matrix_to_rot6d, quat_to_matrix, rot6d_to_matrix
    from nicag.run import load_run
    from nicag.run.inputs import UNSEEN_SEED
    from nicag.sim import GraspSimulator, SimConfig

    run = load_run(args.run, hand=args.hand)
    hand, spec = run.hand, run.hand.spec
    names = run.config.get("unseen", [])
    objects = [o for o in load_object_set("adversarial", n=max(2, len(names)), seed=UNSEEN_SEED) if o.name in names]
    free_index = [spec.index(name) for name in spec.free_joints]
    print(f"run {args.run}, hand {spec.name}: {args.n} own grasps an object refined {args.steps} steps")
    for obj in objects:
        own = run.generate(obj, args.n, seed=0)
        optimizer = GraspOptimizer(hand, OptimizeConfig().replace(local_steps=args.steps, local_step=0.5))
        energy = optimizer.energy(obj, seed=0)
        generator = torch.Generator().manual_seed(0)
        t, r6 = own.t.double(), matrix_to_rot6d(quat_to_matrix(own.q.double()))
        contacts = optimizer.contact_picks(args.n, generator)
        result = optimizer.optimize(energy, obj, args.n, generator,
                                    start=(t, r6, own.theta.double()[:, free_index], contacts))
        with torch.no_grad():
            terms = energy.terms(*(result[k].to(energy.dtype) for k in ("t", "r6", "free")), contacts)
        theta = own.theta.double().numpy().copy()
        theta[:, free_index] = result["free"].numpy()
        theta = spec.couple(np.clip(theta, spec.lower, spec.upper))
        refined = Grasp(result["t"], matrix_to_quat(rot6d_to_matrix(result["r6"])), torch.tensor(theta))
        contact = ContactEvaluator(hand, obj)
        held = np.array([r.success for r in GraspSimulator(hand, obj, SimConfig(), contact=contact).evaluate(refined)])
        measures = {"total energy": result["energy"].numpy(),
                    **{f"term {k}": v.double().numpy() for k, v in terms.items()},
                    "farthest chosen pad (m)": result["pad_distance"].numpy(),
                    "penetration depth, FCL (m)": contact.penetration_depth(refined),
                    "links within 3 mm": contact.contacts(refined, tolerance=0.003).touching.sum(-1).astype(float),
                    "wrist moved (m)": (result["t"] - t).norm(dim=-1).numpy()}
        order = np.argsort(measures["total energy"], kind="stable")
        print(f"\n{obj.name}: {held.mean():.1%} held; the eighth of lowest energy {held[order[: max(1, args.n // 8)]].mean():.1%}")
        print(f"| measure | held: mean | failed: mean | Spearman with holding |\n|---|---:|---:|---:|")
        for name, values in measures.items():
            rho = spearmanr(values, held).correlation if 0 < held.mean() < 1 and values.std() > 0 else float("nan")
            mean = lambda mask: f"{values[mask].mean():.4g}" if mask.any() else "-"
            print(f"| {name} | {mean(held)} | {mean(~held)} | {rho:+.2f} |")


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
