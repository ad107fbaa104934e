"""A signed distance field of one closed mesh on a voxel grid, read in torch.

Grasp optimization asks for the distance of thousands of hand points to the object at
every step, so the field is tabulated once per object and read by trilinear
interpolation, which is cheap and differentiable in the query points. Distances come
from the nearest of a dense surface sample (a k-d tree); the sign from the face normal
at that sample, which is exact for closed meshes away from sharp concave creases.
"""

from __future__ import annotations

import numpy as np
import torch


class ObjectField:
    """SDF of `mesh` (trimesh.Trimesh, closed) on a grid of `pitch` metres with `margin`
    around its bounds; positive outside, negative inside. Queries beyond the grid are
    clamped to its border cells and get the border value plus their distance to it.

    distance(points (..., 3)) -> (...,) metres; surface: (S, 3) points and normals of the
    sample, for the object-inside-hand test.
    """

    def __init__(self, mesh, pitch: float = 0.003, margin: float = 0.04, samples: int = 30000, seed: int = 0,
                 dtype=torch.float32):
        points, faces = _even_sample(mesh, samples, seed)
        normals = np.asarray(mesh.face_normals)[faces]
        low = np.asarray(mesh.bounds[0]) - margin
        high = np.asarray(mesh.bounds[1]) + margin
        shape = np.ceil((high - low) / pitch).astype(int) + 1
        axes = [low[k] + pitch * np.arange(shape[k]) for k in range(3)]
        sdf = _signed_distances(axes, points, normals)
        self.pitch = float(pitch)
        self.dtype = dtype
        self.low = torch.tensor(low, dtype=dtype)
        self.high = torch.tensor(low + pitch * (shape - 1), dtype=dtype)
        # grid_sample wants (N, C, D, H, W) with x indexing W: axes reversed
        self.values = torch.tensor(np.transpose(sdf, (2, 1, 0)).copy(), dtype=dtype)[None, None]
        self.surface = torch.tensor(points, dtype=dtype)
        self.normals = torch.tensor(normals, dtype=dtype)

    def distance(self, points: torch.Tensor) -> torch.Tensor:
        """(...,) signed distances of (..., 3) points, differentiable in the points."""
        shape = points.shape[:-1]
        flat = points.reshape(-1, 3)
        inside = torch.maximum(torch.minimum(flat, self.high), self.low)
        beyond = (flat - inside).norm(dim=-1)  # 0 inside the grid
        normalized = 2 * (inside - self.low) / (self.high - self.low) - 1
        values = torch.nn.functional.grid_sample(self.values, normalized.view(1, 1, 1, -1, 3), mode="bilinear",
                                                 padding_mode="border", align_corners=True)
        return (values.view(-1) + beyond).view(shape)

    def normal(self, points: torch.Tensor) -> torch.Tensor:
        """(..., 3) unit outward normals: the field's gradient at the points (no graph kept)."""
        with torch.enable_grad():
            p = points.detach().requires_grad_(True)
            (grad,) = torch.autograd.grad(self.distance(p).sum(), p)
        return grad / grad.norm(dim=-1, keepdim=True).clamp_min(1e-9)


def _signed_distances(axes, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(nx, ny, nz) signed distances of the grid of `axes` to the surface sample (points,
    outward normals): the nearest sample's distance, negative behind its normal."""
    from scipy.spatial import cKDTree

    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    distance, nearest = cKDTree(points).query(grid, workers=1)
    outside = np.einsum("ij,ij->i", grid - points[nearest], normals[nearest]) >= 0
    return np.where(outside, distance, -distance).reshape(tuple(len(a) for a in axes))


class FieldStack:
    """Signed distance fields of several objects on grids of one shape, queried together:
    training asks, for a batch of grasps on different objects, how deep each hand point
    lies in its own grasp's object.

    values (O, 1, R, R, R) (grid_sample's layout), low and high (O, 3) each grid's corners,
    rotation (O, 3, 3): how each object has been turned since its field was made (points
    of the turned object are turned back before the look-up). `from_meshes` makes one;
    `select`, `cat` and `rotated` follow a SampleSet's clouds.
    """

    def __init__(self, values: torch.Tensor, low: torch.Tensor, high: torch.Tensor, rotation: torch.Tensor | None = None):
        self.values, self.low, self.high = values, low, high
        self.rotation = rotation if rotation is not None else torch.eye(3, dtype=values.dtype).expand(len(values), 3, 3)

    @classmethod
    def from_mesh(cls, mesh, resolution: int = 32, margin: float = 0.03, samples: int = 20000, seed: int = 0,
                  dtype=torch.float32) -> "FieldStack":
        """One object's field: `resolution` cells a side over its bounds plus `margin` (m)."""
        points, faces = _even_sample(mesh, samples, seed)
        normals = np.asarray(mesh.face_normals)[faces]
        low = np.asarray(mesh.bounds[0]) - margin
        high = np.asarray(mesh.bounds[1]) + margin
        axes = [np.linspace(low[k], high[k], int(resolution)) for k in range(3)]
        sdf = _signed_distances(axes, points, normals)
        values = torch.tensor(np.transpose(sdf, (2, 1, 0)).copy(), dtype=dtype)[None, None]
        return cls(values, torch.tensor(low, dtype=dtype)[None], torch.tensor(high, dtype=dtype)[None])

    def __len__(self) -> int:
        return len(self.values)

    def select(self, index: torch.Tensor) -> "FieldStack":
        """The fields of the objects at `index` (a long tensor), in that order."""
        return FieldStack(self.values[index], self.low[index], self.high[index], self.rotation[index])

    @staticmethod
    def cat(stacks: list["FieldStack"]) -> "FieldStack":
        return FieldStack(torch.cat([s.values for s in stacks]), torch.cat([s.low for s in stacks]),
                          torch.cat([s.high for s in stacks]), torch.cat([s.rotation for s in stacks]))

    def rotated(self, rotations: torch.Tensor) -> "FieldStack":
        """The fields of the objects turned by rotations (O, 3, 3)."""
        return FieldStack(self.values, self.low, self.high, rotations.to(self.rotation.dtype) @ self.rotation)

    def to(self, dtype) -> "FieldStack":
        return FieldStack(self.values.to(dtype), self.low.to(dtype), self.high.to(dtype), self.rotation.to(dtype))

    def distance(self, points: torch.Tensor, object_index: torch.Tensor | None = None) -> torch.Tensor:
        """(B, K) signed distances of points (B, K, 3), row b in object object_index[b]'s
        field (row b in field b without an index); differentiable in the points. Points
        beyond a grid get its border value plus their distance to it."""
        index = torch.arange(len(points)) if object_index is None else object_index
        values, low, high = self.values[index], self.low[index], self.high[index]
        points = points.to(values.dtype) @ self.rotation[index]  # rows: R^T p, back into the field's frame
        inside = torch.maximum(torch.minimum(points, high[:, None]), low[:, None])
        beyond = (points - inside).norm(dim=-1)
        normalized = 2 * (inside - low[:, None]) / (high - low)[:, None] - 1
        sampled = torch.nn.functional.grid_sample(values, normalized[:, None, None], mode="bilinear",
                                                  padding_mode="border", align_corners=True)
        return sampled.view(len(points), -1) + beyond


def _even_sample(mesh, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(points, face index) of `count` area-weighted surface samples and every face centroid."""
    rng = np.random.default_rng(seed)
    triangles = np.asarray(mesh.triangles)
    area = np.asarray(mesh.area_faces)
    faces = rng.choice(len(area), size=count, p=area / area.sum())
    u, v = rng.uniform(size=(2, count))
    flip = u + v > 1
    u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
    a, b, c = triangles[faces, 0], triangles[faces, 1], triangles[faces, 2]
    points = a + u[:, None] * (b - a) + v[:, None] * (c - a)
    # the centroids too, so that small faces are never missed
    points = np.concatenate([points, np.asarray(mesh.triangles_center)])
    faces = np.concatenate([faces, np.arange(len(area))])
    return points, faces
