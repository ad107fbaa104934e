"""Rotation helpers, batched over leading dimensions and differentiable.

Quaternions are (w, x, y, z). The 6-d representation is the first two columns of the
rotation matrix (Zhou et al., CVPR 2019), continuous and so well suited to networks.
"""

from __future__ import annotations

import torch


def _safe_normalize(v: torch.Tensor, dim: int = -1, eps: float = 1e-12) -> torch.Tensor:
    return v / v.norm(dim=dim, keepdim=True).clamp_min(eps)


def quat_normalize(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternion with non-negative w (q and -q are the same rotation)."""
    q = _safe_normalize(q)
    return torch.where(q[..., :1] < 0, -q, q)


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternion (w, x, y, z), normalized here, to (..., 3, 3) rotation."""
    w, x, y, z = _safe_normalize(q).unbind(-1)
    rows = (
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    )
    return torch.stack(rows, dim=-1).reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(m: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation to (..., 4) unit quaternion (w, x, y, z) with w >= 0.

    Uses the numerically best of the four candidate formulas per element.
    """
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    candidates = torch.stack(
        [
            torch.stack([1 + m00 + m11 + m22, m21 - m12, m02 - m20, m10 - m01], -1),
            torch.stack([m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20], -1),
            torch.stack([m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21], -1),
            torch.stack([m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22], -1),
        ],
        dim=-2,
    )  # (..., 4, 4): row k is 4 * q_k * q
    diag = torch.stack([candidates[..., k, k] for k in range(4)], -1)
    best = diag.argmax(-1, keepdim=True)
    chosen = torch.gather(candidates, -2, best[..., None].expand(*best.shape[:-1], 1, 4)).squeeze(-2)
    return quat_normalize(chosen)


def quat_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a * b of (..., 4) quaternions (w, x, y, z)."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        -1,
    )


def axis_angle_to_matrix(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula: unit (..., 3) axes and (...) angles to (..., 3, 3)."""
    x, y, z = axis.unbind(-1)
    zero = torch.zeros_like(x)
    k = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(axis.shape[:-1] + (3, 3))
    s = torch.sin(angle)[..., None, None]
    c = torch.cos(angle)[..., None, None]
    eye = torch.eye(3, dtype=axis.dtype, device=axis.device).expand_as(k)
    return eye + s * k + (1 - c) * (k @ k)


def rpy_to_matrix(rpy: torch.Tensor) -> torch.Tensor:
    """URDF roll-pitch-yaw (fixed axes x, y, z) to (..., 3, 3): Rz(yaw) Ry(pitch) Rx(roll)."""
    eye = torch.eye(3, dtype=rpy.dtype, device=rpy.device)
    rx = axis_angle_to_matrix(eye[0].expand_as(rpy), rpy[..., 0])
    ry = axis_angle_to_matrix(eye[1].expand_as(rpy), rpy[..., 1])
    rz = axis_angle_to_matrix(eye[2].expand_as(rpy), rpy[..., 2])
    return rz @ ry @ rx


def rot6d_to_matrix(r6: torch.Tensor) -> torch.Tensor:
    """(..., 6) = two 3-vectors, Gram-Schmidt into the first two columns of a rotation."""
    a1, a2 = r6[..., :3], r6[..., 3:]
    b1 = _safe_normalize(a1)
    b2 = _safe_normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def matrix_to_rot6d(m: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation to its (..., 6) representation (first two columns)."""
    return torch.cat([m[..., :, 0], m[..., :, 1]], dim=-1)


def random_quaternions(n: int, generator: torch.Generator | None = None, dtype=torch.float32) -> torch.Tensor:
    """n rotations uniform on SO(3), as (n, 4) unit quaternions with w >= 0."""
    q = torch.randn(n, 4, generator=generator, dtype=dtype)
    return quat_normalize(q)


def make_transform(rotation: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) and (..., 3) to a (..., 4, 4) homogeneous transform."""
    top = torch.cat([rotation, translation[..., None]], dim=-1)
    bottom = torch.zeros(top.shape[:-2] + (1, 4), dtype=top.dtype, device=top.device)
    bottom[..., 0, 3] = 1
    return torch.cat([top, bottom], dim=-2)


def rotation_angle_between(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Geodesic angle (radians) between (..., 3, 3) rotations."""
    rel = a.transpose(-1, -2) @ b
    cos = ((rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1)
    return torch.arccos(cos)
