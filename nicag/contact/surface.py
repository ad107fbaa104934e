"""Exact inside tests and distances for a closed triangle mesh, fast for many points.

A lattice of surface samples with a known covering radius bounds the distance of any
point to the surface from a single nearest-neighbour query; a grid whose surface-free
cells are labelled by flood fill gives the side of the surface for points clear of it.
Only points near the surface, or those that may be the deepest of their group, go to the
exact test: closest point on the candidate triangles and the sign of the angle-weighted
pseudo-normal of the feature it lies on.
"""

from __future__ import annotations

import hashlib
import itertools
from collections import OrderedDict

import numpy as np

from nicag.contact._triangles import closest_points, feature_normals, lattice_samples
from nicag.errors import InputError

GRID_CELLS = 96  # grid cells along the longest side of the mesh's bounding box
MAX_GRID_NODES = 400_000
MAX_SAMPLES = 1_500_000
BRUTE_FACES = 32  # meshes with at most this many faces test every face for every point (about 1 us a pair)
PAIR_BUDGET = 200_000  # point-triangle pairs evaluated at once (about 100 MB of temporaries)
MAX_VOXELS = 20_000_000
VOXEL_METHODS = ("inside", "trimesh")


def _mesh_and_name(value, what: str):
    """The trimesh.Trimesh of a mesh or of an object with a `.mesh`, and a name for messages."""
    import trimesh

    mesh = value if isinstance(value, trimesh.Trimesh) else getattr(value, "mesh", None)
    if not isinstance(mesh, trimesh.Trimesh):
        kind = type(value).__name__
        raise InputError(f"{what} must be a trimesh.Trimesh or an object with a .mesh Trimesh, got {kind}")
    name = getattr(value, "name", None) if mesh is not value else None
    name = name or mesh.metadata.get("name") or mesh.metadata.get("file_name")
    return mesh, (f"{what} {name!r}" if name else what)


def closed_mesh(mesh, name: str):
    """A copy of `mesh` ready for inside tests, or InputError naming it.

    Duplicate vertices are merged and the faces oriented consistently outward (both
    lossless on a closed mesh); a mesh with holes is refused, not patched.
    """
    import trimesh

    if len(mesh.faces) == 0:
        raise InputError(f"{name} has no triangles")
    if not np.isfinite(mesh.vertices).all():
        raise InputError(f"{name} has NaN or inf vertex coordinates")
    vertices, faces = np.array(mesh.vertices, dtype=np.float64), np.array(mesh.faces)
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    mesh.merge_vertices()
    if not mesh.is_watertight:
        raise InputError(
            f"{name} is not watertight (it has open edges), so it has no inside; penetration needs a closed "
            "mesh: repair it first (nicag.objects.repair.make_watertight fills small holes) or use its convex_hull"
        )
    if not mesh.is_winding_consistent:
        trimesh.repair.fix_winding(mesh)
    if mesh.volume < 0:
        mesh.invert()
    if not mesh.volume > 0:
        raise InputError(f"{name} encloses no volume")
    return mesh


def _chunks(costs: np.ndarray, budget: int):
    """Consecutive index ranges whose summed cost stays within budget (at least one item each)."""
    total = np.cumsum(costs)
    start = 0
    while start < len(costs):
        base = total[start - 1] if start else 0
        stop = max(start + 1, int(np.searchsorted(total, base + budget, side="right")))
        yield start, stop
        start = stop


class ClosedSurface:
    """Exact signed distance, inside tests and penetration depth for a closed mesh.

    `mesh` must be watertight (checked; see `closed_mesh`). Distances are negative
    inside; a point within `tolerance` (a millionth of the mesh's size) of the surface
    counts as on it, not inside. Building costs a fraction of a second for household
    objects; queries on many points then cost microseconds each.
    """

    def __init__(self, mesh, name: str = "mesh"):
        from scipy.spatial import cKDTree

        self.name = name
        self.mesh = closed_mesh(mesh, name)
        self.bounds = self.mesh.bounds.copy()
        self._triangles = self.mesh.triangles.copy()
        self._normals = feature_normals(self.mesh)
        extent = self.bounds[1] - self.bounds[0]
        spacing = max(extent.max() / GRID_CELLS, float(np.prod(extent + extent.max() / 8) / MAX_GRID_NODES) ** (1 / 3))
        samples, self._sample_face, self.covering_radius = lattice_samples(self._triangles, spacing, MAX_SAMPLES)
        self._tree = cKDTree(samples)
        self._voxels: dict = {}
        # Points closer than this to the surface count as on it (float32 files, lattice ties).
        self.tolerance = 1e-6 * float(extent.max())
        self._build_grid(spacing)

    # ---- the grid of sides ----------------------------------------------------------
    def _build_grid(self, spacing: float) -> None:
        from scipy import ndimage

        sigma = self.covering_radius
        margin = 2 * spacing + sigma  # boundary nodes are then clear of the surface
        lo = self.bounds[0] - margin
        shape = np.ceil((self.bounds[1] - self.bounds[0] + 2 * margin) / spacing).astype(int) + 1
        axes = [lo[k] + spacing * np.arange(shape[k]) for k in range(3)]
        nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        # Two 6-neighbour nodes each farther than spacing / 2 from the surface see each other
        # without crossing it, so connected clear nodes share a side. The threshold is
        # higher so that the node nearest any surface point is never clear.
        reach = sigma + spacing * np.sqrt(3) / 2 * (1 + 1e-9)
        clear = (self._tree.query(nodes, distance_upper_bound=reach)[0] > reach).reshape(shape)
        # Distance to the nearest unclear node: with unclear nodes within `reach` of the
        # surface and the surface within sqrt(3)/2 spacing of one, it bounds a clear
        # node's distance to the surface from both sides.
        self._node_edt = ndimage.distance_transform_edt(clear, sampling=spacing)
        self._unclear_reach = reach
        labels, count = ndimage.label(clear)
        side = np.zeros(count + 1, dtype=np.int8)
        faces = [labels[0], labels[-1], labels[:, 0], labels[:, -1], labels[:, :, 0], labels[:, :, -1]]
        side[np.unique(np.concatenate([f.ravel() for f in faces]))] = 1
        side[0] = 0
        flat = labels.ravel()
        found, first = np.unique(flat, return_index=True)
        enclosed = (found > 0) & (side[found] == 0)
        if enclosed.any():  # the inside, or pockets of outside cut off on the grid
            reps = nodes[first[enclosed]]
            side[found[enclosed]] = np.where(self._exact(reps, self._tree.query(reps)[0]) < 0, -1, 1)
        self._grid_lo, self._grid_hi = lo, lo + spacing * (shape - 1)
        self._grid_spacing, self._grid_shape = spacing, shape
        self._node_side = side[labels]

    def _classify(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(side, lower, upper, loose) per point. side: -1 inside, +1 outside, 0 near the
        surface (needs the exact test). lower and upper bound the distance to the surface;
        they are tight (upper = nearest-sample distance) unless `loose`, when they come from
        the grid alone. Outside the grid: side +1 and upper inf."""
        n = len(points)
        side = np.ones(n, dtype=np.int8)
        lower, upper, loose = np.zeros(n), np.full(n, np.inf), np.zeros(n, dtype=bool)
        inbox = ((points >= self._grid_lo) & (points <= self._grid_hi)).all(axis=1)
        near = np.flatnonzero(inbox)
        away = np.flatnonzero(~inbox)
        if away.size:  # no nearer to the surface than to the mesh's bounding box
            gap = np.maximum(np.maximum(self.bounds[0] - points[away], points[away] - self.bounds[1]), 0)
            lower[away] = np.linalg.norm(gap, axis=1)
        if near.size == 0:
            return side, lower, upper, loose
        p = points[near]
        h, sigma = self._grid_spacing, self.covering_radius
        # A point farther than this from every sample has a clear nearest node (it is then
        # more than sqrt(3)/2 spacing + covering radius from the surface).
        reach = sigma + np.sqrt(3) * h * (1 + 1e-9)
        bound = self._tree.query(p, distance_upper_bound=reach)[0]
        node = np.clip(np.rint((p - self._grid_lo) / h).astype(int), 0, self._grid_shape - 1)
        offset = np.linalg.norm(p - (self._grid_lo + node * h), axis=1)
        index = (node[:, 0], node[:, 1], node[:, 2])
        node_side = self._node_side[index]
        # The ball of radius (bound - covering radius) around p holds no surface; if it
        # holds the node, p is on the node's side.
        side[near] = np.where((node_side != 0) & (offset < bound - sigma), node_side, 0)
        far = np.isinf(bound)
        edt = self._node_edt[index]
        lower[near] = np.where(far, np.maximum(edt - h * np.sqrt(3) / 2 - offset, reach - sigma), bound - sigma)
        upper[near] = np.where(far, edt + self._unclear_reach + offset, bound)
        loose[near] = far
        return side, lower, upper, loose

    def _tighter(self, points: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """A tight upper bound on the distance to the surface of points known to be within
        `upper`: the exact distance on a mesh of few faces, else the nearest sample's."""
        if len(self._triangles) <= BRUTE_FACES:
            return np.abs(self._exact(points, upper))
        return self._nearest_sample(points, upper + self.covering_radius)

    def _nearest_sample(self, points: np.ndarray, limit: np.ndarray) -> np.ndarray:
        """Distance to the nearest sample, known to be at most `limit` (which speeds the search)."""
        result = np.empty(len(points))
        # cKDTree takes one bound per call: round the limits up to steps of 25 %.
        level = np.ceil(np.log(limit) / np.log(1.25))
        for value in np.unique(level):
            rows = np.flatnonzero(level == value)
            result[rows] = self._tree.query(points[rows], distance_upper_bound=1.25**value * (1 + 1e-9))[0]
        return result

    # ---- the exact test ---------------------------------------------------------------
    def _exact(self, points: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """Exact signed distances of points whose distance to the surface is at most `upper`."""
        n_faces = len(self._triangles)
        radius = (upper + self.covering_radius) * (1 + 1e-9) + 1e-15
        if n_faces <= BRUTE_FACES:  # every face costs less than counting the samples in a deep point's ball
            counts = np.full(len(points), n_faces + 1)
        else:
            counts = self._tree.query_ball_point(points, radius, return_length=True)
        result = np.empty(len(points))
        by_samples = np.flatnonzero(counts <= n_faces)
        for start, stop in _chunks(counts[by_samples], PAIR_BUDGET):
            rows = by_samples[start:stop]
            lists = self._tree.query_ball_point(points[rows], radius[rows])
            sizes = counts[rows]
            sample = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.intp, count=int(sizes.sum()))
            key = np.unique(np.repeat(np.arange(len(rows)), sizes) * n_faces + self._sample_face[sample])
            result[rows] = self._nearest_signed(points[rows], key // n_faces, key % n_faces)
        # Deep points whose ball would hold more samples than the mesh has faces: all faces.
        every_face = np.flatnonzero(counts > n_faces)
        per_chunk = max(1, PAIR_BUDGET // n_faces)
        for start in range(0, len(every_face), per_chunk):
            rows = every_face[start:start + per_chunk]
            owner = np.repeat(np.arange(len(rows)), n_faces)
            result[rows] = self._nearest_signed(points[rows], owner, np.tile(np.arange(n_faces), len(rows)))
        return result

    def _nearest_signed(self, points: np.ndarray, owner: np.ndarray, face: np.ndarray) -> np.ndarray:
        """Signed distance of each point to the nearest of its candidate faces (owner, face pairs)."""
        tri = self._triangles[face]
        p = points[owner]
        closest, code = closest_points(p, tri[:, 0], tri[:, 1], tri[:, 2])
        gap = p - closest
        dist2 = np.einsum("ij,ij->i", gap, gap)
        order = np.lexsort((dist2, owner))
        first = order[np.r_[0, np.flatnonzero(np.diff(owner[order])) + 1]]
        facing = np.einsum("ij,ij->i", gap[first], self._normals[face[first], code[first]])
        return np.sqrt(dist2[first]) * np.where(facing < 0, -1.0, 1.0)

    # ---- public queries ---------------------------------------------------------------
    def _points(self, points, what: str = "points") -> np.ndarray:
        array = np.asarray(points, dtype=np.float64)
        if array.ndim != 2 or array.shape[1] != 3:
            raise InputError(f"{what} must have shape (N, 3), got {array.shape}")
        if not np.isfinite(array).all():
            raise InputError(f"{what} contain NaN or inf")
        return array

    def signed_distance(self, points) -> np.ndarray:
        """(N,) exact distance of each point to the surface, negative inside, metres."""
        points = self._points(points)
        if len(points) == 0:
            return np.zeros(0)
        return self._exact(points, self._tree.query(points)[0])

    def contains(self, points) -> np.ndarray:
        """(N,) bool: the point is inside the mesh, deeper than `tolerance`."""
        points = self._points(points)
        side, _, upper, _ = self._classify(points)
        near = side == 0
        if near.any():
            side[near] = np.where(self._exact(points[near], upper[near]) < -self.tolerance, -1, 1)
        return side < 0

    def max_depth(self, points, groups=None, n_groups: int | None = None, bounds: bool = False, floor=None,
                  limit=None):
        """Per group, the largest distance to the surface among its points inside the mesh
        (0 for a group with none deeper than `tolerance`). `groups` (N,) ints in
        [0, n_groups); default one group. floor: (n_groups,) depths already reached
        elsewhere; points that cannot exceed their group's floor are not measured (the
        result is then the larger of the two). bounds=True also returns (N,) an upper bound
        on each point's depth (minus its signed distance), <= 0 for points known to be
        outside. limit: (N,) known upper bounds on the points' depths (e.g. from a nearby
        point's bound), which spare deep points the search for their nearest sample.
        """
        points = self._points(points)
        groups = np.zeros(len(points), dtype=np.intp) if groups is None else np.asarray(groups, dtype=np.intp)
        n_groups = (int(groups.max()) + 1 if len(groups) else 1) if n_groups is None else n_groups
        depth = np.zeros(n_groups) if floor is None else np.maximum(np.asarray(floor, dtype=np.float64), 0.0)
        side, lower, upper, loose = self._classify(points)
        if limit is not None:
            limit = np.asarray(limit, dtype=np.float64)
            better = (side < 0) & (limit < upper)  # inside, |distance| = depth <= limit
            upper[better] = limit[better]
            loose &= ~better
            side[limit <= self.tolerance] = 1  # outside, or too shallow to count
        if bounds:  # the coarse bounds of deep points are worth tightening once
            tighten = np.flatnonzero((side < 0) & loose)
            if tighten.size:
                upper[tighten] = self._tighter(points[tighten], upper[tighten])
                loose[tighten] = False
        bound = np.where(side > 0, -lower, upper) if bounds else None
        # A point near the surface is no deeper than `upper`: measure it only if that could
        # beat its group's floor.
        cap = upper if limit is None else np.minimum(upper, limit)
        near = np.flatnonzero((side == 0) & (cap > depth[groups]))
        if near.size:
            near_depth = -self._exact(points[near], upper[near])
            inside = near_depth > self.tolerance
            np.maximum.at(depth, groups[near[inside]], near_depth[inside])
            if bounds:
                bound[near] = near_depth
        # Only the inside points that could beat their group's best lower bound need their
        # exact distance; loose bounds are tightened first.
        deep = np.flatnonzero(side < 0)
        floor = depth.copy()
        np.maximum.at(floor, groups[deep], lower[deep])
        deep = deep[upper[deep] > floor[groups[deep]]]
        tighten = deep[loose[deep]]
        if tighten.size:
            upper[tighten] = self._tighter(points[tighten], upper[tighten])
            np.maximum.at(floor, groups[tighten], upper[tighten] - self.covering_radius)
            deep = deep[upper[deep] > floor[groups[deep]]]
        # Exact distances in rounds, the most promising points of each group first, since
        # each exact value raises the bar the others must clear.
        take = 1
        while deep.size:
            order = deep[np.lexsort((-upper[deep], groups[deep]))]
            rank = np.arange(len(order)) - np.searchsorted(groups[order], groups[order])
            now, deep = order[rank < take], order[rank >= take]
            np.maximum.at(depth, groups[now], np.abs(self._exact(points[now], upper[now])))
            deep = deep[upper[deep] > np.maximum(floor, depth)[groups[deep]]]
            take *= 2
        return (depth, bound) if bounds else depth

    def voxel_centres(self, pitch: float, method: str = "inside") -> np.ndarray:
        """(M, 3) centres of the object's voxels at `pitch`, on the lattice of multiples of pitch.

        method "inside": the lattice points strictly inside the mesh. "trimesh": the
        centres of `mesh.voxelized(pitch).fill()`, which also keeps surface voxels whose
        centres lie up to half a voxel outside (what many published evaluations count).
        """
        pitch = _check_pitch(pitch)
        if method not in VOXEL_METHODS:
            raise InputError(f"voxel method must be one of {', '.join(VOXEL_METHODS)}, got {method!r}")
        key = (pitch, method)
        if key not in self._voxels:
            if method == "trimesh":
                self._voxels[key] = np.asarray(self.mesh.voxelized(pitch).fill().points, dtype=np.float64)
            else:
                first, last = np.ceil(self.bounds[0] / pitch), np.floor(self.bounds[1] / pitch)
                count = np.prod(np.maximum(last - first + 1, 0))
                if count > MAX_VOXELS:
                    raise InputError(f"pitch {pitch} m makes {int(count)} voxels of {self.name}; use a larger pitch")
                axes = [pitch * np.arange(first[k], last[k] + 1) for k in range(3)]
                lattice = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
                self._voxels[key] = lattice[self.contains(lattice)]
        return self._voxels[key]


def _check_pitch(pitch) -> float:
    """The voxel pitch as a positive float, or InputError."""
    try:
        value = float(pitch)
    except (TypeError, ValueError):
        raise InputError(f"pitch must be a number of metres, got {pitch!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise InputError(f"pitch must be a positive, finite number of metres, got {pitch!r}")
    return value


_CACHE: OrderedDict = OrderedDict()
_CACHE_SIZE = 8


def surface_of(value, what: str = "object mesh") -> ClosedSurface:
    """The ClosedSurface of a mesh (or object with `.mesh`), reused while the mesh is unchanged."""
    mesh, name = _mesh_and_name(value, what)
    vertices, faces = np.ascontiguousarray(mesh.vertices), np.ascontiguousarray(mesh.faces)
    data = vertices.tobytes() + faces.tobytes() + str(vertices.shape).encode()
    digest = hashlib.blake2b(data, digest_size=16).digest()
    if digest in _CACHE:
        _CACHE.move_to_end(digest)
        surface = _CACHE[digest]
        surface.name = name
        return surface
    surface = ClosedSurface(mesh, name)
    _CACHE[digest] = surface
    if len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return surface
