"""Point-cloud and grasp augmentation, shared by the strategies and the evaluation.

- jitter: clipped Gaussian noise on every point;
- point dropout: a random share of up to `max_ratio` of a cloud's points replaced by
  copies of the points kept, so the cloud keeps its shape (N, 3);
- rotation: one rotation R applied to a cloud and to its grasps together, about the
  object frame's origin (the cloud is in the object frame): points p' = R p, wrist
  t' = R t, q' = q_R * q. The posed hand turns with the object, so the grasp stays the
  same grasp of the rotated object.

All functions take torch tensors, keep their dtype and take an optional torch.Generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from nicag.errors import InputError

DEFAULT_SIGMA = 0.002  # m
DEFAULT_CLIP = 0.005  # m
DEFAULT_MAX_DROPOUT = 0.5


def _cloud(points, name: str = "points") -> torch.Tensor:
    points = torch.as_tensor(points)
    if not points.is_floating_point() or points.ndim < 2 or points.shape[-1] != 3:
        raise InputError(f"{name} must be a float tensor of shape (..., N, 3), got {tuple(points.shape)} {points.dtype}")
    return points


def jitter(points, sigma: float = DEFAULT_SIGMA, clip: float = DEFAULT_CLIP, generator: torch.Generator | None = None):
    """points + noise, the noise Gaussian with std `sigma` clipped to [-clip, clip] (metres)."""
    points = _cloud(points)
    if sigma < 0 or clip < 0:
        raise InputError(f"jitter needs sigma >= 0 and clip >= 0, got {sigma}, {clip}")
    noise = torch.randn(points.shape, generator=generator, dtype=points.dtype, device=points.device) * sigma
    return points + noise.clamp(-clip, clip)


def point_dropout(points, max_ratio: float = DEFAULT_MAX_DROPOUT, generator: torch.Generator | None = None):
    """Each cloud loses a share r ~ U(0, max_ratio) of its points, each replaced by a copy
    of a random kept point; shape (..., N, 3) is kept and at least one point survives."""
    points = _cloud(points)
    if not 0 <= max_ratio < 1:
        raise InputError(f"max_ratio must be in [0, 1), got {max_ratio}")
    flat = points.reshape(-1, points.shape[-2], 3)
    clouds, n = flat.shape[:2]
    ratio = torch.rand(clouds, 1, generator=generator, dtype=torch.float64) * max_ratio
    dropped = torch.rand(clouds, n, generator=generator, dtype=torch.float64) < ratio
    dropped[:, 0] &= dropped[:, 1:].sum(1) < n - 1  # never drop every point
    # replacement k of a cloud: its kept points in order, picked at random positions
    kept_count = (~dropped).sum(1, keepdim=True)
    pick = (torch.rand(clouds, n, generator=generator, dtype=torch.float64) * kept_count).long().clamp_max(n - 1)
    kept_order = torch.argsort(dropped.to(torch.int8), dim=1, stable=True)  # kept points first
    source = torch.gather(kept_order, 1, pick)
    index = torch.where(dropped, source, torch.arange(n).expand(clouds, n))
    out = torch.gather(flat, 1, index.to(flat.device)[..., None].expand(-1, -1, 3))
    return out.reshape(points.shape)


def random_rotations(n: int, generator: torch.Generator | None = None, dtype=torch.float64) -> torch.Tensor:
    """(n, 3, 3) rotations uniform on SO(3)."""
    from nicag.rotations import quat_to_matrix, random_quaternions

    return quat_to_matrix(random_quaternions(int(n), generator=generator, dtype=dtype))


def rotate_points(points, rotation: torch.Tensor) -> torch.Tensor:
    """Points (..., N, 3) turned by rotation (..., 3, 3) about the origin: p' = R p."""
    points = _cloud(points)
    return points @ rotation.to(points.dtype).transpose(-1, -2)


def rotate_grasps(grasps, rotation: torch.Tensor):
    """Grasps (...) with the object frame turned by rotation (..., 3, 3): t' = R t, q' = q_R * q."""
    from nicag.grasp import Grasp
    from nicag.rotations import matrix_to_quat, quat_multiply, quat_normalize

    if not isinstance(grasps, Grasp):
        raise InputError(f"rotate_grasps needs a nicag.Grasp, got {type(grasps).__name__}")
    rotation = rotation.to(grasps.t.dtype)
    t = (rotation @ grasps.t[..., None])[..., 0]
    q = quat_normalize(quat_multiply(matrix_to_quat(rotation), grasps.q))
    return Grasp(t, q, grasps.theta)


def rotate_samples(samples, rotations: torch.Tensor):
    """A SampleSet with cloud o and each of its grasps turned by rotations[o] (O, 3, 3)."""
    from nicag.data.samples import SampleSet

    if rotations.shape != (len(samples.points), 3, 3):
        raise InputError(f"rotate_samples needs one rotation per cloud, {len(samples.points)}, got {tuple(rotations.shape)}")
    points = rotate_points(samples.points, rotations)
    grasps = rotate_grasps(samples.grasps, rotations[samples.object_index])
    fields = None if samples.fields is None else samples.fields.rotated(rotations)
    return SampleSet(points, samples.object_index.clone(), grasps, fields)


def random_axis_rotations(n: int, axis, generator: torch.Generator | None = None, dtype=torch.float64) -> torch.Tensor:
    """(n, 3, 3) rotations about one fixed axis, by angles uniform in [0, 2 pi)."""
    from nicag.rotations import axis_angle_to_matrix

    axis = torch.as_tensor(axis, dtype=dtype)
    if axis.shape != (3,) or not bool(axis.norm() > 0):
        raise InputError(f"a rotation axis must be a non-zero 3-vector, got {tuple(axis.tolist())}")
    angles = torch.rand(int(n), generator=generator, dtype=dtype) * (2 * torch.pi)
    return axis_angle_to_matrix((axis / axis.norm()).expand(int(n), 3), angles)


def random_rotate(samples, generator: torch.Generator | None = None, per_sample: bool = False, axis=None):
    """(SampleSet, rotations): every cloud with its grasps turned by its own random rotation,
    uniform on SO(3), or about `axis` only when one is given.

    per_sample=True gives every grasp its own rotation and its own copy of the cloud (the
    set then holds one cloud per sample).
    """
    from nicag.data.samples import SampleSet

    if per_sample:
        samples = SampleSet(samples.points[samples.object_index], torch.arange(len(samples)), samples.grasps,
                            samples.fields_of(samples.object_index))
    count, dtype = len(samples.points), samples.points.dtype
    rotations = (random_rotations(count, generator, dtype=dtype) if axis is None
                 else random_axis_rotations(count, axis, generator, dtype=dtype))
    return rotate_samples(samples, rotations), rotations


@dataclass(frozen=True)
class Augmentation:
    """A recipe applied to a SampleSet: jitter (sigma, clip), point dropout (up to
    max_dropout; 0 = off) and, with `rotate`, a random rotation of each cloud and its grasps:
    uniform on SO(3), or about `rotation_axis` of the object frame when one is given (about
    the vertical (0, 0, 1), the turned grasp meets gravity exactly as the original did)."""

    sigma: float = DEFAULT_SIGMA
    clip: float = DEFAULT_CLIP
    max_dropout: float = DEFAULT_MAX_DROPOUT
    rotate: bool = False
    rotation_axis: tuple | None = None

    def __call__(self, samples, generator: torch.Generator | None = None):
        """The augmented copy of `samples` (a nicag.data.SampleSet)."""
        from nicag.data.samples import SampleSet

        if self.rotate:
            samples, _ = random_rotate(samples, generator, axis=self.rotation_axis)
        points = samples.points
        if self.max_dropout > 0:
            points = point_dropout(points, self.max_dropout, generator)
        if self.sigma > 0:
            points = jitter(points, self.sigma, self.clip, generator)
        return SampleSet(points, samples.object_index, samples.grasps, samples.fields)
