"""Triangle-level kernels: closest points with the feature they lie on, pseudo-normals,
and lattice samples of a surface with a known covering radius."""

from __future__ import annotations

import numpy as np

# Feature codes of a closest point, in the order of `feature_normals`' second axis:
# the face, its edges v0v1, v1v2, v2v0 (trimesh's edge order), its vertices v0, v1, v2.
FACE, EDGE_01, EDGE_12, EDGE_20, VERTEX_0, VERTEX_1, VERTEX_2 = range(7)

def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", u, v)


def closest_points(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest point on triangle (a, b, c) to p, row by row, and the feature code it lies on.

    All inputs (K, 3). Voronoi-region tests after Ericson, Real-Time Collision Detection 5.1.5.
    """
    ab, ac, ap, bp, cp = b - a, c - a, p - a, p - b, p - c
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        total = va + vb + vc
        v_face = np.where(total != 0, vb / total, 0.0)
        w_face = np.where(total != 0, vc / total, 0.0)
        t_ab = np.where(d1 != d3, d1 / (d1 - d3), 0.0)
        t_ac = np.where(d2 != d6, d2 / (d2 - d6), 0.0)
        e, f = d4 - d3, d5 - d6
        t_bc = np.where(e + f != 0, e / (e + f), 0.0)
    point = a + v_face[:, None] * ab + w_face[:, None] * ac
    code = np.full(len(p), FACE)
    # The first matching region wins, so apply them from last to first.
    regions = (
        ((va <= 0) & (e >= 0) & (f >= 0), b + t_bc[:, None] * (c - b), EDGE_12),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + t_ac[:, None] * ac, EDGE_20),
        ((d6 >= 0) & (d5 <= d6), c, VERTEX_2),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + t_ab[:, None] * ab, EDGE_01),
        ((d3 >= 0) & (d4 <= d3), b, VERTEX_1),
        ((d1 <= 0) & (d2 <= 0), a, VERTEX_0),
    )
    for mask, where, feature in regions:
        point[mask] = where[mask]
        code[mask] = feature
    return point, code


def face_normals(triangles: np.ndarray) -> np.ndarray:
    """(F, 3) unit normals; zero for degenerate triangles."""
    cross = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    norm = np.linalg.norm(cross, axis=1, keepdims=True)
    return np.divide(cross, norm, out=np.zeros_like(cross), where=norm > 0)


def feature_normals(mesh) -> np.ndarray:
    """(F, 7, 3) angle-weighted pseudo-normals of each face's features, in feature-code order.

    With these, the sign of (p - closest point) . normal tells inside from outside
    exactly on a closed, consistently oriented mesh (Baerentzen and Aanaes, 2005).
    """
    faces = mesh.faces
    normals = face_normals(mesh.triangles)
    edges = mesh.faces_unique_edges  # (F, 3) in the order v0v1, v1v2, v2v0
    edge_sum = np.zeros((len(mesh.edges_unique), 3))
    np.add.at(edge_sum, edges.ravel(), np.repeat(normals, 3, axis=0))
    angles = np.nan_to_num(mesh.face_angles)
    vertex_sum = np.zeros((len(mesh.vertices), 3))
    np.add.at(vertex_sum, faces.ravel(), (normals[:, None, :] * angles[:, :, None]).reshape(-1, 3))
    return np.concatenate([normals[:, None], edge_sum[edges], vertex_sum[faces]], axis=1)


def lattice_samples(triangles: np.ndarray, spacing: float, max_samples: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Points on every non-degenerate triangle, fine enough that each point of the surface
    lies within the returned covering radius of a sample.

    Each triangle (a, b, c), taken from its widest corner a, gets the lattice
    a + i (b - a) / m + j (c - a) / n with i / m + j / n <= 1, steps at most `spacing`
    along both edges, so long thin triangles are not over-sampled. A point of the triangle
    lies in a lattice cell whose first corner is present, no farther from it than the
    cell's farthest corner.
    Returns (samples (S, 3), face of each sample (S,), covering radius); the spacing grows
    when the lattice would exceed `max_samples`.
    """
    edge_u = np.roll(triangles, -1, axis=1) - triangles  # from each corner to the next
    edge_v = np.roll(triangles, 1, axis=1) - triangles  # and to the previous
    length_u, length_v = np.linalg.norm(edge_u, axis=2), np.linalg.norm(edge_v, axis=2)
    sine = np.linalg.norm(np.cross(edge_u, edge_v), axis=2) / np.maximum(length_u * length_v, 1e-300)
    usable = np.flatnonzero(sine.max(axis=1) > 1e-12)
    corner = sine[usable].argmax(axis=1)
    origin = triangles[usable, corner]
    u, v = edge_u[usable, corner], edge_v[usable, corner]
    lu, lv = length_u[usable, corner], length_v[usable, corner]
    step = spacing / 1.5  # the covering radius, a cell diagonal, then stays near `spacing`
    while True:
        m = np.maximum(1, np.ceil(lu / step)).astype(int)
        n = np.maximum(1, np.ceil(lv / step)).astype(int)
        # about (m + 1)(n + 2) / 2 lattice points per triangle
        if ((m + 1) * (n + 2) // 2).sum() <= max_samples or (m.max() == 1 and n.max() == 1):
            break
        step *= 1.5
    points, owners = [], []
    for mk, nk in np.unique(np.stack([m, n], axis=1), axis=0):
        i, j = np.meshgrid(np.arange(mk + 1), np.arange(nk + 1), indexing="ij")
        keep = i * nk + j * mk <= mk * nk  # exact integer form of i / m + j / n <= 1
        wi, wj = i[keep] / mk, j[keep] / nk
        rows = np.flatnonzero((m == mk) & (n == nk))
        lattice = origin[rows, None] + wi[None, :, None] * u[rows, None] + wj[None, :, None] * v[rows, None]
        points.append(lattice.reshape(-1, 3))
        owners.append(np.repeat(usable[rows], len(wi)))
    # the farthest corner of a cell from its first corner (at an obtuse corner, a side)
    reach = np.maximum(np.linalg.norm(u / m[:, None] + v / n[:, None], axis=1), np.maximum(lu / m, lv / n))
    covering = float(reach.max()) * (1 + 1e-9) + 1e-12
    return np.concatenate(points), np.concatenate(owners), covering
