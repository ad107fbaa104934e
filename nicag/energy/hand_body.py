"""The hand's sphere cover and contact pads as tensors, posed in one batched step.

`HandSpheres` (nicag.energy.hand_spheres) describes them in link frames; a `HandBody` holds
the same numbers as torch tensors and places them with the link poses that the torch
kinematics gives, so synthesis, refinement and training pose the hand the same way.
"""

from __future__ import annotations

import torch

# finger spheres per bounding cluster of the finger-finger term: small enough that the
# clusters of two fingers side by side rarely all meet
CLUSTER_SIZE = 8


class HandBody:
    """Spheres (S) and pads (P) of a hand in torch, with the finger pairs that may not overlap.

    sphere_link (S,), sphere_centre (S, 3) local, sphere_radius (S,), sphere_finger (S,)
    (-1: palm); pad_link (P,), pad_point (P, 3) local, pad_finger (P,); finger_spheres: the
    indices of the spheres on a finger; pair (F, F) 1 for two finger spheres of different
    fingers (upper triangle), pair_reach (F, F) their radii summed.

    `self_overlap` gives the same sum as `terms.self_overlap` over those pairs, but only
    measures the spheres of two clusters (runs of spheres along a link) whose bounding
    spheres meet: a hand of mesh links (400 finger spheres) otherwise compares 80,000
    pairs per pose and step.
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
        self._cluster_pairs(finger, radius)

    def _cluster_pairs(self, finger, radius) -> None:
        """Bounding spheres of clusters of finger spheres (runs of at most `CLUSTER_SIZE`
        along each link's long axis), the cluster pairs of different fingers, and per
        cluster pair its sphere pairs (positions in finger_spheres, packed with offsets)."""
        link = self.sphere_link[self.finger_spheres]
        centre = self.sphere_centre[self.finger_spheres].double()
        members = []
        for k in torch.unique(link):
            own = torch.nonzero(link == k).squeeze(-1)
            spread = centre[own] - centre[own].mean(0)
            axis = torch.linalg.svd(spread, full_matrices=False).Vh[0] if len(own) > 1 else spread.new_ones(3)
            ordered = own[torch.argsort(spread @ axis)]
            members += [(int(k), run) for run in torch.split(ordered, CLUSTER_SIZE)]
        bound_centre = [centre[run].mean(0) for _, run in members]
        bound_radius = [((centre[run] - c).norm(dim=-1) + radius[run].double()).amax()
                        for (_, run), c in zip(members, bound_centre)]
        first, second, offsets, pair_first, pair_second = [], [], [0], [], []
        for a in range(len(members)):
            for b in range(a + 1, len(members)):
                if finger[members[a][1][0]] == finger[members[b][1][0]]:
                    continue
                first.append(a)
                second.append(b)
                i, j = torch.meshgrid(members[a][1], members[b][1], indexing="ij")
                pair_first.append(i.reshape(-1))
                pair_second.append(j.reshape(-1))
                offsets.append(offsets[-1] + i.numel())
        long = dict(dtype=torch.long)
        self.bound_link = torch.tensor([k for k, _ in members], **long)
        self.bound_centre = torch.stack(bound_centre).to(self.dtype) if members else torch.zeros(0, 3, dtype=self.dtype)
        bound_radius = torch.stack(bound_radius) if members else torch.zeros(0, dtype=torch.float64)
        self.cluster_first, self.cluster_second = torch.tensor(first, **long), torch.tensor(second, **long)
        self.cluster_reach = (bound_radius[self.cluster_first] + bound_radius[self.cluster_second]).to(self.dtype)
        self.pair_offset = torch.tensor(offsets, **long)
        self.pair_first = torch.cat(pair_first) if pair_first else torch.zeros(0, **long)
        self.pair_second = torch.cat(pair_second) if pair_second else torch.zeros(0, **long)
        self.pair_radius_sum = (radius[self.pair_first] + radius[self.pair_second]).to(self.dtype)

    def self_overlap(self, poses: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
        """(B,) the overlap of spheres of different fingers (m, summed), for link poses
        (B, L, 4, 4) and the sphere centres (B, S, 3) they give (in any one frame: only
        distances are measured, and the link poses' frame may differ from the centres')."""
        batch = len(centres)
        out = centres.new_zeros(batch)
        if not len(self.cluster_first):
            return out
        with torch.no_grad():  # which cluster pairs come near: no gradient flows through the choice
            bounds = self.place(poses, self.bound_link, self.bound_centre.to(poses.dtype))
            near = (bounds[:, self.cluster_first] - bounds[:, self.cluster_second]).norm(dim=-1) < \
                self.cluster_reach.to(poses.dtype)
            pose, near_pair = torch.nonzero(near, as_tuple=True)
            counts = self.pair_offset[near_pair + 1] - self.pair_offset[near_pair]
            pose = torch.repeat_interleave(pose, counts)
            start = torch.repeat_interleave(self.pair_offset[near_pair] - (torch.cumsum(counts, 0) - counts), counts)
            pair = start + torch.arange(len(pose))
        finger = centres[:, self.finger_spheres]
        gap = finger[pose, self.pair_first[pair]] - finger[pose, self.pair_second[pair]]
        # the clamp keeps the gradient finite where two centres coincide
        between = (gap * gap).sum(-1).clamp_min(1e-24).sqrt()
        overlap = torch.relu(self.pair_radius_sum[pair].to(centres.dtype) - between)
        return out.index_add(0, pose, overlap)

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
