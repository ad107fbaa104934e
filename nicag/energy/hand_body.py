"""The hand's sphere cover and contact pads as tensors, posed in one batched step.

`HandSpheres` (nicag.energy.hand_spheres) describes them in link frames; a `HandBody` holds
the same numbers as torch tensors and places them with the link poses that the torch
kinematics gives, so synthesis, refinement and training pose the hand the same way.
"""

from __future__ import annotations

import torch


class HandBody:
    """Spheres (S) and pads (P) of a hand in torch, with the finger pairs that may not overlap.

    sphere_link (S,), sphere_centre (S, 3) local, sphere_radius (S,), sphere_finger (S,)
    (-1: palm); pad_link (P,), pad_point (P, 3) local, pad_finger (P,); finger_spheres: the
    indices of the spheres on a finger; pair (F, F) 1 for two finger spheres of different
    fingers (upper triangle), pair_reach (F, F) their radii summed.
    """

    def __init__(self, spheres, dtype=torch.float32):
        self.dtype = dtype
        self.pad_link = torch.as_tensor(spheres.pad_link, dtype=torch.long)
        self.pad_point = torch.as_tensor(spheres.pad_point, dtype=dtype)
        self.pad_finger = torch.as_tensor(spheres.pad_finger, dtype=torch.long)
        self.sphere_link = torch.as_tensor(spheres.sphere_link, dtype=torch.long)
        self.sphere_centre = torch.as_tensor(spheres.sphere_centre, dtype=dtype)
        self.sphere_radius = torch.as_tensor(spheres.sphere_radius, dtype=dtype)
        finger = torch.as_tensor(spheres.sphere_finger, dtype=torch.long)
        self.sphere_finger = finger
        self.finger_spheres = torch.nonzero(finger >= 0).squeeze(-1)
        finger, radius = finger[self.finger_spheres], self.sphere_radius[self.finger_spheres]
        # pairs of different fingers only: the links of one finger touch by design
        self.pair = torch.triu(finger[:, None] != finger[None], 1).to(dtype)
        self.pair_reach = radius[:, None] + radius[None]
        self.fingers = int(self.pad_finger.max()) + 1 if len(self.pad_finger) else 0

    @staticmethod
    def place(poses: torch.Tensor, link: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
        """(B, K, 3) positions of local points (K, 3) or (B, K, 3) on links (K,) or (B, K),
        given link poses (B, L, 4, 4) in the frame wanted."""
        if link.ndim == 1:
            chosen = poses.index_select(1, link)  # (B, K, 4, 4)
        else:
            chosen = poses[torch.arange(len(poses))[:, None], link]
        return (chosen[..., :3, :3] @ local[..., None]).squeeze(-1) + chosen[..., :3, 3]

    def sphere_centres(self, poses: torch.Tensor) -> torch.Tensor:
        """(B, S, 3) sphere centres for link poses (B, L, 4, 4)."""
        return self.place(poses, self.sphere_link, self.sphere_centre.to(poses.dtype))

    def pads(self, poses: torch.Tensor) -> torch.Tensor:
        """(B, P, 3) every pad's position for link poses (B, L, 4, 4)."""
        return self.place(poses, self.pad_link, self.pad_point.to(poses.dtype))
