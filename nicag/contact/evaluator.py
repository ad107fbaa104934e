"""Penetration, distance and contact of many grasps of one hand on one object."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nicag.contact._solids import (
    Cells, PartSurfaces, Primitive, VoxelIndex, _ranges, _voxel_margin, count_inside_union, depth_in_solids, near_object, solid,
    surface_samples)
from nicag.contact.surface import _check_pitch, surface_of
from nicag.errors import InputError

DEFAULT_CONTACT_TOLERANCE = 0.002  # metres
# Surface samples of the hand's parts and of the object: the fine ones leave no surface
# point farther than about 1 mm from a sample; coarse ones, one per 6 mm cube, bound the
# depths of the fine ones around them so that only a few cells are measured finely.
COARSE_SPACING = 0.006
FINE_SPACING = 0.0012
MAX_OBJECT_SAMPLES = 1_000_000  # beyond this the object's lattice coarsens (its covering grows)
CHUNK_POINTS = 200_000  # posed coarse samples handled at once


def object_cells(surface) -> Cells:
    """The object's vertices and a lattice on its triangles at FINE_SPACING as Cells, kept on
    the ClosedSurface so that every entry point uses the same samples; `.covering` is their
    covering radius and `.tree` a cKDTree of the coarse points."""
    cached = getattr(surface, "_depth_cells", None)
    if cached is None:
        from scipy.spatial import cKDTree

        points, covering = surface_samples(surface.mesh, FINE_SPACING, MAX_OBJECT_SAMPLES)
        cached = Cells(points, COARSE_SPACING)
        cached.covering, cached.tree = covering, cKDTree(cached.coarse)
        surface._depth_cells = cached
    return cached


def overlap_depth(surface, parts: PartSurfaces, solids: list, poses: np.ndarray, n_links: int,
                  per_link: bool) -> np.ndarray:
    """(B,) or (B, L) metres: the deepest overlap of the posed hand and the object.

    The larger of two depths: the object's surface inside a part of the hand (distance to
    that part's surface, over the object's fixed samples) and the hand's surface inside the
    object (distance to the object's surface, over `parts`' samples). poses (B, L, 4, 4):
    link poses; solid k belongs to link parts.part_link[k] and is defined in its frame.
    Parts whose bounding sphere is clear of the object are skipped by both.
    """
    batch, link = len(poses), parts.part_link
    posed = poses[:, link]
    rotations, translations = posed[..., :3, :3], posed[..., :3, 3]
    near = near_object(surface, solids, rotations, translations)
    cells = object_cells(surface)
    group_of = np.arange(batch)[:, None] * n_links + link[None] if per_link else np.repeat(
        np.arange(batch)[:, None], len(solids), axis=1)
    n_groups = batch * n_links if per_link else batch
    depth = np.zeros(n_groups)
    np.maximum.at(depth, group_of.ravel(),
                  depth_in_solids(cells, cells.tree, solids, rotations, translations, near).ravel())
    pairs = np.argwhere(near)
    sizes = np.diff(parts.part_start)[pairs[:, 1]] if len(pairs) else np.zeros(0, dtype=np.intp)
    first = 0
    while first < len(pairs):  # chunks of about CHUNK_POINTS posed coarse samples
        last = first + max(1, int(np.searchsorted(np.cumsum(sizes[first:]), CHUNK_POINTS)))
        b, k = pairs[first:last, 0], pairs[first:last, 1]
        depth = _hand_in_object(surface, parts, rotations[b, k], translations[b, k], k, group_of[b, k], depth)
        first = last
    return depth.reshape(batch, n_links) if per_link else depth


def _hand_in_object(surface, parts, rotation, translation, k, group, depth) -> np.ndarray:
    """Raise `depth` (per group) to the deepest fine sample of parts k (posed by rotation,
    translation; one row per part) inside the object: the coarse samples first, then the
    fine samples of the cells whose bound could beat the depth found."""
    coarse, which = _ranges(parts.part_start[k], parts.part_start[k + 1])
    posed = np.einsum("kij,kj->ki", rotation[which], parts.coarse[coarse]) + translation[which]
    depth, bound = surface.max_depth(posed, group[which], len(depth), bounds=True, floor=depth)
    cell_bound = bound + parts.reach[coarse]
    keep = np.flatnonzero(cell_bound > np.maximum(depth[group[which]], surface.tolerance))
    if keep.size == 0:
        return depth
    fine, cell = _ranges(parts.start[coarse[keep]], parts.start[coarse[keep] + 1])
    owner = which[keep][cell]
    limit = bound[keep][cell] + parts.gap[fine]  # 1-Lipschitz: no deeper than its coarse point's bound
    hopeful = np.flatnonzero(limit > np.maximum(depth[group[owner]], surface.tolerance))
    fine, owner, limit = fine[hopeful], owner[hopeful], limit[hopeful]
    posed = np.einsum("kij,kj->ki", rotation[owner], parts.fine[fine]) + translation[owner]
    return surface.max_depth(posed, group[owner], len(depth), floor=depth, limit=limit)


@dataclass(frozen=True)
class Contacts:
    """Per grasp and link: signed distance to the object and whether the link penetrates it.

    distance (..., L) metres: the FCL distance when the link is clear of the object,
    minus the link's penetration depth (the deepest overlap of its parts) when that is
    positive, and 0 when FCL finds the link crossing the surface with a depth of 0.
    """

    links: tuple[str, ...]
    distance: np.ndarray
    penetrating: np.ndarray
    tolerance: float

    @property
    def touching(self) -> np.ndarray:
        """(..., L) bool: the link is within `tolerance` of the object, or penetrates it."""
        return (self.distance <= self.tolerance) | self.penetrating

    @property
    def min_distance(self) -> np.ndarray:
        """(...,) signed distance of the closest link."""
        return self.distance.min(axis=-1)

    def touching_links(self, index=()) -> tuple[str, ...]:
        """Names of the links touching the object in grasp `index` of the batch (omit it
        for a single grasp)."""
        return tuple(name for name, hit in zip(self.links, self.touching[index]) if hit)


def _fcl_bvh(mesh):
    import fcl

    model = fcl.BVHModel()
    model.beginModel(len(mesh.vertices), len(mesh.faces))
    model.addSubModel(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32))
    model.endModel()
    return model


def _fcl_shape(geometry):
    """(FCL geometry, its pose in the link frame) of one URDF collision shape."""
    import fcl

    from nicag.geometry import geometry_mesh

    if geometry.kind == "box":
        return fcl.Box(*geometry.size), geometry.origin
    if geometry.kind == "cylinder":
        return fcl.Cylinder(*geometry.size), geometry.origin
    if geometry.kind == "sphere":
        return fcl.Sphere(geometry.size[0]), geometry.origin
    return _fcl_bvh(geometry_mesh(geometry)), np.eye(4)  # geometry_mesh applies the origin


class ContactEvaluator:
    """Penetration depth and volume, distances and contacts of grasps on one object.

    Everything that depends only on the object (its exact inside test, its voxel centres,
    its FCL BVH) and on the hand (its closed parts, FCL shapes, surface points) is built
    once here; each call then takes a batch of grasps (`nicag.Grasp`, batch shape (...)).

    hand: a Hand, HandSpec or registered name. object_mesh: a closed trimesh.Trimesh or an
    object with a `.mesh`. pitch: voxel size (m) of penetration_volume. voxels: "inside"
    (lattice points inside the object) or "trimesh" (`mesh.voxelized(pitch).fill()`).

    The depth is the deepest overlap of the two solids (see `overlap_depth`). The hand's
    boxes, cylinders and spheres are exact solids for inside tests and distances (mesh
    geometry goes through ClosedSurface); the hand's surface samples lie on the meshed
    parts of `Hand.link_meshes`, in each link's frame, and the object's surface samples
    are kept with its ClosedSurface. A voxel inside two overlapping parts counts once.
    """

    def __init__(self, hand, object_mesh, pitch: float = 0.005, voxels: str = "inside"):
        import torch

        import nicag
        from nicag.geometry import geometry_mesh

        self.hand = nicag.load_hand(hand)
        self.surface = surface_of(object_mesh, "object mesh")
        self.pitch = _check_pitch(pitch)
        self.voxels = voxels
        self.voxel_centres = self.surface.voxel_centres(self.pitch, voxels)
        self._voxels = {(self.pitch, voxels): VoxelIndex(self.voxel_centres, self.pitch)}
        self._kin = self.hand.kinematics(dtype=torch.float64)
        self.links = tuple(self.hand.spec.geometry_links)
        self._link_frame = [self._kin.link_names.index(link) for link in self.links]
        self._solids, self._solid_link, self._shapes, part_meshes = [], [], [], []
        for k, link in enumerate(self.links):
            for geometry in self.hand.urdf_info.geometry[link]:
                mesh = geometry_mesh(geometry)
                part_meshes.append(mesh)
                exact = geometry.kind in ("box", "cylinder", "sphere")
                self._solids.append(Primitive(geometry.kind, geometry.size, geometry.origin) if exact
                                    else solid(mesh, f"{link} {geometry.kind}"))
                self._solid_link.append(k)
                self._shapes.append((k, *_fcl_shape(geometry)))
        self._solid_link = np.array(self._solid_link, dtype=np.intp)
        # The hand's surface samples lie on the meshed parts, as for Hand.link_meshes, so that
        # penetration_depth(hand.link_meshes(grasp), ...) samples the same points.
        self._parts = PartSurfaces(part_meshes, self._solid_link, COARSE_SPACING, FINE_SPACING)
        self._object_cells = object_cells(self.surface)
        self._object_bvh = _fcl_bvh(self.surface.mesh)

    def __repr__(self) -> str:
        return f"ContactEvaluator({self.hand.spec.name!r}, {self.surface.name}, pitch={self.pitch})"

    # ---- inputs and poses --------------------------------------------------------------
    def _grasps(self, grasps):
        import torch

        from nicag.grasp import Grasp

        if not isinstance(grasps, Grasp):
            raise InputError(f"grasps must be a nicag.Grasp, got {type(grasps).__name__}")
        if grasps.dof != self.hand.spec.dof:
            spec = self.hand.spec
            raise InputError(f"grasps have {grasps.dof} joint angles but hand {spec.name!r} has {spec.dof}")
        if not all(bool(torch.isfinite(x).all()) for x in (grasps.t, grasps.q, grasps.theta)):
            raise InputError("grasps contain NaN or inf")
        batch = tuple(grasps.batch_shape)
        flat = grasps.to(dtype=torch.float64)
        flat = Grasp(flat.t.reshape(-1, 3), flat.q.reshape(-1, 4), flat.theta.reshape(-1, grasps.dof))
        return flat, batch

    def _link_poses(self, grasps) -> np.ndarray:
        """(B, L, 4, 4) world poses of the geometry links."""
        import torch

        with torch.no_grad():
            poses = self._kin.link_poses_tensor(grasps.theta, wrist=grasps)
        return poses[:, self._link_frame].numpy()

    # ---- metrics -------------------------------------------------------------------------
    def _depths(self, poses, per_link: bool) -> np.ndarray:
        return overlap_depth(self.surface, self._parts, self._solids, poses, len(self.links), per_link)

    def penetration_depth(self, grasps) -> np.ndarray:
        """(...,) metres: per grasp, the deepest overlap of hand and object: the deepest
        point of the hand's surface inside the object, or of the object's surface inside a
        part of the hand, whichever is deeper; 0 when they do not overlap."""
        flat, batch = self._grasps(grasps)
        return self._depths(self._link_poses(flat), per_link=False).reshape(batch)

    def link_penetration_depth(self, grasps) -> np.ndarray:
        """(..., L) metres: the same per link (order `links`); the grasp's depth is their maximum."""
        flat, batch = self._grasps(grasps)
        return self._link_depths(flat).reshape(batch + (len(self.links),))

    def _link_depths(self, flat) -> np.ndarray:
        return self._depths(self._link_poses(flat), per_link=True)

    def _volume(self, poses, pitch: float, voxels: str) -> np.ndarray:
        key = (pitch, voxels)
        if key not in self._voxels:  # built on the first call for each pitch
            self._voxels[key] = VoxelIndex(self.surface.voxel_centres(pitch, voxels), pitch)
        index = self._voxels[key]
        if len(index.points) == 0:
            return np.zeros(len(poses))
        posed = poses[:, self._solid_link]  # parts are defined in their link frame
        rotations, translations = posed[..., :3, :3], posed[..., :3, 3]
        near = near_object(self.surface, self._solids, rotations, translations, _voxel_margin(pitch, voxels))
        return count_inside_union(index, self._solids, rotations, translations, near) * pitch**3

    def penetration_volume(self, grasps) -> np.ndarray:
        """(...,) cubic metres: object voxel centres inside any part of the hand, times pitch^3."""
        flat, batch = self._grasps(grasps)
        return self._volume(self._link_poses(flat), self.pitch, self.voxels).reshape(batch)

    def overlap(self, grasps, pitch: float = 0.002) -> tuple[np.ndarray, np.ndarray]:
        """(depth (...,) m, volume (...,) m^3): the penetration depth, and the volume of the
        hand-object intersection: the object's lattice points at `pitch` inside any part of
        the hand, times pitch^3 (at 2 mm a 4 mm plate pierced by fingers keeps its volume).
        One posing of the hand serves both."""
        flat, batch = self._grasps(grasps)
        pitch = _check_pitch(pitch)
        poses = self._link_poses(flat)
        depth = self._depths(poses, per_link=False)
        return depth.reshape(batch), self._volume(poses, pitch, "inside").reshape(batch)

    # ---- FCL distances and contacts ----------------------------------------------------
    def _signed_distances(self, flat) -> tuple[np.ndarray, np.ndarray]:
        import fcl

        depth = self._link_depths(flat)
        poses = self._link_poses(flat)
        n, n_links = depth.shape
        clearance = np.full((n, n_links), np.inf)
        colliding = np.zeros((n, n_links), dtype=bool)
        target = fcl.CollisionObject(self._object_bvh, fcl.Transform())
        bodies = [(k, local, fcl.CollisionObject(shape, fcl.Transform())) for k, shape, local in self._shapes]
        collide_request, distance_request = fcl.CollisionRequest(), fcl.DistanceRequest()
        for b in range(n):
            for k, local, body in bodies:
                if colliding[b, k]:
                    continue
                pose = poses[b, k] @ local
                body.setTransform(fcl.Transform(pose[:3, :3], pose[:3, 3]))
                if fcl.collide(body, target, collide_request, fcl.CollisionResult()):
                    colliding[b, k], clearance[b, k] = True, 0.0
                else:
                    gap = fcl.distance(body, target, distance_request, fcl.DistanceResult())
                    clearance[b, k] = min(clearance[b, k], gap)
        # A link wholly inside the object meets no triangle: its inside points say it penetrates.
        signed = np.where(depth > 0, -depth, clearance)
        return signed, colliding | (depth > 0)

    def distance(self, grasps) -> np.ndarray:
        """(..., L) metres: signed distance of each link (order `links`) to the object; see Contacts."""
        flat, batch = self._grasps(grasps)
        return self._signed_distances(flat)[0].reshape(batch + (len(self.links),))

    def contacts(self, grasps, tolerance: float = DEFAULT_CONTACT_TOLERANCE) -> Contacts:
        """Contacts: per grasp and link, signed distance, touching (within `tolerance` m) and penetrating."""
        tolerance = float(tolerance)
        if not np.isfinite(tolerance) or tolerance < 0:
            raise InputError(f"contact tolerance must be a non-negative number of metres, got {tolerance!r}")
        flat, batch = self._grasps(grasps)
        signed, penetrating = self._signed_distances(flat)
        shape = batch + (len(self.links),)
        return Contacts(self.links, signed.reshape(shape), penetrating.reshape(shape), tolerance)

