"""The finger-finger overlap term (synthesis's E_spen, the model's self-penetration term):
`HandBody.self_overlap`, which measures only spheres whose clusters come near, side by
side with the sum over every pair of finger spheres, on the same poses in one run.

    python benchmarks/finger_overlap.py [--hand dlr_hit2 ...] [--batch 64] [--repeats 20]

Each hand is a registered name or a URDF path. Poses: joints uniform over their limits
(more overlap than a grasp has, so the culled pass does more work than in synthesis).
Prints milliseconds per forward and backward pass (lower is better) and the largest
difference between the two sums, one core.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from _machine import cpu_name  # benchmarks/_machine.py, beside this script


def _time(fn, repeats: int) -> float:
    fn()
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) / repeats * 1000


def measure(name: str, batch: int, repeats: int) -> dict:
    import nicag
    from nicag.data.hand_frames import hand_frames
    from nicag.energy import terms
    from nicag.energy.hand_body import HandBody
    from nicag.energy.hand_spheres import hand_spheres

    hand = nicag.load_hand(name)
    spec = hand.spec
    body = HandBody(hand_spheres(hand, hand_frames(hand)), torch.float32)
    theta = spec.couple(spec.lower + np.random.default_rng(0).random((batch, spec.dof)) * (spec.upper - spec.lower))
    poses = hand.kinematics(dtype=torch.float32).link_poses_tensor(torch.tensor(theta, dtype=torch.float32))
    centres = body.sphere_centres(poses).detach().requires_grad_(True)

    def every_pair():
        return terms.self_overlap(centres[:, body.finger_spheres], body.pair, body.pair_reach)

    def culled():
        return body.self_overlap(poses, centres)

    gap = float((every_pair() - culled()).detach().abs().max())
    return {"hand": spec.name, "spheres": len(body.finger_spheres), "every_pair": _time(lambda: every_pair().sum().backward(), repeats),
            "culled": _time(lambda: culled().sum().backward(), repeats), "gap": gap}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hand", nargs="+", default=["dlr_hit2"])
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"finger-finger overlap, batch {args.batch}, forward + backward, one core of {cpu_name()}\n")
    print("| hand | finger spheres | every pair (ms) | culled (ms) | speed-up | largest difference (m) |")
    print("|---|---:|---:|---:|---:|---:|")
    for name in args.hand:
        row = measure(name, args.batch, args.repeats)
        print(f"| {row['hand']} | {row['spheres']} | {row['every_pair']:.1f} | {row['culled']:.1f} | "
              f"{row['every_pair'] / row['culled']:.1f}x | {row['gap']:.1e} |")


if __name__ == "__main__":
    main()
