"""The open aperture of a hand: the largest object its open hand can take.

Definition: with the hand at its pregrasp, the opposing finger is the one whose fingertip
lies farthest from the centroid of the other fingertips (the thumb of a hand, either jaw
of a symmetric gripper: the first in `fingertip_links` order on a tie), or the fingertip
link named by `metadata["opposing_finger"]`. The aperture is the diameter of the largest
sphere centred on the segment from that fingertip to the others' centroid that meets no
part of the hand's collision geometry: at each of `APERTURE_SAMPLES` evenly spaced centres
(both ends and the midpoint among them) the sphere's radius is the distance to the nearest
hand surface, zero where the centre lies inside a shape.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nicag.errors import HandSpecError

APERTURE_SAMPLES = 129  # odd, so the midpoint of the segment is one of the centres


@dataclass(frozen=True)
class Aperture:
    """diameter (m); centre (3,) of the largest sphere, in the hand base frame; opposing:
    the fingertip link of the opposing finger; others: the fingertip links it opposes;
    axis (3,): the unit vector from the opposing fingertip to the others' centroid, the
    line the object is held across."""

    diameter: float
    centre: np.ndarray
    opposing: str
    others: tuple[str, ...]
    axis: np.ndarray


def opposing_finger(hand, tips: np.ndarray) -> int:
    """Index into `hand.spec.fingertip_links` of the opposing fingertip (see the module doc)."""
    links = hand.spec.fingertip_links
    given = hand.spec.metadata.get("opposing_finger")
    if given is not None:
        if given not in links:
            raise HandSpecError(f"hand {hand.spec.name!r}: metadata opposing_finger {given!r} is not one of its "
                                f"fingertip links ({', '.join(links)})")
        return links.index(given)
    spread = [np.linalg.norm(tips[k] - np.delete(tips, k, axis=0).mean(0)) for k in range(len(tips))]
    return int(np.argmax(np.round(spread, 9)))  # rounded: a symmetric gripper's tie goes to the first


def open_aperture(hand) -> Aperture:
    """The open aperture of a Hand (module doc); HandSpecError when it has fewer than two fingertips."""
    import torch
    import trimesh

    from nicag.geometry import geometry_mesh

    spec = hand.spec
    if len(spec.fingertip_links) < 2:
        raise HandSpecError(f"hand {spec.name!r}: an aperture needs two fingertips or more, it has "
                            f"{len(spec.fingertip_links)} ({', '.join(spec.fingertip_links) or 'none'})")
    kin = hand.kinematics(dtype=torch.float64)
    pregrasp = torch.tensor(spec.pregrasp)
    with torch.no_grad():
        tips = kin.fingertips(pregrasp).numpy()
        poses = {link: pose.numpy() for link, pose in kin.link_poses(pregrasp).items()}
    k = opposing_finger(hand, tips)
    others = np.delete(tips, k, axis=0).mean(0)
    centres = tips[k] + np.linspace(0.0, 1.0, APERTURE_SAMPLES)[:, None] * (others - tips[k])
    shapes = []
    for link in spec.geometry_links:
        for geometry in hand.urdf_info.geometry[link]:
            shapes.append(geometry_mesh(geometry).apply_transform(poses[link]))
    _, distance, _ = trimesh.proximity.closest_point(trimesh.util.concatenate(shapes), centres)
    inside = np.zeros(len(centres), dtype=bool)
    for shape in shapes:
        if shape.is_watertight:  # an open mesh has no inside to test
            inside |= shape.contains(centres)
    radius = np.where(inside, 0.0, distance)
    best = int(np.argmax(radius))
    links = spec.fingertip_links
    axis = (others - tips[k]) / max(float(np.linalg.norm(others - tips[k])), 1e-12)
    return Aperture(2.0 * float(radius[best]), centres[best], links[k], tuple(links[:k] + links[k + 1:]), axis)
