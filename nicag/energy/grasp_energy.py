"""The grasp energy of a batch of hand poses on one object, in torch.

E = E_fc + w_dis E_dis + w_pen E_pen + w_spen E_spen + w_joints E_joints, per pose:

- E_fc: the norm of the net wrench that unit forces along the object's inward normals at
  the chosen contact pads would exert (zero when the contacts can balance each other, a
  relaxed force closure);
- E_dis: the pads' unsigned distances to the object surface (m);
- E_pen: the overlap of the hand's spheres with the object, radius minus the centre's
  signed distance (m, summed): it is positive exactly when hand points lie inside the
  object, which is also when object points lie inside the hand;
- E_spen: the overlap of spheres of different fingers (m, summed);
- E_joints: how far the free joints are beyond their limits (rad, summed).

A pose is (t (B, 3), rotation as two columns r6 (B, 6), free joints (B, F)); the wrist is
in the object frame, like every nicag grasp.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from nicag.rotations import rot6d_to_matrix

TERMS = ("fc", "dis", "pen", "spen", "joints")


@dataclass(frozen=True)
class Weights:
    dis: float = 100.0
    pen: float = 100.0
    spen: float = 10.0
    joints: float = 1.0


class GraspEnergy:
    """Energy of hand poses of `hand` on the object of `field` (an ObjectField).

    contacts: (B, C) pad indices chosen per pose. `theta(free)` gives full joint vectors
    with couplings applied. `terms(t, r6, free, contacts)` -> {term: (B,)};
    `total(terms)` the weighted sum.
    """

    def __init__(self, hand, spheres, field, weights: Weights, dtype=torch.float32):
        from nicag.energy.hand_body import HandBody

        spec = hand.spec
        self.dtype = dtype
        self.kin = hand.kinematics(dtype=dtype)
        self.field = field
        self.weights = weights
        self.body = HandBody(spheres, dtype)
        self.free = torch.tensor([spec.index(n) for n in spec.free_joints])
        self.lower = torch.tensor(spec.lower[self.free.numpy()], dtype=dtype)
        self.upper = torch.tensor(spec.upper[self.free.numpy()], dtype=dtype)
        position = {int(j): k for k, j in enumerate(self.free)}
        self.follower = torch.tensor([spec.index(c.follower) for c in spec.couplings], dtype=torch.long)
        self.source = torch.tensor([position[spec.index(c.source)] for c in spec.couplings], dtype=torch.long)
        self.multiplier = torch.tensor([c.multiplier for c in spec.couplings], dtype=dtype)
        self.offset = torch.tensor([c.offset for c in spec.couplings], dtype=dtype)
        self.dof = spec.dof

    def theta(self, free: torch.Tensor) -> torch.Tensor:
        """(B, dof) joint vectors: the free joints, and their followers through the couplings."""
        theta = free.new_zeros(free.shape[:-1] + (self.dof,))
        theta = theta.index_copy(-1, self.free, free)
        coupled = free.index_select(-1, self.source) * self.multiplier + self.offset
        return theta.index_copy(-1, self.follower, coupled)

    def _posed(self, t, r6, free):
        """(link poses in the base frame (B, L, 4, 4), rotation (B, 3, 3), hand points in the object frame)."""
        rotation = rot6d_to_matrix(r6)
        poses, points = self.kin.link_poses_and_surface_points(self.theta(free))
        return poses, rotation, points @ rotation.transpose(-1, -2) + t[:, None]

    @staticmethod
    def _to_world(poses, rotation, t, link, local):
        """(B, K, 3) object-frame positions of local points (K, 3) or (B, K, 3) on links (B, K)."""
        chosen = poses[torch.arange(len(t))[:, None], link]  # (B, K, 4, 4)
        base = (chosen[..., :3, :3] @ local[..., None]).squeeze(-1) + chosen[..., :3, 3]
        return base @ rotation.transpose(-1, -2) + t[:, None]

    def pads(self, t, r6, free, contacts) -> torch.Tensor:
        """(B, C, 3) positions of the chosen pads."""
        poses, rotation, _ = self._posed(t, r6, free)
        return self._to_world(poses, rotation, t, self.body.pad_link[contacts], self.body.pad_point[contacts])

    def hand_points(self, t, r6, free) -> torch.Tensor:
        """(B, N, 3) hand surface points in the object frame."""
        return self._posed(t, r6, free)[2]

    def terms(self, t, r6, free, contacts) -> dict:
        """{term: (B,)} unweighted (see the module docstring)."""
        from nicag.energy import terms

        body = self.body
        poses, rotation, world = self._posed(t, r6, free)
        pads = self._to_world(poses, rotation, t, body.pad_link[contacts], body.pad_point[contacts])  # (B, C, 3)
        pad_distance = self.field.distance(pads)
        normal = self._normals(pads)
        force = -normal.sum(1)  # inward unit forces at the contacts
        torque = torch.cross(pads, -normal, dim=-1).sum(1)
        fc = torch.cat([force, torque / 0.05], dim=-1).norm(dim=-1)  # torque over a 5 cm lever: one unit

        centres = self._to_world(poses, rotation, t, body.sphere_link.expand(len(t), -1), body.sphere_centre)
        pen = terms.sphere_overlap(body.sphere_radius, self.field.distance(centres))
        spen = body.self_overlap(poses, centres)
        joints = terms.beyond_limits(free, self.lower, self.upper)
        return {"fc": fc, "dis": pad_distance.abs().sum(-1), "pen": pen, "spen": spen,
                "joints": joints}

    def _normals(self, points: torch.Tensor, h: float | None = None) -> torch.Tensor:
        """Outward unit normals by central differences of the field (differentiable)."""
        h = h or self.field.pitch
        steps = torch.eye(3, dtype=points.dtype) * h
        probes = torch.cat([points[..., None, :] + steps, points[..., None, :] - steps], dim=-2)
        d = self.field.distance(probes)
        grad = (d[..., :3] - d[..., 3:]) / (2 * h)
        return grad / grad.norm(dim=-1, keepdim=True).clamp_min(1e-6)

    def total(self, terms: dict) -> torch.Tensor:
        w = self.weights
        return terms["fc"] + w.dis * terms["dis"] + w.pen * terms["pen"] + w.spen * terms["spen"] + \
            w.joints * terms["joints"]
