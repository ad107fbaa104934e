"""A canonical heading for each cloud: the turn about the vertical that lines its points up.

Gravity points along -z of the object frame, so turning an object about z keeps every
grasp of it as good as it was. The model makes use of that by working in a frame whose x
axis follows the cloud's horizontal principal axis (its longest horizontal spread),
pointing to the side its points trail further out to (a positive third moment): a turned
object gives the same canonical cloud, and its grasps come out turned with it.

For a cloud whose horizontal spread is round (a cylinder, a sphere) the heading is set
by sampling noise; such objects have no preferred heading, so nothing is lost.
"""

from __future__ import annotations

import torch

from nicag.rotations import axis_angle_to_matrix


def upright_headings(points: torch.Tensor) -> torch.Tensor:
    """(..., N, 3) clouds -> (...,) heading angles (rad) of their horizontal principal axis."""
    xy = points[..., :2].detach().to(torch.float64)
    d = xy - xy.mean(-2, keepdim=True)
    cxx, cyy, cxy = (d[..., 0] ** 2).mean(-1), (d[..., 1] ** 2).mean(-1), (d[..., 0] * d[..., 1]).mean(-1)
    heading = 0.5 * torch.atan2(2 * cxy, cxx - cyy)  # the axis, up to a half turn
    along = d[..., 0] * heading.cos()[..., None] + d[..., 1] * heading.sin()[..., None]
    flip = (along ** 3).mean(-1) < 0
    return torch.where(flip, heading + torch.pi, heading)


def upright_frames(points: torch.Tensor) -> torch.Tensor:
    """(..., N, 3) clouds -> (..., 3, 3) rotations C about z taking each cloud's object
    frame to its canonical one (p_canonical = C p)."""
    heading = upright_headings(points)
    vertical = torch.tensor([0.0, 0.0, 1.0], dtype=heading.dtype, device=heading.device).expand(heading.shape + (3,))
    return axis_angle_to_matrix(vertical, -heading).to(points.dtype)
