"""What grasp synthesis needs to know about a hand: how it approaches and how it closes.

Everything is derived from the HandSpec and its URDF, so any registered hand works.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class HandFrames:
    """Approach axis, grasp centre and finger chains of a hand, in its base frame.

    approach: unit palm normal (`Hand.approach`: the checked `metadata["palm_normal"]`, else
    the direction from the palm to the closed fingertips). centre: the point the object is aimed
    at (the centroid of the fingertips in the closed configuration). reach: the largest
    distance of a hand surface point from the centre, with the fingers open.
    fingers: {name: theta indices} for each finger (`Hand.link_fingers`), and under None
    the joints of the palm's own chain (a wrist or slider above the fingers), if any;
    link_finger: {link: finger name or None for links of the palm}.
    closing: per joint +1 / -1 / 0, the sign of (closed - pregrasp).
    """

    approach: np.ndarray
    centre: np.ndarray
    reach: float
    fingers: dict
    link_finger: dict
    closing: np.ndarray

    def finger_index(self) -> np.ndarray:
        """(dof,) index of the finger each joint belongs to (order of `fingers`)."""
        out = np.zeros(sum(len(v) for v in self.fingers.values()), dtype=np.intp)
        for k, joints in enumerate(self.fingers.values()):
            out[joints] = k
        return out

    def fingers_of(self, links) -> set:
        """The fingers (names) that the given links belong to; palm links are left out."""
        return {self.link_finger.get(link) for link in links} - {None}


def hand_frames(hand) -> HandFrames:
    """The HandFrames of a Hand (see HandFrames for how each part is derived)."""
    import torch

    spec = hand.spec
    kin = hand.kinematics(dtype=torch.float64)
    pregrasp, closed = torch.tensor(spec.pregrasp), torch.tensor(spec.closed)
    with torch.no_grad():
        tips_closed = (kin.fingertips(closed) if spec.fingertip_links else kin.surface_points(closed)).numpy()
        surface = kin.surface_points(pregrasp).numpy()
    approach = np.array(hand.approach, dtype=np.float64)
    centre = tips_closed.mean(0)
    reach = float(np.linalg.norm(surface - centre, axis=1).max())

    link_finger = hand.link_fingers
    child_of = {j.name: j.child for j in hand.urdf_info.joints}
    fingers: dict[str, list[int]] = {}
    for k, name in enumerate(spec.joint_names):
        fingers.setdefault(link_finger[child_of[name]], []).append(k)
    closing = np.sign(np.round(spec.closed - spec.pregrasp, 9))
    return HandFrames(approach, centre, reach, fingers, link_finger, closing)


def palm_angles(frames: HandFrames, q) -> np.ndarray:
    """(N,) degrees between the palm's approach axis of wrists q (N, 4 as w, x, y, z) and +z.

    Below 45: palm up (under the object); above 135: palm down; between: sideways.
    """
    import torch

    from nicag.rotations import quat_to_matrix

    rotation = quat_to_matrix(torch.as_tensor(np.asarray(q, dtype=np.float64))).numpy()
    up = (rotation @ frames.approach)[..., 2]
    return np.degrees(np.arccos(np.clip(up, -1.0, 1.0)))
