"""The hand as a union of closed solids, and how many points lie inside that union."""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence

import numpy as np

from nicag.contact.surface import ClosedSurface
from nicag.errors import InputError


class ConvexSolid:
    """A convex closed mesh as the intersection of its faces' half-spaces (exact for the mesh)."""

    def __init__(self, mesh):
        sign = 1.0 if mesh.volume >= 0 else -1.0  # outward normals even for an inverted mesh
        normals = sign * mesh.face_normals
        offsets = np.einsum("ij,ij->i", normals, mesh.triangles[:, 0])
        self.planes = np.unique(np.round(np.c_[normals, offsets], 12), axis=0)
        self.centre = mesh.bounds.mean(axis=0)
        self.radius = float(np.linalg.norm(mesh.vertices - self.centre, axis=1).max())
        # Within the inscribed ball every point is inside: only the shell needs the planes.
        self.inner_radius = float(max(0.0, (self.planes[:, 3] - self.planes[:, :3] @ self.centre).min()))

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool for points in the solid's own frame (faces count as inside)."""
        dist2 = np.einsum("ij,ij->i", points - self.centre, points - self.centre)
        inside = dist2 <= self.inner_radius**2
        shell = np.flatnonzero(~inside & (dist2 <= self.radius**2))
        inside[shell] = (points[shell] @ self.planes[:, :3].T <= self.planes[:, 3]).all(axis=1)
        return inside


class MeshSolid:
    """A non-convex closed mesh, tested exactly through its ClosedSurface."""

    def __init__(self, mesh, name: str):
        self.surface = ClosedSurface(mesh, name)
        self.centre = mesh.bounds.mean(axis=0)
        self.radius = float(np.linalg.norm(mesh.vertices - self.centre, axis=1).max())

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool for points in the solid's own frame."""
        return self.surface.contains(points)


def solid(mesh, name: str):
    """ConvexSolid or MeshSolid of one closed mesh; InputError naming it if it is open."""
    if not np.isfinite(mesh.vertices).all():
        raise InputError(f"{name} has NaN or inf vertex coordinates")
    if not mesh.is_watertight:
        raise InputError(f"{name} is not closed, so it has no inside; the hand must be made of closed parts")
    return ConvexSolid(mesh) if mesh.is_convex else MeshSolid(mesh, name)


def hand_solids(hand_mesh) -> list:
    """The closed parts of a hand mesh: each connected component of a Trimesh, or of each
    mesh in a sequence or mapping (e.g. `Hand.link_meshes(grasp)`)."""
    import trimesh

    if isinstance(hand_mesh, trimesh.Trimesh):
        named = [("hand mesh", hand_mesh)]
    elif isinstance(hand_mesh, Mapping):
        named = [(f"hand mesh {key!r}", mesh) for key, mesh in hand_mesh.items()]
    elif isinstance(hand_mesh, Sequence) and not isinstance(hand_mesh, str):
        named = [(f"hand mesh {k}", mesh) for k, mesh in enumerate(hand_mesh)]
    else:
        kind = type(hand_mesh).__name__
        raise InputError(f"hand mesh must be a trimesh.Trimesh (or a list or dict of them), got {kind}")
    solids = []
    for name, mesh in named:
        if not isinstance(mesh, trimesh.Trimesh):
            raise InputError(f"{name} must be a trimesh.Trimesh, got {type(mesh).__name__}")
        if len(mesh.faces) == 0:
            raise InputError(f"{name} has no triangles")
        if not np.isfinite(mesh.vertices).all():
            raise InputError(f"{name} has NaN or inf vertex coordinates")
        if not mesh.is_watertight:  # checked whole: splitting would patch small holes
            raise InputError(f"{name} is not closed, so it has no inside; the hand must be made of closed parts")
        parts = mesh.split(only_watertight=False)
        for k, part in enumerate(parts):
            solids.append(solid(part, f"{name} component {k}" if len(parts) > 1 else name))
    return solids


def count_inside_union(
    points: np.ndarray, tree, solids: list, rotations: np.ndarray, translations: np.ndarray
) -> np.ndarray:
    """(B,) how many of `points` lie inside at least one solid, per pose of the solids.

    tree: a cKDTree of points. rotations (B, S, 3, 3) and translations (B, S, 3) place
    solid s (defined in its own frame) in the points' frame for batch entry b.
    """
    batch, n_solids = rotations.shape[:2]
    centres = np.einsum("bsij,sj->bsi", rotations, np.array([s.centre for s in solids])) + translations
    radii = np.tile(np.array([s.radius for s in solids]) * (1 + 1e-9), batch)
    near = tree.query_ball_point(centres.reshape(-1, 3), radii).reshape(batch, n_solids)
    dense = batch * len(points) <= 50_000_000  # a (batch, points) bool table, else sorted keys
    table = np.zeros((batch, len(points)), dtype=bool) if dense else None
    hits = []
    for k, part in enumerate(solids):
        lists = near[:, k]
        sizes = np.fromiter(map(len, lists), dtype=np.intp, count=batch)
        if not sizes.any():
            continue
        index = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.intp, count=int(sizes.sum()))
        owner = np.repeat(np.arange(batch), sizes)
        local = np.einsum("kji,kj->ki", rotations[owner, k], points[index] - translations[owner, k])
        inside = part.contains(local)
        if dense:
            table[owner[inside], index[inside]] = True
        else:
            hits.append(owner[inside] * len(points) + index[inside])
    if dense:
        return table.sum(axis=1)
    if not hits:
        return np.zeros(batch, dtype=np.int64)
    return np.bincount(np.unique(np.concatenate(hits)) // len(points), minlength=batch)
