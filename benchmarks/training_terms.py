"""What the training terms (nicag.model.physics) cost in one training step, with the
object-in-hand and contact terms in their sparse form (the graph holds only the points
inside the hand and each pad's nearest cloud point) against the dense form (the graph
holds every point-sphere and pad-point distance), measured in one run:

    python benchmarks/training_terms.py [--reps 30] [--batch 32] [--hand dlr_hit2]

One minibatch of the quick bench: `--batch` grasps of one object (a 256-point cloud and
its signed distance field), their reconstructions and one prior draw each, through the
quick model preset; forward and backward of the weighted terms at the bench preset's
weights, torch on one thread. Each form's values and gradients are checked against the
other's before timing. Medians of N repetitions after warm-up, the two forms interleaved
repetition by repetition so that load on the machine falls on both alike.
"""
from __future__ import annotations

import argparse
import statistics
import time
from contextlib import contextmanager

import torch

import nicag
from nicag.cl.bench import bench_preset
from nicag.data.samples import SampleSet
from nicag.energy import terms
from nicag.energy.object_field import FieldStack
from nicag.evaluate import random_wrist_grasps
from nicag.grasp import Grasp
from nicag.model import GraspCVAE, make_model_config
from nicag.model.physics import physics_losses
from nicag.objects import as_object


def dense_points_inside_spheres(points, centres, radius, cloud_index=None):
    """The dense form: every point-sphere distance in the graph."""
    clouds = points if cloud_index is None else points.index_select(0, cloud_index)
    return torch.relu((radius - torch.cdist(clouds, centres)).amax(-1)).sum(-1)


def dense_cloud_distance(points, clouds, cloud_index=None):
    """The dense form: every pad-point distance in the graph."""
    cloud = clouds if cloud_index is None else clouds.index_select(0, cloud_index)
    return torch.cdist(points, cloud).amin(-1)


@contextmanager
def dense_terms():
    saved = terms.points_inside_spheres, terms.cloud_distance
    terms.points_inside_spheres, terms.cloud_distance = dense_points_inside_spheres, dense_cloud_distance
    try:
        yield
    finally:
        terms.points_inside_spheres, terms.cloud_distance = saved


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=30)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--hand", default="dlr_hit2")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    import trimesh

    hand = nicag.load_hand(args.hand)
    obj = as_object(trimesh.creation.cylinder(radius=0.035, height=0.12), name="cylinder", center=True)
    cloud = torch.tensor(obj.sample_surface(256, seed=0), dtype=torch.float32)
    g = random_wrist_grasps(hand, obj, args.batch, seed=0)
    batch = SampleSet(cloud[None], torch.zeros(args.batch, dtype=torch.long),
                      Grasp(g.t.float(), g.q.float(), g.theta.float()), FieldStack.from_mesh(obj.mesh))
    model = GraspCVAE(hand, make_model_config("quick", num_points=256))
    kinematics = hand.kinematics(dtype=torch.float32)
    weights = bench_preset("quick").train.physics
    params = [p for p in model.parameters() if p.requires_grad]

    def run(seed: int):
        torch.manual_seed(seed)  # the same prior draws for both forms
        losses = physics_losses(model, kinematics, batch, weights)
        grads = torch.autograd.grad(sum(losses.values()), params, allow_unused=True)
        return losses, grads

    def dense_run(seed: int):
        with dense_terms():
            return run(seed)

    sparse_losses, sparse_grads = run(1)
    dense_losses, dense_grads = dense_run(1)
    value_gap = max(abs(float((sparse_losses[k] - dense_losses[k]).detach())) for k in dense_losses)
    grad_gap = max(float((a - b).abs().max()) for a, b in zip(sparse_grads, dense_grads)
                   if a is not None and b is not None)
    grad_size = max(float(b.abs().max()) for b in dense_grads if b is not None)

    for _ in range(3):
        run(2), dense_run(2)
    times = {"dense": [], "sparse": []}
    for rep in range(args.reps):
        for name, fn in (("dense", dense_run), ("sparse", run)):
            start = time.perf_counter()
            fn(rep)
            times[name].append(1000 * (time.perf_counter() - start))
    ms = {name: statistics.median(v) for name, v in times.items()}
    print(f"hand {hand.spec.name}, {args.batch} grasps + {weights.prior_draws} prior draw each on one 256-point "
          f"cloud with its field, quick model preset, torch {torch.__version__} on 1 thread; median of {args.reps}")
    print(f"terms: {', '.join(dense_losses)}; largest difference between the forms: value {value_gap:.2e}, "
          f"gradient {grad_gap:.2e} (largest gradient {grad_size:.2e})")
    print()
    print("| form | terms fwd + bwd, ms | vs dense |")
    print("|---|---:|---:|")
    for name in ("dense", "sparse"):
        print(f"| {name} | {ms[name]:.1f} | {ms['dense'] / ms[name]:.2f}x faster |" if name == "sparse"
              else f"| {name} | {ms[name]:.1f} | 1.00x |")


if __name__ == "__main__":
    main()
