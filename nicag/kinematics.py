"""Batched, differentiable forward kinematics of a hand, built once from Pinocchio.

Pinocchio reads the URDF and supplies joint placements, joint axes and link frames.
They become tensors here; the forward pass is a pure function of those tensors and
theta. Joints are grouped by depth in the tree, so a hand of five 4-joint fingers
needs four batched steps, not twenty.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from nicag.errors import InputError, URDFError
from nicag.geometry import sample_link_surfaces
from nicag.grasp import Grasp
from nicag.hand import SURFACE_CHUNK
from nicag.rotations import make_transform, quat_to_matrix

_REVOLUTE_AXES = {"JointModelRX": (1, 0, 0), "JointModelRY": (0, 1, 0), "JointModelRZ": (0, 0, 1)}
_PRISMATIC_AXES = {"JointModelPX": (1, 0, 0), "JointModelPY": (0, 1, 0), "JointModelPZ": (0, 0, 1)}


def _joint_axis(joint_model) -> tuple[np.ndarray, bool]:
    """(unit axis in the joint frame, is_prismatic) of a one-dof Pinocchio joint."""
    kind = joint_model.shortname()
    if kind in _REVOLUTE_AXES:
        return np.array(_REVOLUTE_AXES[kind], dtype=float), False
    if kind in _PRISMATIC_AXES:
        return np.array(_PRISMATIC_AXES[kind], dtype=float), True
    if kind in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
        return np.array(joint_model.extract().axis, dtype=float), kind.startswith("JointModelPrismatic")
    raise URDFError(f"joint type {kind} is not supported by nicag's kinematics")


def _skew(axis: np.ndarray) -> np.ndarray:
    x, y, z = axis
    return np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]], dtype=float)


class HandKinematics(nn.Module):
    """Forward kinematics of every URDF link, and posed surface points.

    link_poses(theta, wrist=None) -> {link: (..., 4, 4)} in the hand base frame (the URDF
    root link), or in the world when a wrist pose (a Grasp, or (..., 4, 4)) is given.
    surface_points(grasp) -> (..., N, 3) posed points sampled once from the link geometry.
    """

    def __init__(self, hand):
        super().__init__()
        spec = hand.spec
        model = hand.pinocchio_model
        self.hand_name = spec.name
        self.dof = spec.dof
        self._fingertip_links = spec.fingertip_links

        # Pinocchio joints (1..njoints-1), re-ordered by depth so each level is a slice.
        pin_joints = list(range(1, model.njoints))
        depth = {0: 0}
        for j in pin_joints:
            depth[j] = depth[model.parents[j]] + 1
        order = sorted(pin_joints, key=lambda j: (depth[j], j))
        position = {0: 0} | {j: k + 1 for k, j in enumerate(order)}  # slot 0: the fixed root
        theta_index, parents, rot_place, rot_k, rot_k2, trans_place, trans_axis, revolute = ([] for _ in range(8))
        for j in order:
            name = model.names[j]
            if model.joints[j].nq != 1:
                raise URDFError(f"{spec.urdf}: joint {name!r} has {model.joints[j].nq} coordinates; only 1-dof joints")
            axis, prismatic = _joint_axis(model.joints[j])
            placement = model.jointPlacements[j]
            rot, k = placement.rotation, _skew(axis)
            theta_index.append(spec.index(name))
            parents.append(position[model.parents[j]])
            rot_place.append(rot)
            rot_k.append(np.zeros((3, 3)) if prismatic else rot @ k)
            rot_k2.append(np.zeros((3, 3)) if prismatic else rot @ k @ k)
            trans_place.append(placement.translation)
            trans_axis.append(rot @ axis if prismatic else np.zeros(3))
            revolute.append(not prismatic)
        levels = []
        for d in sorted({depth[j] for j in order}):
            members = [position[j] - 1 for j in order if depth[j] == d]
            levels.append((members[0], members[-1] + 1))
        self._levels = levels
        f64 = torch.float64
        self.register_buffer("theta_index", torch.tensor(theta_index, dtype=torch.long))
        self.register_buffer("joint_parent", torch.tensor(parents, dtype=torch.long))
        self.register_buffer("rot_place", torch.tensor(np.array(rot_place), dtype=f64))
        self.register_buffer("rot_k", torch.tensor(np.array(rot_k), dtype=f64))
        self.register_buffer("rot_k2", torch.tensor(np.array(rot_k2), dtype=f64))
        self.register_buffer("trans_place", torch.tensor(np.array(trans_place), dtype=f64))
        self.register_buffer("trans_axis", torch.tensor(np.array(trans_axis), dtype=f64))
        self.register_buffer("revolute", torch.tensor(revolute, dtype=f64))

        # Link frames: each URDF link hangs off one Pinocchio joint at a fixed placement.
        import pinocchio

        links, frame_parent, frame_rot, frame_trans = [], [], [], []
        for frame in model.frames:
            if frame.type != pinocchio.FrameType.BODY:
                continue
            links.append(frame.name)
            frame_parent.append(position[frame.parentJoint])
            frame_rot.append(frame.placement.rotation)
            frame_trans.append(frame.placement.translation)
        self.link_names = tuple(links)
        self._link_index = {name: k for k, name in enumerate(links)}
        self.register_buffer("frame_parent", torch.tensor(frame_parent, dtype=torch.long))
        self.register_buffer("frame_rot", torch.tensor(np.array(frame_rot), dtype=f64))
        self.register_buffer("frame_trans", torch.tensor(np.array(frame_trans), dtype=f64))

        # Surface points, in chunks of SURFACE_CHUNK points that share one link.
        geometry = {link: hand.urdf_info.geometry[link] for link in spec.geometry_links}
        point_links, points = sample_link_surfaces(geometry, spec.surface_points, SURFACE_CHUNK, spec.surface_seed)
        chunk_link = [self._link_index[link] for link, p in zip(point_links, points) for _ in range(len(p) // SURFACE_CHUNK)]
        self.surface_links = tuple(link for link, p in zip(point_links, points) for _ in range(len(p)))
        self.register_buffer("chunk_link", torch.tensor(chunk_link, dtype=torch.long))
        self.register_buffer(
            "chunk_points", torch.tensor(np.concatenate(points).reshape(-1, SURFACE_CHUNK, 3), dtype=f64)
        )

    @property
    def num_surface_points(self) -> int:
        return self.chunk_points.shape[0] * SURFACE_CHUNK

    # ---- input checks ---------------------------------------------------------------
    def _check_theta(self, theta) -> torch.Tensor:
        dtype = self.rot_place.dtype
        if not isinstance(theta, torch.Tensor):
            theta = torch.as_tensor(np.asarray(theta, dtype=np.float64), dtype=dtype, device=self.rot_place.device)
        if not theta.is_floating_point():
            raise InputError(f"theta must be a floating-point tensor, got dtype {theta.dtype}")
        if theta.dtype != dtype:
            raise InputError(f"theta has dtype {theta.dtype} but the kinematics of {self.hand_name!r} runs in {dtype}")
        if theta.ndim == 0 or theta.shape[-1] != self.dof:
            raise InputError(
                f"theta must have {self.dof} entries for hand {self.hand_name!r}, got shape {tuple(theta.shape)}"
            )
        if not bool(torch.isfinite(theta).all()):
            raise InputError("theta contains NaN or inf")
        return theta

    def _wrist(self, wrist, batch: torch.Size):
        if wrist is None:
            return None
        if isinstance(wrist, Grasp):
            rot, trans = quat_to_matrix(wrist.q), wrist.t
        else:
            if not isinstance(wrist, torch.Tensor) or wrist.shape[-2:] != (4, 4):
                raise InputError("wrist must be a Grasp or a (..., 4, 4) tensor")
            rot, trans = wrist[..., :3, :3], wrist[..., :3, 3]
        if rot.dtype != self.rot_place.dtype:
            raise InputError(f"wrist has dtype {rot.dtype} but the kinematics runs in {self.rot_place.dtype}")
        try:
            rot = rot.expand(batch + (3, 3)).reshape(-1, 3, 3)
            trans = trans.expand(batch + (3,)).reshape(-1, 3)
        except RuntimeError:
            raise InputError(f"wrist batch shape {tuple(rot.shape[:-2])} does not match theta's {tuple(batch)}") from None
        return rot, trans

    # ---- the kernel -----------------------------------------------------------------
    def _frames(self, theta: torch.Tensor, wrist=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Rotations (B, L, 3, 3) and translations (B, L, 3) of every link, B = flattened batch."""
        batch = theta.shape[:-1]
        q = theta.reshape(-1, self.dof)[:, self.theta_index]  # (B, J) in level order
        angle = q * self.revolute
        s, c = torch.sin(angle)[..., None, None], torch.cos(angle)[..., None, None]
        # Rodrigues on the placed axis: R_place (I + s K + (1 - c) K^2)
        rot_local = self.rot_place + s * self.rot_k + (1 - c) * self.rot_k2
        trans_local = self.trans_place + q[..., None] * self.trans_axis
        n = q.shape[0]
        root = self._wrist(wrist, batch)
        if root is None:
            eye = torch.eye(3, dtype=q.dtype, device=q.device)
            rots, transes = [eye.expand(n, 1, 3, 3)], [torch.zeros(n, 1, 3, dtype=q.dtype, device=q.device)]
        else:
            rots, transes = [root[0][:, None]], [root[1][:, None]]
        for start, stop in self._levels:
            known_rot, known_trans = torch.cat(rots, 1), torch.cat(transes, 1)
            parent = self.joint_parent[start:stop]
            p_rot, p_trans = known_rot[:, parent], known_trans[:, parent]
            rots.append(p_rot @ rot_local[:, start:stop])
            transes.append((p_rot @ trans_local[:, start:stop, :, None])[..., 0] + p_trans)
        joint_rot, joint_trans = torch.cat(rots, 1), torch.cat(transes, 1)
        parent_rot, parent_trans = joint_rot[:, self.frame_parent], joint_trans[:, self.frame_parent]
        link_rot = parent_rot @ self.frame_rot
        link_trans = (parent_rot @ self.frame_trans[..., None])[..., 0] + parent_trans
        return link_rot, link_trans

    # ---- public API -------------------------------------------------------------------
    def link_poses_tensor(self, theta, wrist=None) -> torch.Tensor:
        """(..., L, 4, 4) poses of the links in `link_names` order."""
        theta = self._check_theta(theta)
        rot, trans = self._frames(theta, wrist)
        poses = make_transform(rot, trans)
        return poses.reshape(theta.shape[:-1] + poses.shape[1:])

    def link_poses(self, theta, wrist=None) -> dict[str, torch.Tensor]:
        """{URDF link name: (..., 4, 4)} in the hand base frame, or the world given a wrist."""
        poses = self.link_poses_tensor(theta, wrist)
        return {name: poses[..., k, :, :] for k, name in enumerate(self.link_names)}

    def surface_points(self, grasp) -> torch.Tensor:
        """(..., N, 3) posed surface points: world frame for a Grasp, base frame for theta."""
        if isinstance(grasp, Grasp):
            theta, wrist = self._check_theta(grasp.theta), grasp
        else:
            theta, wrist = self._check_theta(grasp), None
        rot, trans = self._frames(theta, wrist)
        chunk_rot, chunk_trans = rot[:, self.chunk_link], trans[:, self.chunk_link]  # (B, K, 3, 3), (B, K, 3)
        points = torch.einsum("bkij,kcj->bkci", chunk_rot, self.chunk_points) + chunk_trans[:, :, None]
        return points.reshape(theta.shape[:-1] + (-1, 3))

    def forward(self, theta, wrist=None) -> torch.Tensor:
        return self.link_poses_tensor(theta, wrist)

    def fingertips(self, grasp, links: tuple[str, ...] | None = None) -> torch.Tensor:
        """(..., F, 3) positions of fingertip links (the spec's by default)."""
        links = links or self._fingertip_links
        theta, wrist = (grasp.theta, grasp) if isinstance(grasp, Grasp) else (grasp, None)
        poses = self.link_poses_tensor(theta, wrist)
        unknown = [name for name in links if name not in self._link_index]
        if unknown:
            raise InputError(f"hand {self.hand_name!r} has no link {', '.join(map(repr, unknown))}")
        index = [self._link_index[name] for name in links]
        return poses[..., index, :3, 3]
