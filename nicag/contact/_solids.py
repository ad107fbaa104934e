"""The hand as a union of closed solids: how many points lie inside that union, how deep
points lie inside each solid, and fixed samples of the solids' surfaces."""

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

    def depth(self, points: np.ndarray) -> np.ndarray:
        """(N,) for points in the solid's own frame: the distance to the surface when inside
        (exact: the nearest face plane of a convex solid is where its surface is nearest),
        <= 0 outside."""
        return (self.planes[:, 3] - points @ self.planes[:, :3].T).min(axis=1)


class MeshSolid:
    """A non-convex closed mesh, tested exactly through its ClosedSurface."""

    def __init__(self, mesh, name: str):
        self.surface = ClosedSurface(mesh, name)
        self.centre = mesh.bounds.mean(axis=0)
        self.radius = float(np.linalg.norm(mesh.vertices - self.centre, axis=1).max())

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool for points in the solid's own frame."""
        return self.surface.contains(points)

    def depth(self, points: np.ndarray) -> np.ndarray:
        """(N,) the distance to the surface when inside, <= 0 outside (exact)."""
        return -self.surface.signed_distance(points) if len(points) else np.zeros(0)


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


def _near_parts(points: np.ndarray, tree, solids: list, rotations: np.ndarray, translations: np.ndarray,
                margin: float = 0.0):
    """Per solid k: (owner batch entries, point indices, points in the solid's frame) for the
    points within the solid's bounding sphere (grown by `margin`) in each pose."""
    batch, n_solids = rotations.shape[:2]
    centres = np.einsum("bsij,sj->bsi", rotations, np.array([s.centre for s in solids])) + translations
    radii = np.tile((np.array([s.radius for s in solids]) + margin) * (1 + 1e-9), batch)
    near = tree.query_ball_point(centres.reshape(-1, 3), radii).reshape(batch, n_solids)
    for k in range(n_solids):
        lists = near[:, k]
        sizes = np.fromiter(map(len, lists), dtype=np.intp, count=batch)
        if not sizes.any():
            continue
        index = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.intp, count=int(sizes.sum()))
        owner = np.repeat(np.arange(batch), sizes)
        local = np.einsum("kji,kj->ki", rotations[owner, k], points[index] - translations[owner, k])
        yield k, owner, index, local


def _ranges(first: np.ndarray, last: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(concatenated aranges first[i]:last[i], the i of each)."""
    sizes = last - first
    which = np.repeat(np.arange(len(first)), sizes)
    return np.arange(int(sizes.sum())) + np.repeat(first - (np.cumsum(sizes) - sizes), sizes), which


class Cells:
    """Fine points grouped under coarse ones: each fine point belongs to its nearest coarse
    point, no farther than that coarse point's `reach`. A 1-Lipschitz depth at a coarse
    point therefore bounds the depth of its whole cell. The coarse points are fine points,
    one per occupied cube of side `coarse_spacing`."""

    def __init__(self, fine: np.ndarray, coarse_spacing: float):
        from scipy.spatial import cKDTree

        key = np.floor(fine / coarse_spacing).astype(np.int64)
        _, pick = np.unique(key, axis=0, return_index=True)
        coarse = fine[np.sort(pick)]
        gap, owner = cKDTree(coarse).query(fine)
        order = np.argsort(owner, kind="stable")
        self.fine, self.coarse = fine[order], coarse
        self.gap = gap[order] * (1 + 1e-9) + 1e-12  # each fine point's distance to its coarse point
        reach = np.zeros(len(coarse))
        np.maximum.at(reach, owner, gap)
        self.reach = reach * (1 + 1e-9) + 1e-12
        self.start = np.searchsorted(owner[order], np.arange(len(coarse) + 1))  # fine of coarse i: start[i]:start[i+1]

    def expand(self, coarse_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(fine indices of the given cells, the position in coarse_index of each)."""
        return _ranges(self.start[coarse_index], self.start[coarse_index + 1])


def depth_in_solids(cells: Cells, coarse_tree, solids: list, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """(B, S) per pose and solid: the largest distance to the solid's surface among the fine
    points of `cells` inside it (0 if none is deeper than a millionth of the solid's size).
    coarse_tree: a cKDTree of cells.coarse; rotations and translations as in
    count_inside_union. Only cells whose coarse point could reach inside are measured."""
    depth = np.zeros(rotations.shape[:2])
    margin = float(cells.reach.max()) if len(cells.reach) else 0.0
    for k, owner, index, local in _near_parts(cells.coarse, coarse_tree, solids, rotations, translations, margin):
        part = solids[k]
        keep = np.flatnonzero(part.depth(local) + cells.reach[index] > 0)
        if keep.size == 0:
            continue
        fine, which = cells.expand(index[keep])
        who = owner[keep][which]
        points = np.einsum("kji,kj->ki", rotations[who, k], cells.fine[fine] - translations[who, k])
        value = part.depth(points)
        hit = value > 1e-6 * part.radius  # a point on a face touches, it does not penetrate
        np.maximum.at(depth[:, k], who[hit], value[hit])
    return depth


def surface_samples(mesh, spacing: float, max_samples: int = 500_000) -> tuple[np.ndarray, float]:
    """(points, covering radius): the mesh's vertices and a lattice on every triangle, such
    that every point of the surface lies within the covering radius of a sample."""
    from nicag.contact._triangles import lattice_samples

    samples, _, covering = lattice_samples(np.asarray(mesh.triangles, dtype=np.float64), spacing, max_samples)
    return np.unique(np.vstack([np.asarray(mesh.vertices, dtype=np.float64), samples]), axis=0), covering


class PartSurfaces:
    """Fixed samples of the surfaces of closed parts, each in its link's frame, as Cells per
    part: the coarse samples bound the depth of their cells, the fine ones (every surface
    point within `covering` of one) are measured only where a cell could hold the deepest
    point.

    parts: closed trimesh parts in their link frames; links: the link index of each. A
    sample strictly inside another part of the same link is not on the hand's surface and
    is dropped.
    """

    def __init__(self, parts: list, links, coarse_spacing: float, fine_spacing: float):
        links = np.asarray(links, dtype=np.intp)
        solids = [solid(part, f"part {k}") for k, part in enumerate(parts)]
        coarse, coarse_link, reach, fine, fine_link, sizes, gaps = [], [], [], [], [], [], []
        self.covering = 0.0
        for k, part in enumerate(parts):
            f, cover = surface_samples(part, fine_spacing)
            self.covering = max(self.covering, cover)
            for j in np.flatnonzero(links == links[k]):
                if j != k:
                    f = f[solids[j].depth(f) <= 1e-6 * solids[j].radius]
            if len(f) == 0:
                continue
            cells = Cells(f, coarse_spacing)
            coarse.append(cells.coarse), reach.append(cells.reach), fine.append(cells.fine), sizes.append(np.diff(cells.start))
            gaps.append(cells.gap)
            coarse_link.append(np.full(len(cells.coarse), links[k])), fine_link.append(np.full(len(f), links[k]))
        self.coarse, self.coarse_link = np.concatenate(coarse), np.concatenate(coarse_link)
        self.reach, self.fine, self.fine_link = np.concatenate(reach), np.concatenate(fine), np.concatenate(fine_link)
        self.gap = np.concatenate(gaps)
        self.start = np.r_[0, np.cumsum(np.concatenate(sizes))]  # fine of coarse i: start[i]:start[i+1]

    def posed(self, poses: np.ndarray, which: str = "coarse", index=None, owner=None) -> np.ndarray:
        """World coordinates of samples under link poses (B, L, 4, 4): all coarse samples of
        every pose (B, Nc, 3), or the samples `index` of poses `owner` (K, 3)."""
        points, link = (self.coarse, self.coarse_link) if which == "coarse" else (self.fine, self.fine_link)
        if index is None:
            pose = poses[:, link]
            return np.einsum("bnij,nj->bni", pose[..., :3, :3], points) + pose[..., :3, 3]
        pose = poses[owner, link[index]]
        return np.einsum("kij,kj->ki", pose[:, :3, :3], points[index]) + pose[:, :3, 3]
