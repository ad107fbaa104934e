"""What the previous model is asked when NI-WL-RM-KD distils: its loss on the stored grasps
as they are against its loss on the copies distillation sees.

    python benchmarks/distill_copies.py [--grasps 80] [--epochs 60] [--seed 0] [--stream]

A model (the quick preset, 256 points) learns one object (`--object`) of a small stream of
structured grasps (each wrist on a hemisphere around the object, its palm towards the
object's centre, the joints near the middle of their range: a relation between cloud and
grasp the model can learn, unlike uniformly random grasps). That model is the teacher of
the next experience. Printed: its mean and median grasp loss on the object's training
grasps as stored, and on copies made as each `distill_augmentation` makes them (upright:
jitter and point dropout; vertical: also a turn about z; so3: also a turn about all axes),
with the ratio to the stored grasps' loss, over `--draws` draws of each.

With --stream, NI-WL-RM-KD also learns the whole three-object stream under each
(distill_gate, distill_augmentation) pair and the average test loss after the last
experience (L_3, the mean of the three objects' test losses) is printed beside the share
of retrieved strong grasps the gate distilled.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
import torch


def structured_experience(hand, name: str, shape, m: int, points: int, seed: int):
    """An experience of `m` grasps of `shape` (a trimesh), each wrist on a hemisphere around
    the object with its z axis towards the centre, a random roll, joints near mid-range."""
    import trimesh

    from nicag.data.experience import GraspExperience, object_seed, split_labels
    from nicag.grasp import Grasp
    from nicag.rotations import matrix_to_quat

    rng = np.random.default_rng(seed)
    direction = rng.normal(size=(m, 3))
    direction[:, 2] = np.abs(direction[:, 2]) + 0.3  # the upper side: the object stands on a table
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    radius = float(np.max(shape.extents)) / 2 + 0.06
    t = direction * radius
    z = -direction
    helper = np.where(np.abs(z[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    x = np.cross(helper, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    roll = rng.uniform(0, 2 * np.pi, m)
    y = np.cross(z, x)
    x, y = np.cos(roll)[:, None] * x + np.sin(roll)[:, None] * y, -np.sin(roll)[:, None] * x + np.cos(roll)[:, None] * y
    rotation = torch.tensor(np.stack([x, y, z], axis=-1))
    spec = hand.spec
    middle = (spec.lower + spec.upper) / 2
    theta = spec.couple(np.clip(middle + rng.normal(scale=0.15, size=(m, spec.dof)) * (spec.upper - spec.lower),
                                spec.lower, spec.upper))
    grasps = Grasp(torch.tensor(t), matrix_to_quat(rotation), torch.tensor(theta))
    cloud, _ = trimesh.sample.sample_surface(shape, points, seed=seed)
    s = object_seed(name, seed)
    return GraspExperience(name=name, points=np.asarray(cloud, dtype=np.float32), grasps=grasps,
                           split=split_labels(m, s), metrics={}, seed=s,
                           mesh_vertices=np.asarray(shape.vertices), mesh_faces=np.asarray(shape.faces), density=500.0)


def stream_experiences(hand, m: int, points: int, seed: int):
    import trimesh

    shapes = [trimesh.creation.box((0.06, 0.08, 0.12)), trimesh.creation.cylinder(radius=0.035, height=0.14),
              trimesh.creation.box((0.15, 0.05, 0.04))]
    return [structured_experience(hand, f"structured/o{k}", s, m, points, seed + k) for k, s in enumerate(shapes)]


def teacher_figures(hand, experience, config, draws: int, seed: int) -> None:
    from nicag.cl.memory import per_sample_loss
    from nicag.cl.replay import DISTILL_AUGMENTATION
    from nicag.model import GraspCVAE, make_model_config
    from nicag.train import fit

    torch.manual_seed(seed)
    model = GraspCVAE(hand, make_model_config("quick", num_points=experience.points.shape[0]))
    train, val = experience.samples("train"), experience.samples("val")
    start = time.perf_counter()
    fit(model, train, val, config, generator=torch.Generator().manual_seed(seed))
    model.eval()
    kinematics = hand.kinematics(dtype=torch.float32)
    stored = per_sample_loss(model, kinematics, train, config.weights).double()
    print(f"teacher trained on {len(train)} grasps of {experience.name} in {time.perf_counter() - start:.0f} s")
    print("| copies | mean loss | median loss | mean ratio to stored | median ratio |")
    print("|---|---|---|---|---|")
    print(f"| stored | {stored.mean():.1f} | {stored.median():.1f} | 1.00 | 1.00 |")
    generator = torch.Generator().manual_seed(seed + 1)
    for name, augmentation in DISTILL_AUGMENTATION.items():
        losses = torch.stack([per_sample_loss(model, kinematics, augmentation(train, generator), config.weights)
                              for _ in range(draws)]).double()
        ratio = losses / stored
        print(f"| {name} | {losses.mean():.1f} | {losses.median():.1f} | {ratio.mean():.2f} | {ratio.median():.2f} |")


# the literal reading first, then the defaults, then each choice alone
SETTINGS = (("none", "so3"), ("teacher_better", "vertical"), ("teacher_better", "so3"), ("none", "vertical"))


def stream_figures(hand, experiences, config, memory_size: int, seed: int, settings=SETTINGS) -> None:
    from nicag.cl import make_strategy
    from nicag.cl.memory import per_sample_loss
    from nicag.data import GraspStream
    from nicag.model import GraspCVAE, make_model_config

    print("| distill_gate | distill_augmentation | L_3 | share distilled | s |")
    print("|---|---|---|---|---|")
    for gate, copies in settings:
        torch.manual_seed(seed)
        model = GraspCVAE(hand, make_model_config("quick", num_points=experiences[0].points.shape[0]))
        params = {"distill_gate": gate, "distill_augmentation": copies}
        strategy = make_strategy("ni-wl-rm-kd", model, config, params=params, memory_size=memory_size, seed=seed)
        shares = []
        strategy.on("after_minibatch", lambda s: shares.append(s.last_distilled.double().mean().item())
                    if s.last_distilled is not None and s.experience_index > 0 else None)
        start = time.perf_counter()
        strategy.train_stream(GraspStream(experiences))
        model.eval()
        kinematics = hand.kinematics(dtype=torch.float32)
        test = [per_sample_loss(model, kinematics, e.samples("test"), config.weights).mean().item()
                for e in experiences]
        seconds = time.perf_counter() - start
        print(f"| {gate} | {copies} | {np.mean(test):.1f} | {np.mean(shares):.2f} | {seconds:.0f} |")


def main() -> None:
    import nicag
    from nicag.train import TRAIN_PRESETS

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grasps", type=int, default=80, help="grasps per object (6:2:2 split)")
    parser.add_argument("--points", type=int, default=256)
    parser.add_argument("--epochs", type=int, default=60)
    parser.add_argument("--draws", type=int, default=4)
    parser.add_argument("--memory", type=int, default=48)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--object", type=int, default=0,
                        help="the object the teacher learns: 0 a box, 1 a cylinder, 2 a flat box")
    parser.add_argument("--stream", action="store_true", help="also learn the stream under each setting")
    parser.add_argument("--settings", type=int, default=len(SETTINGS), help="with --stream: the first N settings")
    parser.add_argument("--skip-teacher", action="store_true", help="with --stream: only the stream figures")
    args = parser.parse_args()
    torch.set_num_threads(2)
    hand = nicag.load_hand("dlr_hit2")
    config = dataclasses.replace(TRAIN_PRESETS["quick"], epochs=args.epochs)
    experiences = stream_experiences(hand, args.grasps, args.points, args.seed)
    if not args.skip_teacher:
        teacher_figures(hand, experiences[args.object], config, args.draws, args.seed)
    if args.stream:
        stream_figures(hand, experiences, config, args.memory, args.seed, SETTINGS[:args.settings])


if __name__ == "__main__":
    main()
