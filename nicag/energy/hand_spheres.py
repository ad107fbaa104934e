"""A hand as seen by grasp optimization: contact pads and a sphere cover of its links.

Everything is in link frames, derived from the URDF geometry and the HandFrames, so any
registered hand works:

- pads: one point per finger link on its inner (palmar) side, the side that leads when
  the finger closes; the optimizer pulls a few of them onto the object;
- spheres: every link's collision geometry covered by spheres (a sphere is itself, a
  cylinder a row of spheres of its radius, a box or a mesh a grid of spheres of half its
  thinnest extent, inside its box, except a closed mesh that such a grid overreaches:
  spheres inside it chosen to cover its surface, `_mesh_cover`; spaced half a radius, so
  the cover's surface lies within a tenth of a radius of the true one, or wider where
  that would take more than `MAX_SPHERES_PER_SHAPE` spheres, or `MAX_SPHERES_PER_HAND`
  for the hand), for the object-inside-hand and finger-finger terms;
- the opposing finger: the one whose pads close against the mean of the others (the thumb).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nicag.errors import InputError

# spheres covering one shape, and a whole hand, at most: the finger-finger term compares
# every pair of a batch of poses (13,553 spheres on a public 16-joint hand of thin boxes
# asked for 50 GB); a hand above the total gets fewer per shape
MAX_SPHERES_PER_SHAPE = 64
MAX_SPHERES_PER_HAND = 600
MESH_COVERS = ("inside", "box")


@dataclass(frozen=True)
class HandSpheres:
    """pad_link (P,) link index (kinematics order), pad_point (P, 3) local, pad_finger (P,),
    pad_distal (P,) bool (the last link of its finger); sphere_link (S,), sphere_centre
    (S, 3) local, sphere_radius (S,), sphere_finger (S,) (-1: palm); opposing: finger index."""

    pad_link: np.ndarray
    pad_point: np.ndarray
    pad_finger: np.ndarray
    pad_distal: np.ndarray
    sphere_link: np.ndarray
    sphere_centre: np.ndarray
    sphere_radius: np.ndarray
    sphere_finger: np.ndarray
    opposing: int


def hand_spheres(hand, frames, pad_links: int = 2, mesh_cover: str = "inside") -> HandSpheres:
    """The pads of the last `pad_links` links of every finger, and the sphere cover.

    mesh_cover: how mesh links are covered, "inside" (spheres inside the mesh, none reaching
    out; the default) or "box" (a grid in the mesh's bounding box, as before 2026-12-24)."""
    if mesh_cover not in MESH_COVERS:
        raise InputError(f"unknown mesh cover {mesh_cover!r}; covers: {', '.join(MESH_COVERS)}")
    import torch

    spec = hand.spec
    kin = hand.kinematics(dtype=torch.float64)
    fingers = [name for name in frames.fingers if name is not None]  # None: joints of the palm or wrist
    depth = _link_depths(hand)
    link_index = {name: k for k, name in enumerate(kin.link_names)}
    open_theta = torch.tensor(spec.pregrasp)
    nearly_closed = torch.tensor(spec.couple(spec.pregrasp + 0.2 * (spec.closed - spec.pregrasp)))
    with torch.no_grad():
        poses_open, points_open = (x.numpy() for x in kin.link_poses_and_surface_points(open_theta))
        points_closing = kin.surface_points(nearly_closed).numpy()
    surface_link = np.array(kin.surface_links)

    pad_link, pad_point, pad_finger, pad_distal, pad_motion = [], [], [], [], []
    for f, finger in enumerate(fingers):
        links = sorted((link for link in spec.geometry_links if frames.link_finger.get(link) == finger),
                       key=lambda link: depth[link])
        for k, link in enumerate(links[-pad_links:]):
            mask = surface_link == link
            pose = poses_open[link_index[link]]
            motion = (points_closing[mask] - points_open[mask]).mean(0)
            if np.linalg.norm(motion) < 1e-9:
                continue  # a link that does not move when the hand closes has no inner side
            local = (points_open[mask] - pose[:3, 3]) @ pose[:3, :3]
            lead = pose[:3, :3].T @ motion / np.linalg.norm(motion)
            centre = local.mean(0)  # the link's middle, pushed out to its leading face
            pad_link.append(link_index[link])
            pad_point.append(centre + ((local @ lead).max() - centre @ lead) * lead)
            pad_finger.append(f)
            pad_distal.append(k == len(links[-pad_links:]) - 1)
            pad_motion.append(motion / np.linalg.norm(motion))
    pad_finger_a, pad_motion_a = np.array(pad_finger), np.array(pad_motion)
    # the opposing finger: its pads' closing motion points most against the others'
    agreement = [pad_motion_a[pad_finger_a == f].mean(0) @ pad_motion_a[pad_finger_a != f].mean(0)
                 if (pad_finger_a == f).any() and (pad_finger_a != f).any() else math.inf
                 for f in range(len(fingers))]

    shapes = [(link, geometry) for link in spec.geometry_links for geometry in hand.urdf_info.geometry[link]]
    covers = [_cover(geometry, mesh_cover=mesh_cover) for _, geometry in shapes]
    if sum(map(len, covers)) > MAX_SPHERES_PER_HAND:  # many thin shapes: fewer spheres each
        cap = max(4, MAX_SPHERES_PER_HAND // len(shapes))
        covers = [_cover(geometry, cap, mesh_cover) for _, geometry in shapes]
    sphere_link, centre, radius, sphere_finger = [], [], [], []
    for (link, geometry), cover in zip(shapes, covers):
        finger = frames.link_finger.get(link)
        for c, r in cover:
            sphere_link.append(link_index[link])
            centre.append(c)
            radius.append(r)
            sphere_finger.append(fingers.index(finger) if finger in fingers else -1)
    return HandSpheres(np.array(pad_link), np.array(pad_point), pad_finger_a, np.array(pad_distal),
                       np.array(sphere_link), np.array(centre), np.array(radius), np.array(sphere_finger),
                       int(np.argmin(agreement)))


def _cover(geometry, cap: int | None = None, mesh_cover: str = "inside") -> list[tuple[np.ndarray, float]]:
    """(centre in the link frame, radius) of spheres inside one collision geometry, at
    most `cap` (default MAX_SPHERES_PER_SHAPE) of them; a mesh by `mesh_cover`."""
    cap = cap or MAX_SPHERES_PER_SHAPE
    origin = np.asarray(geometry.origin, dtype=np.float64)
    if geometry.kind == "mesh" and mesh_cover == "inside":
        return _mesh_cover(geometry, cap)
    if geometry.kind == "sphere":
        local = [(np.zeros(3), float(geometry.size[0]))]
    elif geometry.kind == "cylinder":  # along the geometry's z
        r, length = (float(v) for v in geometry.size)
        n = min(cap, max(1, int(math.ceil(max(length - 2 * r, 0.0) / (r / 2))) + 1))
        half = max(length / 2 - r, 0.0)
        local = [(np.array([0.0, 0.0, z]), r) for z in np.linspace(-half, half, n)]
    else:  # box, or a mesh by its bounding box
        if geometry.kind == "box":
            low, high = -np.asarray(geometry.size) / 2, np.asarray(geometry.size) / 2
        else:
            from nicag.geometry import geometry_mesh

            mesh = geometry_mesh(geometry)
            bounds = np.linalg.inv(origin) @ np.c_[mesh.bounds, np.ones(2)].T
            low, high = bounds[:3].min(1), bounds[:3].max(1)
        r = float((high - low).min() / 2)
        spacing = r / 2

        def counts(step):
            return [max(1, int(math.ceil((hi - lo - 2 * r) / step)) + 1) for lo, hi in zip(low, high)]

        # a thin plate (a palm 2 mm thick) would take thousands of its small spheres:
        # spaced wider instead, the exact contact check judges the grasps in the end
        while math.prod(counts(spacing)) > cap:
            spacing *= 1.25
        axes = [np.linspace(lo + r, hi - r, n) for (lo, hi), n in zip(zip(low, high), counts(spacing))]
        local = [(np.array(p), r) for p in np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)]
    return [(origin[:3, :3] @ c + origin[:3, 3], r) for c, r in local]


def _link_depths(hand) -> dict:
    """{link: joints between it and the root}."""
    parent = {j.child: j.parent for j in hand.urdf_info.joints}

    def depth(link):
        return 0 if link not in parent else 1 + depth(parent[link])

    return {link: depth(link) for link in hand.urdf_info.links}


# a mesh link's spheres: candidate centres on a grid of this share of its thinnest extent
MESH_GRID_SHARE = 0.2
MESH_GRID_POINTS = 20000  # candidate centres at most (the grid is spaced wider beyond)
MESH_SURFACE_SAMPLES = 400  # surface points the cover is judged on
MESH_COVER_TOLERANCE = 0.2  # a surface point is covered within this share of the thinnest half-extent
MESH_COVERED_SHARE = 0.97  # spheres are added until this share of the surface points is covered
MESH_BOX_REACH = 0.001  # a box-grid cover reaching at most this far beyond its mesh is kept
_MESH_COVERS: dict = {}


def _mesh_cover(geometry, cap: int) -> list[tuple[np.ndarray, float]]:
    """A closed mesh's spheres, in the link frame: its box-grid cover where no sphere of
    it reaches more than MESH_BOX_REACH beyond the mesh, else spheres inside the mesh
    chosen greedily to cover its surface; the box grid for a mesh that is not closed.

    A box grid of spheres of half the thinnest extent reaches beyond a curved or slanted
    link (an Inspire finger's by 7-22 mm, the Barrett palm's by 27 mm): the penetration
    term then keeps the real link that far from the object while its pads are asked to
    touch it. Each sphere here is centred inside the mesh with the radius of its distance
    to the surface, so none reaches out; spheres are added where they cover the most
    surface points not yet within MESH_COVER_TOLERANCE of a sphere, until
    MESH_COVERED_SHARE are or `cap` spheres are placed. Cached per mesh file, scale,
    origin and cap."""
    key = (str(geometry.mesh_path), tuple(geometry.scale), np.asarray(geometry.origin, dtype=np.float64).tobytes(), cap)
    if key in _MESH_COVERS:
        return _MESH_COVERS[key]
    import trimesh

    from nicag.geometry import geometry_mesh

    boxed = _cover(geometry, cap, "box")
    mesh = geometry_mesh(geometry)
    if not mesh.is_watertight or mesh.volume <= 0:
        _MESH_COVERS[key] = boxed
        return boxed
    box_centres = np.array([c for c, _ in boxed])
    box_radius = np.array([r for _, r in boxed])
    if (box_radius - trimesh.proximity.signed_distance(mesh, box_centres)).max() <= MESH_BOX_REACH:
        _MESH_COVERS[key] = boxed  # the box grid fits this mesh (a fingertip block): fewer spheres
        return boxed
    low, high = mesh.bounds
    thin = float((high - low).min())
    step = MESH_GRID_SHARE * thin
    while math.prod(int(math.ceil((hi - lo) / step)) + 1 for lo, hi in zip(low, high)) > MESH_GRID_POINTS:
        step *= 1.25
    axes = [np.arange(lo + step / 2, hi, step) for lo, hi in zip(low, high)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    grid = grid[mesh.contains(grid)]
    if not len(grid):
        _MESH_COVERS[key] = boxed
        return boxed
    radius = trimesh.proximity.signed_distance(mesh, grid)  # positive inside
    keep = radius > 0.1 * thin / 2
    centres, radius = (grid[keep], radius[keep]) if keep.any() else (grid, np.abs(radius))
    surface, _ = trimesh.sample.sample_surface(mesh, MESH_SURFACE_SAMPLES, seed=0)
    reach = np.linalg.norm(surface[None] - centres[:, None], axis=-1) - radius[:, None]  # (C, N)
    covers = reach <= MESH_COVER_TOLERANCE * thin / 2
    covered = np.zeros(len(surface), dtype=bool)
    chosen: list[int] = []
    while len(chosen) < cap and covered.mean() < MESH_COVERED_SHARE:
        gain = (covers & ~covered).sum(1)
        best = int(np.argmax(gain + 1e-6 * radius))  # equal gains: the larger sphere
        if gain[best] == 0:
            break
        chosen.append(best)
        covered |= covers[best]
    cover = [(centres[k].copy(), float(radius[k])) for k in chosen]
    _MESH_COVERS[key] = cover
    return cover
