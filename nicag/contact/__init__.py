"""Penetration and contact between a posed hand and an object.

penetration_depth: the deepest overlap of hand and object, the larger of the deepest
hand-surface point inside the object and the deepest object-surface point inside a part
of the hand (0 if they do not overlap; for an (N, 3) array of points, the first term
only). penetration_volume: the object voxelized at `pitch`; the voxels whose centres are
inside the hand, times pitch^3. Both need a closed (watertight) object mesh; an open one
is refused with InputError.

For many grasps of one object use ContactEvaluator, which also gives FCL distances and
contacts per link. Meshes are trimesh.Trimesh, or objects with a `.mesh` Trimesh.
"""

from __future__ import annotations

import numpy as np

from nicag.contact.evaluator import (
    COARSE_SPACING, DEFAULT_CONTACT_TOLERANCE, FINE_SPACING, ContactEvaluator, Contacts, overlap_depth)
from nicag.contact._solids import PartSurfaces, VoxelIndex, _voxel_margin, count_inside_union, hand_parts, hand_solids, near_object, solid
from nicag.contact.surface import ClosedSurface, _check_pitch, closed_mesh, surface_of
from nicag.errors import InputError

__all__ = [
    "ClosedSurface",
    "ContactEvaluator",
    "Contacts",
    "DEFAULT_CONTACT_TOLERANCE",
    "closed_mesh",
    "penetration_depth",
    "penetration_volume",
    "surface_of",
]


def _hand_points(hand) -> np.ndarray:
    import trimesh

    if isinstance(hand, trimesh.Trimesh):
        points = np.asarray(hand.vertices, dtype=np.float64)
    else:
        try:
            points = np.asarray(hand, dtype=np.float64)
        except (TypeError, ValueError):
            kind = type(hand).__name__
            raise InputError(f"hand must be a trimesh.Trimesh or an (N, 3) array of points, got {kind}") from None
        if points.ndim != 2 or points.shape[1] != 3:
            raise InputError(f"hand points must have shape (N, 3), got {points.shape}")
    if not np.isfinite(points).all():
        raise InputError("hand mesh has NaN or inf vertex coordinates")
    return points


def penetration_depth(hand_mesh, object_mesh) -> float:
    """Metres: the deepest overlap of the hand and the object, 0 if they do not overlap.

    hand_mesh: a trimesh.Trimesh made of closed parts (`Hand.mesh(grasp)`), or a list or
    dict of them (`Hand.link_meshes(grasp)`): the depth is the larger of the deepest point
    of the hand's surface inside the object (distance to the object's surface) and the
    deepest point of the object's surface inside a part (distance to that part's surface),
    both over fixed surface samples (see docs/contact.md for their spacing). Or an (N, 3)
    array of points: then only the first term, over exactly those points (exact: closest
    points on the object's triangles). object_mesh: a closed Trimesh or an object with a
    `.mesh`.
    """
    import trimesh
    from collections.abc import Mapping

    surface = surface_of(object_mesh, "object mesh")
    is_parts = isinstance(hand_mesh, (trimesh.Trimesh, Mapping)) or (
        isinstance(hand_mesh, (list, tuple)) and hand_mesh and all(isinstance(m, trimesh.Trimesh) for m in hand_mesh))
    if not is_parts:
        points = _hand_points(hand_mesh)
        return float(surface.max_depth(points)[0]) if len(points) else 0.0
    parts, owner = hand_parts(hand_mesh)  # refuses open parts, NaN and other types by name
    solids = [solid(m, f"hand mesh part {k}") for k, m in enumerate(parts)]
    samples = PartSurfaces(parts, owner, COARSE_SPACING, FINE_SPACING)
    n_meshes = int(owner.max()) + 1
    poses = np.broadcast_to(np.eye(4), (1, n_meshes, 4, 4))  # the parts are posed already
    return float(overlap_depth(surface, samples, solids, poses, n_meshes, False)[0])


def penetration_volume(hand_mesh, object_mesh, pitch: float = 0.005, voxels: str = "inside") -> float:
    """Cubic metres: the object's voxels at `pitch` whose centres lie inside the hand, times pitch^3.

    hand_mesh: a trimesh.Trimesh made of closed parts, such as `Hand.mesh(grasp)`, or a
    list or dict of them (`Hand.link_meshes(grasp)`); a centre counts when it is inside
    any part, so overlapping parts are neither double-counted nor cancelled out.
    voxels: "inside" (lattice points k * pitch strictly inside the object) or "trimesh"
    (the centres of `object_mesh.voxelized(pitch).fill()`, surface voxels included).
    """
    pitch = _check_pitch(pitch)
    solids = hand_solids(hand_mesh)
    surface = surface_of(object_mesh, "object mesh")
    centres = surface.voxel_centres(pitch, voxels)
    if len(centres) == 0 or not solids:
        return 0.0
    eye, zero = np.broadcast_to(np.eye(3), (1, len(solids), 3, 3)), np.zeros((1, len(solids), 3))
    near = near_object(surface, solids, eye, zero, _voxel_margin(pitch, voxels))
    return float(count_inside_union(VoxelIndex(centres, pitch), solids, eye, zero, near)[0] * pitch**3)
