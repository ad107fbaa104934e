"""Penetration depth, volume and overlap of many grasps: nicag.contact.ContactEvaluator,
its cost per grasp, and its depth against an independent trimesh reference.

    python benchmarks/contact.py [--hand dlr_hit2] [--grasps 200] [--reference 20] [--pitch 0.005]
                                 [--objects cylinder box sphere mug]

Grasps: the palm centre placed 0 to 8 cm out along the normal of a random point of the
object's surface, random wrist rotation, random joint angles within the limits, so that
many but not all grasps penetrate.

Times (CPU time, time.process_time, per grasp): the depth (the deepest overlap of hand and
object) for the whole batch and one grasp at a time, the volume at `--pitch` for the
batch, `overlap` (depth and 2 mm volume) one grasp at a time as the simulator's success
test calls it, and, in the same run, the points-only depth the evaluator used to compute:
the deepest of the hand's 1520 fixed surface points inside the object.

Reference, on the first `--reference` grasps: the deepest overlap from trimesh alone, both
ways: even samples of each link's surface about 1 mm apart inside the object by
`contains`, measured with `proximity.closest_point`; even samples of the object's surface
inside a part of the hand, measured with `proximity.signed_distance` to that part. The
volume against `contains` of the object's filled voxel grid on every part of
`Hand.link_meshes(grasp)`, as before. nicag's default voxel set keeps the centres inside
the object ("inside"); the raw filled grid ("trimesh") is compared too.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import torch
import trimesh

import nicag
from nicag.contact import ContactEvaluator
from nicag.rotations import quat_to_matrix, random_quaternions

PALM_CENTRE = np.array([-0.0025, -0.0035, 0.044])  # of the DLR/HIT palm box, in the hand base frame


def mug() -> trimesh.Trimesh:
    outer = trimesh.creation.cylinder(radius=0.04, height=0.10, sections=48)
    inner = trimesh.creation.cylinder(radius=0.036, height=0.10, sections=48)
    inner.apply_translation([0, 0, 0.006])  # a 6 mm bottom, open top
    handle = trimesh.creation.torus(major_radius=0.028, minor_radius=0.006, major_sections=32, minor_sections=12)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.058, 0, 0])
    body = trimesh.boolean.difference([outer, inner])
    return trimesh.boolean.union([body, handle])


OBJECTS = {
    "cylinder": lambda: trimesh.creation.cylinder(radius=0.04, height=0.15),
    "box": lambda: trimesh.creation.box(extents=(0.06, 0.12, 0.18)),
    "sphere": lambda: trimesh.creation.icosphere(subdivisions=4, radius=0.04),
    "mug": mug,
}


def grasps_near(hand, mesh: trimesh.Trimesh, count: int, seed: int) -> nicag.Grasp:
    rng = np.random.default_rng(seed)
    points, faces = trimesh.sample.sample_surface(mesh, count, seed=seed)
    normals = mesh.face_normals[faces]
    target = points + normals * rng.uniform(0.0, 0.08, (count, 1))
    q = random_quaternions(count, generator=torch.Generator().manual_seed(seed)).double()
    rot = quat_to_matrix(q).numpy()
    t = target - np.einsum("bij,j->bi", rot, PALM_CENTRE)
    theta = hand.spec.couple(rng.uniform(hand.spec.lower, hand.spec.upper, (count, hand.spec.dof)))
    return nicag.Grasp(torch.tensor(t), q, torch.tensor(theta))


class Reference:
    """The straightforward trimesh pipeline, one grasp at a time."""

    def __init__(self, hand, mesh: trimesh.Trimesh, pitch: float, spacing: float = 0.001):
        self.hand, self.mesh, self.pitch, self.spacing = hand, mesh, pitch, spacing
        self.filled = np.asarray(mesh.voxelized(pitch).fill().points)
        self.centre_inside = mesh.contains(self.filled)
        self.object_points = self._samples(mesh)

    def _samples(self, mesh) -> np.ndarray:
        count = int(np.ceil(mesh.area / self.spacing**2))
        return np.vstack([mesh.vertices, trimesh.sample.sample_surface_even(mesh, count, seed=0)[0]])

    def depth(self, grasp) -> float:
        """The deepest overlap: hand surface inside the object, object surface inside a part."""
        deepest = 0.0
        lo, hi = self.mesh.bounds
        for link_mesh in self.hand.link_meshes(grasp).values():
            parts = link_mesh.split(only_watertight=False)
            for k, part in enumerate(parts):
                plo, phi = part.bounds
                if (phi < lo).any() or (plo > hi).any():
                    continue
                points = self._samples(part)
                for j, other in enumerate(parts):  # inside another part of the link: not on the surface
                    if j != k and len(points):
                        points = points[trimesh.proximity.signed_distance(other, points) <= 1e-9]
                points = points[((points >= lo) & (points <= hi)).all(axis=1)]
                points = points[self.mesh.contains(points)] if len(points) else points
                if len(points):
                    deepest = max(deepest, float(trimesh.proximity.closest_point(self.mesh, points)[1].max()))
                near = self.object_points[((self.object_points >= plo) & (self.object_points <= phi)).all(axis=1)]
                if len(near):
                    deepest = max(deepest, float(trimesh.proximity.signed_distance(part, near).max()))
        return deepest

    def volumes(self, grasp) -> tuple[float, float]:
        """(volume over centres inside the object, volume over the raw filled grid)."""
        hit = np.zeros(len(self.filled), dtype=bool)
        for link_mesh in self.hand.link_meshes(grasp).values():
            for part in link_mesh.split(only_watertight=False):
                lo, hi = part.bounds
                near = np.flatnonzero(((self.filled >= lo) & (self.filled <= hi)).all(axis=1) & ~hit)
                if near.size:
                    hit[near[part.contains(self.filled[near])]] = True
        cube = self.pitch**3
        return float((hit & self.centre_inside).sum() * cube), float(hit.sum() * cube)


def points_depth(evaluator, kin, grasps) -> np.ndarray:
    """The former depth: the deepest of the hand's fixed surface points inside the object."""
    with torch.no_grad():
        points = kin.surface_points(grasps).numpy()
    groups = np.repeat(np.arange(len(points)), points.shape[1])
    return evaluator.surface.max_depth(points.reshape(-1, 3), groups, len(points))


def cpu(fn, *args):
    """(value, CPU seconds): the machine is shared, so CPU time rather than wall time."""
    start = time.process_time()
    value = fn(*args)
    return value, time.process_time() - start


def each(fn, grasps):
    """fn on one grasp at a time; the results stacked."""
    return [fn(grasps[k:k + 1]) for k in range(len(grasps))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hand", default="dlr_hit2")
    parser.add_argument("--grasps", type=int, default=200)
    parser.add_argument("--reference", type=int, default=20, help="grasps compared with trimesh (0: none)")
    parser.add_argument("--pitch", type=float, default=0.005)
    parser.add_argument("--objects", nargs="+", default=list(OBJECTS), choices=list(OBJECTS))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    # Poses are computed with torch on small batches; on a busy 2-core machine its OpenMP
    # threads spin-wait for each other and a 2 ms call can take 100 ms.
    torch.set_num_threads(1)
    hand = nicag.load_hand(args.hand)
    kin = hand.kinematics(dtype=torch.float64)
    print(f"hand {hand.spec.name}, {args.grasps} grasps per object, pitch {args.pitch * 100:g} cm, "
          f"{os.cpu_count()} CPUs (torch 1 thread), {platform.processor() or platform.machine()}, numpy {np.__version__}, "
          f"trimesh {trimesh.__version__}; CPU ms per grasp\n")
    print(f"{'object':<9}{'faces':>6}{'pen.':>6}{'setup s':>8}{'points':>8}{'depth':>8}{'1 by 1':>8}"
          f"{'volume':>8}{'overlap':>9}{'batch':>7}  |  {'ref n':>5}{'max|dd| mm':>11}{'mean dd':>9}"
          f"{'points dd':>10}{'vol ok':>8}{'raw ok':>8}")
    for name in args.objects:
        mesh = OBJECTS[name]()
        grasps = grasps_near(hand, mesh, args.grasps, args.seed)
        n = len(grasps)
        evaluator, setup = cpu(ContactEvaluator, hand, mesh, args.pitch)
        evaluator.overlap(grasps[:2])  # the 2 mm voxels, built on the first call
        old, t_old = cpu(points_depth, evaluator, kin, grasps)
        depth, t_depth = cpu(evaluator.penetration_depth, grasps)
        _, t_one = cpu(each, evaluator.penetration_depth, grasps)
        volume, t_volume = cpu(evaluator.penetration_volume, grasps)
        _, t_overlap = cpu(each, evaluator.overlap, grasps)
        _, t_overlap_batch = cpu(evaluator.overlap, grasps)
        ms = [t / n * 1e3 for t in (t_old, t_depth, t_one, t_volume, t_overlap, t_overlap_batch)]
        line = (f"{name:<9}{len(mesh.faces):>6}{(depth > 0).mean() * 100:>5.0f}%{setup:>8.2f}"
                + "".join(f"{m:>8.2f}" for m in ms[:4]) + f"{ms[4]:>9.2f}{ms[5]:>7.2f}")
        m = min(args.reference, n)
        if m:
            raw = ContactEvaluator(hand, mesh, args.pitch, voxels="trimesh").penetration_volume(grasps[:m])
            reference = Reference(hand, mesh, args.pitch)
            ref_depth = np.array([reference.depth(grasps[k]) for k in range(m)])
            ref_volume, ref_raw = np.array([reference.volumes(grasps[k]) for k in range(m)]).T
            diff = (depth[:m] - ref_depth) * 1e3
            vol_ok = int(np.isclose(volume[:m], ref_volume, rtol=0.05, atol=1.01 * args.pitch**3).sum())
            raw_ok = int(np.isclose(raw, ref_raw, rtol=0.05, atol=1.01 * args.pitch**3).sum())
            line += (f"  |  {m:>5}{np.abs(diff).max():>11.3f}{diff.mean():>+9.3f}"
                     f"{((old[:m] - ref_depth) * 1e3).mean():>+10.2f}{vol_ok:>8}{raw_ok:>8}")
        print(line)
        print(f"{'':<9}mean depth {depth.mean() * 100:.2f} cm (points only {old.mean() * 100:.2f}), "
              f"mean volume {volume.mean() * 1e6:.2f} cm^3")
    print("\npen.: grasps with depth > 0. setup: ContactEvaluator, once per object. points: the former")
    print("points-only depth (1520 points), batch. depth: the overlap depth, batch; 1 by 1: one grasp at a")
    print("time. volume: at --pitch, batch. overlap: depth and 2 mm volume one grasp at a time (the")
    print("simulator's success test); batch: the same for the whole batch. dd: nicag minus the trimesh")
    print("reference (mm; max of |dd| and mean); points dd: the points-only depth minus the reference.")
    print("vol ok / raw ok: volumes within 5 % or one voxel of trimesh's (centres inside / filled grid).")


if __name__ == "__main__":
    main()
