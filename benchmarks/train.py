"""Training speed of the grasp model: samples per second for forward + backward at batch
512 on this machine, and the share of each step spent in the hand kinematics.

    python benchmarks/train.py [--preset quick] [--batch 512] [--steps 10]

The kinematics share is measured by timing the same step twice, once as is and once with
the two surface-point passes of the loss (prediction and target) alone, forward and
backward; both are reported side by side.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
import trimesh

import nicag
from nicag.losses import model_loss
from nicag.model import GraspCVAE, make_model_config
from nicag.rotations import random_quaternions


def timed(fn, steps: int) -> float:
    fn()
    start = time.perf_counter()
    for _ in range(steps):
        fn()
    return (time.perf_counter() - start) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hand", default="dlr_hit2")
    parser.add_argument("--preset", default="quick")
    parser.add_argument("--batch", type=int, default=512)
    parser.add_argument("--objects", type=int, default=8, help="distinct clouds per batch")
    parser.add_argument("--steps", type=int, default=10)
    args = parser.parse_args()

    torch.manual_seed(0)
    hand = nicag.load_hand(args.hand)
    config = make_model_config(args.preset)
    model = GraspCVAE(hand, config)
    kin = hand.kinematics(dtype=torch.float32)
    optimizer = torch.optim.Adam(model.parameters(), lr=2e-3)
    mesh = trimesh.creation.cylinder(radius=0.04, height=0.15)
    clouds = torch.tensor(np.stack([trimesh.sample.sample_surface(mesh, config.num_points, seed=k)[0]
                                    for k in range(args.objects)]), dtype=torch.float32)
    rng = np.random.default_rng(0)
    theta = torch.tensor(hand.spec.couple(rng.uniform(hand.spec.lower, hand.spec.upper, (args.batch, hand.spec.dof))),
                         dtype=torch.float32)
    grasps = nicag.Grasp(torch.randn(args.batch, 3) * 0.1, random_quaternions(args.batch), theta)
    index = torch.randint(0, args.objects, (args.batch,))

    def step():
        loss = model_loss(model, kin, clouds, grasps, index)
        optimizer.zero_grad(set_to_none=True)
        loss.total.mean().backward()
        optimizer.step()

    def kinematics_only():
        th = grasps.theta.clone().requires_grad_(True)
        g = nicag.Grasp(grasps.t, grasps.q, th)
        (kin.surface_points(g).sum() + kin.surface_points(grasps).sum()).backward()

    step_s = timed(step, args.steps)
    kin_s = timed(kinematics_only, args.steps)
    params = sum(p.numel() for p in model.parameters())
    print(f"hand {hand.spec.name}, preset {args.preset} ({params / 1e6:.2f} M parameters), batch {args.batch}, "
          f"{config.num_points} points per cloud, {args.objects} clouds per batch, {torch.get_num_threads()} threads")
    print(f"{'':<28}{'seconds':>10}{'samples/s':>12}")
    print(f"{'full training step':<28}{step_s:>10.3f}{args.batch / step_s:>12,.0f}")
    print(f"{'kinematics (fwd + bwd)':<28}{kin_s:>10.3f}{args.batch / kin_s:>12,.0f}")
    print(f"kinematics share of a step: {kin_s / step_s:.0%} (goal: under a third)")


if __name__ == "__main__":
    main()
