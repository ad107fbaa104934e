"""The grasp: wrist pose (translation, quaternion w-x-y-z) and the hand's joint angles."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from nicag.errors import InputError


def as_float_tensor(value, name: str, dtype: torch.dtype | None = None, device=None) -> torch.Tensor:
    """Tensor from array-like input; integers and non-finite values are refused by name."""
    # a copy: specs hold read-only numpy arrays, which torch cannot share
    tensor = value if isinstance(value, torch.Tensor) else torch.tensor(np.asarray(value))
    if not tensor.is_floating_point():
        if isinstance(value, torch.Tensor):
            raise InputError(f"{name} must be a floating-point tensor, got dtype {tensor.dtype}")
        tensor = tensor.to(torch.get_default_dtype())
    if dtype is not None or device is not None:
        tensor = tensor.to(dtype=dtype or tensor.dtype, device=device or tensor.device)
    if not bool(torch.isfinite(tensor).all()):
        raise InputError(f"{name} contains NaN or inf")
    return tensor


@dataclass(frozen=True)
class Grasp:
    """A batch of grasps. Shapes t (..., 3), q (..., 4) as (w, x, y, z), theta (..., dof).

    The wrist pose is the pose of the hand's base frame (the URDF root link) in the
    object (or world) frame. Array-likes are converted to tensors; all three must share
    one batch shape.
    """

    t: torch.Tensor
    q: torch.Tensor
    theta: torch.Tensor

    def __post_init__(self):
        t = as_float_tensor(self.t, "grasp t")
        q = as_float_tensor(self.q, "grasp q", dtype=t.dtype, device=t.device)
        theta = as_float_tensor(self.theta, "grasp theta", dtype=t.dtype, device=t.device)
        for name, value, size in (("t", t, 3), ("q", q, 4)):
            if value.ndim == 0 or value.shape[-1] != size:
                raise InputError(f"grasp {name} must have shape (..., {size}), got {tuple(value.shape)}")
        if theta.ndim == 0:
            raise InputError("grasp theta must have shape (..., dof), got a scalar")
        if not (t.shape[:-1] == q.shape[:-1] == theta.shape[:-1]):
            raise InputError(
                f"grasp t, q and theta must share a batch shape, got {tuple(t.shape)}, "
                f"{tuple(q.shape)} and {tuple(theta.shape)}"
            )
        if bool((q.norm(dim=-1) < 1e-8).any()):
            raise InputError("grasp q contains a zero quaternion")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "theta", theta)

    @classmethod
    def identity(cls, theta) -> "Grasp":
        """Grasps with the wrist at the origin, unrotated, for the given joint angles."""
        theta = as_float_tensor(theta, "grasp theta")
        batch = theta.shape[:-1]
        q = torch.zeros(batch + (4,), dtype=theta.dtype, device=theta.device)
        q[..., 0] = 1
        return cls(torch.zeros(batch + (3,), dtype=theta.dtype, device=theta.device), q, theta)

    @property
    def batch_shape(self) -> torch.Size:
        return self.t.shape[:-1]

    @property
    def dof(self) -> int:
        return self.theta.shape[-1]

    def __len__(self) -> int:
        if not self.batch_shape:
            raise TypeError("a single grasp has no length")
        return self.batch_shape[0]

    def __getitem__(self, index) -> "Grasp":
        return Grasp(self.t[index], self.q[index], self.theta[index])

    def to(self, dtype: torch.dtype | None = None, device=None) -> "Grasp":
        return Grasp(*(x.to(dtype=dtype or x.dtype, device=device or x.device) for x in (self.t, self.q, self.theta)))

    def wrist_matrix(self) -> torch.Tensor:
        """(..., 4, 4) pose of the hand base frame."""
        from nicag.rotations import make_transform, quat_to_matrix

        return make_transform(quat_to_matrix(self.q), self.t)

    def as_array(self) -> torch.Tensor:
        """(..., 7 + dof): t, q, theta side by side, the layout of stored datasets."""
        return torch.cat([self.t, self.q, self.theta], dim=-1)

    @classmethod
    def from_array(cls, array, dof: int) -> "Grasp":
        array = as_float_tensor(array, "grasp array")
        if array.shape[-1] != 7 + dof:
            raise InputError(f"grasp array must have 7 + {dof} = {7 + dof} columns, got {array.shape[-1]}")
        return cls(array[..., :3], array[..., 3:7], array[..., 7:])

    @staticmethod
    def cat(grasps: list["Grasp"]) -> "Grasp":
        return Grasp(*(torch.cat([getattr(g, k) for g in grasps]) for k in ("t", "q", "theta")))
