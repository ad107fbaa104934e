"""Penetration depth and volume of many grasps: nicag.contact.ContactEvaluator, side by
side with a straightforward trimesh reference on the same grasps.

    python benchmarks/contact.py [--hand dlr_hit2] [--grasps 200] [--pitch 0.005] [--objects cylinder box ...]

Grasps: the palm centre placed 0 to 8 cm out along the normal of a random point of the
object's surface, random wrist rotation, random joint angles within the limits, so that
many but not all grasps penetrate.

Reference, per grasp: depth from `object.contains` (ray parity) on the hand's surface
points and `trimesh.proximity.closest_point` for those inside; volume from the centres of
`object.voxelized(pitch).fill()`, tested with `contains` against every closed part of
`Hand.link_meshes(grasp)` (inside any part counts), after a bounding-box cull. nicag's
default voxel set keeps the centres inside the object ("inside"); the raw filled grid
("trimesh") also has surface voxels whose centres lie outside, and is compared too.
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

    def __init__(self, hand, mesh: trimesh.Trimesh, pitch: float):
        self.hand, self.mesh, self.pitch = hand, mesh, pitch
        self.kin = hand.kinematics(dtype=torch.float64)
        self.filled = np.asarray(mesh.voxelized(pitch).fill().points)
        self.centre_inside = mesh.contains(self.filled)

    def depth(self, grasp) -> float:
        with torch.no_grad():
            points = self.kin.surface_points(grasp).numpy()
        lo, hi = self.mesh.bounds
        points = points[((points >= lo) & (points <= hi)).all(axis=1)]
        inside = points[self.mesh.contains(points)] if len(points) else points
        if len(inside) == 0:
            return 0.0
        return float(trimesh.proximity.closest_point(self.mesh, inside)[1].max())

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


def timed(fn, *args):
    start = time.perf_counter()
    value = fn(*args)
    return value, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hand", default="dlr_hit2")
    parser.add_argument("--grasps", type=int, default=200)
    parser.add_argument("--pitch", type=float, default=0.005)
    parser.add_argument("--objects", nargs="+", default=list(OBJECTS), choices=list(OBJECTS))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    # Both sides pose small batches with torch; on a busy 2-core machine its OpenMP threads
    # spin-wait for each other and a 2 ms call can take 100 ms.
    torch.set_num_threads(1)
    hand = nicag.load_hand(args.hand)
    print(f"hand {hand.spec.name}, {args.grasps} grasps per object, pitch {args.pitch * 100:g} cm, "
          f"{os.cpu_count()} CPUs (torch 1 thread), {platform.processor() or platform.machine()}, numpy {np.__version__}, "
          f"trimesh {trimesh.__version__}\n")
    header = (f"{'object':<9}{'faces':>6}{'pen.':>6}{'setup s':>9}{'ref setup':>10}{'nicag ms':>10}{'ref ms':>9}"
              f"{'speedup':>9}{'max|dd| mm':>11}{'vol ok':>8}{'raw ok':>8}{'max|dv|':>8}{'agree':>7}")
    print(header + "   (ms per grasp: depth + volume)")
    for name in args.objects:
        mesh = OBJECTS[name]()
        grasps = grasps_near(hand, mesh, args.grasps, args.seed)
        evaluator, setup = timed(ContactEvaluator, hand, mesh, args.pitch)
        raw_evaluator = ContactEvaluator(hand, mesh, args.pitch, voxels="trimesh")
        evaluator.penetration_depth(grasps[:2])  # warm up
        runs = [(timed(evaluator.penetration_depth, grasps), timed(evaluator.penetration_volume, grasps))
                for _ in range(3)]
        (depth, _), (volume, _) = runs[0]
        t_depth = float(np.median([r[0][1] for r in runs]))
        t_volume = float(np.median([r[1][1] for r in runs]))
        raw_volume = raw_evaluator.penetration_volume(grasps)
        reference, ref_setup = timed(Reference, hand, mesh, args.pitch)
        n = len(grasps)
        ref_depth, ref_volume, ref_raw = np.zeros(n), np.zeros(n), np.zeros(n)
        start = time.perf_counter()
        for k in range(n):
            ref_depth[k] = reference.depth(grasps[k])
            ref_volume[k], ref_raw[k] = reference.volumes(grasps[k])
        t_ref = time.perf_counter() - start
        ours_ms, ref_ms = (t_depth + t_volume) / n * 1e3, t_ref / n * 1e3
        max_dd = np.abs(depth - ref_depth).max() * 1e3
        vol_ok = int(np.isclose(volume, ref_volume, rtol=0.05, atol=1e-12).sum())
        raw_ok = int(np.isclose(raw_volume, ref_raw, rtol=0.05, atol=1e-12).sum())
        cube = args.pitch**3
        voxel_gap = int(max(np.abs(volume - ref_volume).max(), np.abs(raw_volume - ref_raw).max()) / cube + 0.5)
        within = np.isclose(volume, ref_volume, rtol=0.05, atol=1.01 * cube) & np.isclose(
            raw_volume, ref_raw, rtol=0.05, atol=1.01 * cube)
        agree = max_dd < 0.1 and within.all()
        print(f"{name:<9}{len(mesh.faces):>6}{(depth > 0).mean() * 100:>5.0f}%{setup:>9.2f}{ref_setup:>10.2f}"
              f"{ours_ms:>10.2f}{ref_ms:>9.1f}{ref_ms / ours_ms:>8.0f}x{max_dd:>11.5f}{vol_ok:>8}{raw_ok:>8}{voxel_gap:>8}"
              f"{'yes' if agree else 'NO':>7}")
        print(f"{'':<9}depth mean {depth.mean() * 100:.2f} cm (ref {ref_depth.mean() * 100:.2f}); volume mean "
              f"{volume.mean() * 1e6:.2f} cm^3 (ref {ref_volume.mean() * 1e6:.2f}), raw grid "
              f"{raw_volume.mean() * 1e6:.2f} (ref {ref_raw.mean() * 1e6:.2f}); "
              f"nicag {t_depth / n * 1e3:.2f} ms depth + {t_volume / n * 1e3:.2f} ms volume")
    print("\npen.: grasps with depth > 0. setup: once per object (nicag: ContactEvaluator; ref: voxelize, fill,")
    print("contains). nicag ms: median of 3 runs over all grasps; ref ms: one pass. vol ok / raw ok: grasps whose")
    print("volume is within 5 % of the reference's (voxel centres inside the object / the raw filled grid).")
    print("max|dv|: largest difference in voxels. agree: max |depth difference| < 0.1 mm and every volume within")
    print("5 % or one voxel (trimesh's ray test misplaces points within a micrometre of a face).")


if __name__ == "__main__":
    main()
