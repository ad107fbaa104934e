"""Penetration and contact between a posed hand and an object.

penetration_depth: among the hand's surface points inside the object, the largest
distance to the object's surface (0 if none is inside). penetration_volume: the object
voxelized at `pitch`; the voxels whose centres are inside the hand, times pitch^3. Both
need a closed (watertight) object mesh; an open one is refused with InputError.

For many grasps of one object use ContactEvaluator, which also gives FCL distances and
contacts per link. Meshes are trimesh.Trimesh, or objects with a `.mesh` Trimesh.
"""

from __future__ import annotations

import numpy as np

from nicag.contact.evaluator import DEFAULT_CONTACT_TOLERANCE, ContactEvaluator, Contacts
from nicag.contact._solids import count_inside_union, hand_solids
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
    """Metres: the largest distance to the object's surface among the hand's vertices that
    lie inside the object; 0 if none does.

    hand_mesh: a trimesh.Trimesh (its vertices are used) or an (N, 3) array of surface
    points, e.g. one grasp of `HandKinematics.surface_points`. object_mesh: a closed
    Trimesh or an object with a `.mesh`. Exact: closest points on the object's triangles.
    """
    points = _hand_points(hand_mesh)
    surface = surface_of(object_mesh, "object mesh")
    return float(surface.max_depth(points)[0]) if len(points) else 0.0


def penetration_volume(hand_mesh, object_mesh, pitch: float = 0.005, voxels: str = "inside") -> float:
    """Cubic metres: the object's voxels at `pitch` whose centres lie inside the hand, times pitch^3.

    hand_mesh: a trimesh.Trimesh made of closed parts, such as `Hand.mesh(grasp)`, or a
    list or dict of them (`Hand.link_meshes(grasp)`); a centre counts when it is inside
    any part, so overlapping parts are neither double-counted nor cancelled out.
    voxels: "inside" (lattice points k * pitch strictly inside the object) or "trimesh"
    (the centres of `object_mesh.voxelized(pitch).fill()`, surface voxels included).
    """
    from scipy.spatial import cKDTree

    pitch = _check_pitch(pitch)
    solids = hand_solids(hand_mesh)
    centres = surface_of(object_mesh, "object mesh").voxel_centres(pitch, voxels)
    if len(centres) == 0 or not solids:
        return 0.0
    eye = np.broadcast_to(np.eye(3), (1, len(solids), 3, 3))
    count = count_inside_union(centres, cKDTree(centres), solids, eye, np.zeros((1, len(solids), 3)))[0]
    return float(count * pitch**3)
