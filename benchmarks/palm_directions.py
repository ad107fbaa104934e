"""Which way the palm faces in a dataset's grasps: up (the hand under the object, holding
it like a tray), sideways, or down (the hand over it), in the object's frame, where the
success test's first gravity direction is -z.

    python benchmarks/palm_directions.py DATA [DATA ...]

The palm normal is the hand's approach axis (`nicag.data.hand_frames.palm_angles`, +x
of the DLR hand's base) turned by each grasp's wrist rotation. "up": the normal within 45 degrees
of +z; "down": within 45 degrees of -z; "sideways": the rest. One line per dataset:
shares over all its grasps.
"""

from __future__ import annotations

import argparse

import torch

def palm_shares(hand, grasps) -> dict:
    """{"up", "sideways", "down": share of the grasps}, from their wrist rotations."""
    from nicag.data.hand_frames import hand_frames, palm_angles

    angles = palm_angles(hand_frames(hand), grasps.q.numpy())
    n = max(len(angles), 1)
    return {"up": float((angles < 45).sum() / n), "sideways": float(((angles >= 45) & (angles <= 135)).sum() / n),
            "down": float((angles > 135).sum() / n)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", nargs="+", help="dataset folders (nicag data make)")
    args = parser.parse_args()

    from nicag.data.storage import open_dataset

    print(f"{'dataset':<28}{'success test':<16}{'objects':>8}{'grasps':>8}{'up %':>7}{'sideways %':>12}{'down %':>8}")
    for folder in args.data:
        dataset = open_dataset(folder)
        hand = dataset.hand()
        grasps = [dataset.experience(name).grasps for name in dataset.order]
        total = palm_shares(hand, type(grasps[0]).cat(grasps)) if grasps else {"up": 0, "sideways": 0, "down": 0}
        test = (dataset.success_test() or {}).get("preset", "unrecorded")
        print(f"{folder:<28}{test:<16}{len(grasps):>8}{sum(len(g) for g in grasps):>8}{100 * total['up']:>7.0f}"
              f"{100 * total['sideways']:>12.0f}{100 * total['down']:>8.0f}")


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
