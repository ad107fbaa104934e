"""The hand as a union of closed solids: exact inside tests and depths per solid, which
parts of a posed hand can meet an object at all, the object's voxel centres inside the
union, and fixed samples of the solids' surfaces."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from nicag.contact.surface import ClosedSurface
from nicag.errors import InputError


class Primitive:
    """A URDF box, cylinder (axis z) or sphere placed by `origin` in its link's frame, with
    exact signed distances: no meshing error, and a few operations per point where a
    meshed sphere has 320 face planes."""

    def __init__(self, kind: str, size, origin):
        self.kind = kind
        self.size = np.asarray(size, dtype=np.float64)
        origin = np.asarray(origin, dtype=np.float64)
        self.rotation, self.centre = origin[:3, :3], origin[:3, 3]
        if kind == "box":
            self.half = self.size / 2
        elif kind == "cylinder":
            self.half = np.array([self.size[0], self.size[0], self.size[1] / 2])
        elif kind == "sphere":
            self.half = np.full(3, self.size[0])
        else:
            raise InputError(f"no exact distance for geometry kind {kind!r}")
        self.radius = float(self.size[0]) if kind == "sphere" else float(
            np.hypot(self.size[0], self.size[1] / 2) if kind == "cylinder" else np.linalg.norm(self.half))
        self.box_centre, self.box_rotation = self.centre, self.rotation  # with half: a box around it

    def depth(self, points: np.ndarray) -> np.ndarray:
        """(N,) for points in the link's frame: distance to the surface inside, minus the
        distance outside (exact)."""
        p = (points - self.centre) @ self.rotation  # rows: R^T (p - c)
        if self.kind == "sphere":
            return self.size[0] - np.linalg.norm(p, axis=1)
        if self.kind == "box":
            q = np.abs(p) - self.half
        else:
            q = np.stack([np.hypot(p[:, 0], p[:, 1]) - self.size[0], np.abs(p[:, 2]) - self.half[2]], axis=1)
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return -(outside + np.minimum(q.max(axis=1), 0.0))

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool, faces counting as inside."""
        return self.depth(points) >= 0


def _bounding_box(solid, mesh) -> None:
    """The link-frame bounding box of a meshed solid, as (centre, box_rotation, half)."""
    lo, hi = mesh.bounds
    solid.box_centre, solid.box_rotation, solid.half = (lo + hi) / 2, np.eye(3), (hi - lo) / 2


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
        _bounding_box(self, mesh)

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
        _bounding_box(self, mesh)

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


def hand_parts(hand_mesh) -> tuple[list, np.ndarray]:
    """(closed parts, index of the mesh each came from) of a hand mesh: each connected
    component of a Trimesh, or of each mesh in a sequence or mapping (e.g.
    `Hand.link_meshes(grasp)`). Open parts, NaN and other types are refused by name."""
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
    parts, owner = [], []
    for k, (name, mesh) in enumerate(named):
        if not isinstance(mesh, trimesh.Trimesh):
            raise InputError(f"{name} must be a trimesh.Trimesh, got {type(mesh).__name__}")
        if len(mesh.faces) == 0:
            raise InputError(f"{name} has no triangles")
        if not np.isfinite(mesh.vertices).all():
            raise InputError(f"{name} has NaN or inf vertex coordinates")
        if not mesh.is_watertight:  # checked whole: splitting would patch small holes
            raise InputError(f"{name} is not closed, so it has no inside; the hand must be made of closed parts")
        components = mesh.split(only_watertight=False)
        parts += list(components)
        owner += [k] * len(components)
    return parts, np.asarray(owner, dtype=np.intp)


def hand_solids(hand_mesh) -> list:
    """The closed parts of a hand mesh (see hand_parts) as solids."""
    parts, _ = hand_parts(hand_mesh)
    return [solid(part, f"hand mesh part {k}") for k, part in enumerate(parts)]


def near_object(surface, solids: list, rotations: np.ndarray, translations: np.ndarray,
                margin: float = 0.0) -> np.ndarray:
    """(B, S) bool: solid s in pose b may come within `margin` of the object. A solid is
    clear when its bounding sphere's centre is outside the object and farther from its
    surface than the sphere's radius plus the margin; one cheap query for all centres."""
    centres = np.einsum("bsij,sj->bsi", rotations, np.array([s.centre for s in solids])) + translations
    side, lower, _, _ = surface._classify(centres.reshape(-1, 3))
    radii = np.tile(np.array([s.radius for s in solids]) + margin, len(rotations))
    return ~((side > 0) & (lower > radii * (1 + 1e-9) + surface.tolerance)).reshape(rotations.shape[:2])


def _voxel_margin(pitch: float, voxels: str) -> float:
    """How far outside the object a voxel centre may lie: the filled grid ("trimesh") keeps
    voxels the surface passes through, whose centres are up to half a diagonal out."""
    return pitch * np.sqrt(3) / 2 * (1 + 1e-9) if voxels == "trimesh" else 0.0


class VoxelIndex:
    """Points on a lattice of spacing `pitch` (the object's voxel centres), indexed by a 3-D
    array, so that the centres inside a box are read off a slice instead of searched."""

    def __init__(self, points: np.ndarray, pitch: float):
        self.points, self.pitch = points, pitch
        self.origin = points.min(axis=0) if len(points) else np.zeros(3)
        cells = np.rint((points - self.origin) / pitch).astype(np.int64)
        on_lattice = np.abs(self.origin + cells * pitch - points).max(initial=0.0) <= 1e-6 * pitch
        shape = cells.max(axis=0) + 1 if len(points) else np.zeros(3, dtype=np.int64)
        self.grid = None
        if on_lattice and np.prod(shape) <= 50_000_000:  # else every part tests every point
            self.grid = np.full(tuple(shape), -1, dtype=np.int32)
            self.grid[tuple(cells.T)] = np.arange(len(points), dtype=np.int32)

    def in_box(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Indices of the points within the axis-aligned box [lo, hi]."""
        if self.grid is None:
            return np.flatnonzero(((self.points >= lo) & (self.points <= hi)).all(axis=1))
        first = np.maximum(np.ceil((lo - self.origin) / self.pitch - 1e-9).astype(np.int64), 0)
        last = np.minimum(np.floor((hi - self.origin) / self.pitch + 1e-9).astype(np.int64) + 1, self.grid.shape)
        if (last <= first).any():
            return np.zeros(0, dtype=np.intp)
        block = self.grid[first[0]:last[0], first[1]:last[1], first[2]:last[2]]
        return block[block >= 0].astype(np.intp)


def count_inside_union(voxels: VoxelIndex, solids: list, rotations: np.ndarray, translations: np.ndarray,
                       near: np.ndarray | None = None) -> np.ndarray:
    """(B,) how many of the indexed points lie inside at least one solid, per pose.

    rotations (B, S, 3, 3) and translations (B, S, 3) place solid s (defined in its own
    frame) in the points' frame for batch entry b; near (B, S) bool: the pairs worth
    testing (default all). Each solid tests only the points in its posed bounding box.
    """
    batch, n_solids = rotations.shape[:2]
    near = np.ones((batch, n_solids), dtype=bool) if near is None else near
    hits = []
    for b, k in zip(*np.nonzero(near)):
        part, rotation, translation = solids[k], rotations[b, k], translations[b, k]
        to_world = rotation @ part.box_rotation
        centre = rotation @ part.box_centre + translation
        reach = np.abs(to_world) @ part.half
        index = voxels.in_box(centre - reach, centre + reach)
        if index.size:
            local = (voxels.points[index] - translation) @ rotation  # rows: R^T (p - t)
            hits.append(b * len(voxels.points) + index[part.contains(local)])
    if not hits:
        return np.zeros(batch, dtype=np.int64)
    return np.bincount(np.unique(np.concatenate(hits)) // max(len(voxels.points), 1), minlength=batch)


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


def depth_in_solids(cells: Cells, coarse_tree, solids: list, rotations: np.ndarray, translations: np.ndarray,
                    near: np.ndarray) -> np.ndarray:
    """(B, S) per pose and solid: the largest distance to the solid's surface among the fine
    points of `cells` inside it (0 if none is deeper than a millionth of the solid's size).
    coarse_tree: a cKDTree of cells.coarse; rotations and translations as in
    count_inside_union, near (B, S) the pairs to measure. Only the cells whose coarse
    point could reach inside are expanded to their fine points."""
    depth = np.zeros(rotations.shape[:2])
    pairs = np.argwhere(near)
    if len(pairs) == 0 or len(cells.coarse) == 0:
        return depth
    b, k = pairs[:, 0], pairs[:, 1]
    rot, trans = rotations[b, k], translations[b, k]
    margin = float(cells.reach.max())
    centres = np.einsum("pij,pj->pi", rot, np.array([s.centre for s in solids])[k]) + trans
    radii = (np.array([s.radius for s in solids])[k] + margin) * (1 + 1e-9)
    lists = coarse_tree.query_ball_point(centres, radii)
    for p, found in enumerate(lists):
        if not found:
            continue
        part = solids[k[p]]
        index = np.asarray(found, dtype=np.intp)
        at_coarse = part.depth((cells.coarse[index] - trans[p]) @ rot[p])
        best = max(float(at_coarse.max()), 0.0)  # the coarse points are fine points too
        bound = at_coarse + cells.reach[index]
        order = np.argsort(-bound[bound > best], kind="stable")
        index, bound = index[bound > best][order], bound[bound > best][order]
        take = 4  # the cells with the highest bounds first: they raise the bar for the rest
        while index.size:
            fine, _ = cells.expand(index[:take])
            best = max(best, float(part.depth((cells.fine[fine] - trans[p]) @ rot[p]).max()))
            index, bound = index[take:], bound[take:]
            index = index[bound > best]
            bound = bound[bound > best]
            take *= 4
        if best > 1e-6 * part.radius:  # a point on a face touches, it does not penetrate
            depth[b[p], k[p]] = best
    return depth


def surface_samples(mesh, spacing: float, max_samples: int = 500_000) -> tuple[np.ndarray, float]:
    """(points, covering radius): the mesh's vertices and a lattice on every triangle, such
    that every point of the surface lies within the covering radius of a sample."""
    from nicag.contact._triangles import lattice_samples

    samples, _, covering = lattice_samples(np.asarray(mesh.triangles, dtype=np.float64), spacing, max_samples)
    return np.unique(np.vstack([np.asarray(mesh.vertices, dtype=np.float64), samples]), axis=0), covering


class PartSurfaces:
    """Fixed samples of the surfaces of closed parts, each in its link's frame, as Cells per
    part: a coarse sample's depth plus a fine sample's `gap` to it bounds the fine sample's
    depth, so only the cells that could hold the deepest point are expanded to their fine
    samples (every surface point within `covering` of one).

    parts: closed trimesh parts in their link frames; links: the link index of each. A
    sample strictly inside another part of the same link is not on the hand's surface and
    is dropped. Part k's coarse samples are coarse[part_start[k]:part_start[k + 1]].
    """

    def __init__(self, parts: list, links, coarse_spacing: float, fine_spacing: float):
        links = np.asarray(links, dtype=np.intp)
        solids = [solid(part, f"part {k}") for k, part in enumerate(parts)]
        coarse, reach, fine, gap, sizes, counts = [], [], [], [], [], []
        self.covering = 0.0
        for k, part in enumerate(parts):
            f, cover = surface_samples(part, fine_spacing)
            self.covering = max(self.covering, cover)
            for j in np.flatnonzero(links == links[k]):
                if j != k:
                    f = f[solids[j].depth(f) <= 1e-6 * solids[j].radius]
            cells = Cells(f, coarse_spacing) if len(f) else None
            counts.append(len(cells.coarse) if cells else 0)
            if cells:
                coarse.append(cells.coarse), reach.append(cells.reach), fine.append(cells.fine), gap.append(cells.gap)
                sizes.append(np.diff(cells.start))
        self.part_start = np.r_[0, np.cumsum(counts)]
        self.part_link = links
        self.coarse, self.reach, self.fine = np.concatenate(coarse), np.concatenate(reach), np.concatenate(fine)
        self.gap = np.concatenate(gap)
        self.coarse_link = np.repeat(links, counts)
        self.start = np.r_[0, np.cumsum(np.concatenate(sizes))]  # fine of coarse i: start[i]:start[i+1]
