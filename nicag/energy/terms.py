"""The grasp energy's terms as pure batched functions, in metres and radians.

Synthesis (`GraspEnergy`), refinement and the grasp model's training terms all call these,
each with its own weights. Every function takes posed quantities (from `HandBody` and a
field) and returns one value per pose (B,).
"""

from __future__ import annotations

import torch


def sphere_overlap(radius: torch.Tensor, centre_distance: torch.Tensor) -> torch.Tensor:
    """(B,) hand inside the object: the sum over the hand's spheres of radius minus the
    signed distance of the centre to the object surface, where positive (m). A sphere
    overlaps the object exactly when its centre is nearer the surface than its radius."""
    return torch.relu(radius - centre_distance).sum(-1)


def points_inside_spheres(points: torch.Tensor, centres: torch.Tensor, radius: torch.Tensor,
                          cloud_index: torch.Tensor | None = None) -> torch.Tensor:
    """(B,) object inside the hand: the sum over object surface points of how deep each
    lies in the deepest sphere that holds it (m).

    points (O, N, 3) object clouds, with cloud_index (B,) naming each pose's cloud (or
    (B, N, 3) without it); centres (B, S, 3), radius (S,). The sphere cover lies inside
    the hand's solids, so a point it holds is inside the hand.
    """
    clouds = points if cloud_index is None else points.index_select(0, cloud_index)
    with torch.no_grad():  # which sphere holds each point deepest: no gradient flows through the choice
        deepest, sphere = (radius - torch.cdist(clouds, centres)).max(-1)  # (B, N)
    if not torch.is_grad_enabled() or not any(t.requires_grad for t in (clouds, centres, radius)):
        return torch.relu(deepest).sum(-1)
    # the graph holds only the points inside the hand (a few of B x N), not B x N x S distances:
    # the same sum and, away from ties between spheres, the same gradient as the dense form
    pose, point = torch.nonzero(deepest > 0, as_tuple=True)
    held = sphere[pose, point]
    gap = clouds[pose, point] - centres[pose, held]
    depth = radius[held] - (gap * gap).sum(-1).clamp_min(1e-24).sqrt()  # the clamp: finite where they coincide
    return centres.new_zeros(len(centres)).index_add(0, pose, torch.relu(depth).to(centres.dtype))


def finger_contact(pad_distance: torch.Tensor, pad_finger: torch.Tensor, fingers: int) -> torch.Tensor:
    """(B,) the sum over fingers of the distance of the finger's nearest pad to the object
    surface (m): zero when every finger touches with one of its pads."""
    per_finger = pad_distance.new_full(pad_distance.shape[:-1] + (fingers,), float("inf"))
    index = pad_finger.expand_as(pad_distance)
    per_finger = per_finger.scatter_reduce(-1, index, pad_distance, reduce="amin")
    return per_finger.sum(-1)


def cloud_distance(points: torch.Tensor, clouds: torch.Tensor, cloud_index: torch.Tensor | None = None) -> torch.Tensor:
    """(B, K) unsigned distance of points (B, K, 3) to the nearest point of their cloud
    (clouds (O, N, 3) picked by cloud_index (B,), or (B, N, 3))."""
    cloud = clouds if cloud_index is None else clouds.index_select(0, cloud_index)
    with torch.no_grad():  # each point's nearest cloud point: no gradient flows through the choice
        nearest, which = torch.cdist(points, cloud).min(-1)  # (B, K)
    if not torch.is_grad_enabled() or not (points.requires_grad or cloud.requires_grad):
        return nearest
    # the graph holds B x K distances, not B x K x N: the same values and, away from ties, gradient
    gap = points - torch.gather(cloud, 1, which[..., None].expand(*which.shape, 3))
    return (gap * gap).sum(-1).clamp_min(1e-24).sqrt()  # the clamp: finite where a point lies on the cloud


def self_overlap(finger_centres: torch.Tensor, pair: torch.Tensor, reach: torch.Tensor) -> torch.Tensor:
    """(B,) fingers inside each other: the overlap of spheres of different fingers (m, summed)."""
    between = torch.cdist(finger_centres, finger_centres)
    return (torch.relu(reach - between) * pair).sum((-1, -2))


def beyond_limits(free: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
    """(B,) how far the free joints are beyond their limits (rad or m, summed)."""
    return (torch.relu(free - upper) + torch.relu(lower - free)).sum(-1)
