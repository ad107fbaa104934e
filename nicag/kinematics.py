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
from nicag.geometry import SURFACE_CHUNK, sample_link_surfaces
from nicag.grasp import Grasp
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


# a fingertip link's tip: the mean of its geometry's vertices within this of the farthest
# one from its frame (a box's tip face, not one of its corners)
TIP_BAND = 0.002


def _tip_offsets(hand) -> dict:
    """{fingertip link with geometry: (3,) float64 point in its frame}: the mean of its
    geometry's vertices within TIP_BAND of the farthest from the frame origin (the tip of
    a distal link hinged at its frame)."""
    from nicag.geometry import link_mesh

    spec, offsets = hand.spec, {}
    for link in spec.fingertip_links:
        geometry = hand.urdf_info.geometry.get(link, ()) if link in spec.geometry_links else ()
        if geometry:
            vertices = np.asarray(link_mesh(geometry).vertices)
            reach = np.linalg.norm(vertices, axis=1)
            offsets[link] = torch.tensor(vertices[reach >= reach.max() - TIP_BAND].mean(0), dtype=torch.float64)
    return offsets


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
        self._tip_offset = _tip_offsets(hand)

        # Pinocchio joints (1..njoints-1), re-ordered by depth so each level is a slice.
        pin_joints = list(range(1, model.njoints))
        depth = {0: 0}
        for j in pin_joints:
            depth[j] = depth[model.parents[j]] + 1
        order = sorted(pin_joints, key=lambda j: (depth[j], j))
        position = {0: 0} | {j: k + 1 for k, j in enumerate(order)}  # slot 0: the fixed root
        theta_index, top_place, top_k, top_k2, top_axis, revolute = ([] for _ in range(6))
        for j in order:
            name = model.names[j]
            if model.joints[j].nq != 1:
                raise URDFError(f"{spec.urdf}: joint {name!r} has {model.joints[j].nq} coordinates; only 1-dof joints")
            axis, prismatic = _joint_axis(model.joints[j])
            placement = model.jointPlacements[j]
            rot, k = placement.rotation, _skew(axis)
            zero = np.zeros((3, 3))
            # top 3x4 rows of the local transform: placement, Rodrigues terms, prismatic shift
            theta_index.append(spec.index(name))
            top_place.append(np.hstack([rot, placement.translation[:, None]]))
            top_k.append(np.hstack([zero if prismatic else rot @ k, np.zeros((3, 1))]))
            top_k2.append(np.hstack([zero if prismatic else rot @ k @ k, np.zeros((3, 1))]))
            top_axis.append(np.hstack([zero, (rot @ axis if prismatic else np.zeros(3))[:, None]]))
            revolute.append(not prismatic)
        # level slices of the level-ordered joints, and each joint's parent within the level above
        levels, level_parents = [], []
        for d in sorted({depth[j] for j in order}):
            members = [j for j in order if depth[j] == d]
            above = [j for j in order if depth[j] == d - 1]
            levels.append((position[members[0]] - 1, position[members[-1]]))
            level_parents.append([above.index(model.parents[j]) if d > 1 else 0 for j in members])
        self._levels = levels
        f64 = torch.float64
        self.register_buffer("theta_index", torch.tensor(theta_index, dtype=torch.long))
        self.register_buffer("revolute", torch.tensor(revolute, dtype=f64))
        for name, rows in (("top_place", top_place), ("top_k", top_k), ("top_k2", top_k2), ("top_axis", top_axis)):
            self.register_buffer(name, torch.tensor(np.array(rows), dtype=f64))
        for k, parent in enumerate(level_parents):
            self.register_buffer(f"_level_parent_{k}", torch.tensor(parent, dtype=torch.long))
        self.register_buffer("bottom_row", torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=f64))
        self.register_buffer("identity", torch.eye(4, dtype=f64))

        # Link frames: each URDF link hangs off one Pinocchio joint at a fixed placement.
        import pinocchio

        links, frame_parent, frame_pose = [], [], []
        for frame in model.frames:
            if frame.type != pinocchio.FrameType.BODY:
                continue
            links.append(frame.name)
            frame_parent.append(position[frame.parentJoint])
            frame_pose.append(frame.placement.homogeneous)
        self.link_names = tuple(links)
        self._link_index = {name: k for k, name in enumerate(links)}
        self.register_buffer("frame_parent", torch.tensor(frame_parent, dtype=torch.long))
        self.register_buffer("frame_pose", torch.tensor(np.array(frame_pose), dtype=f64))

        # Surface points, in chunks of SURFACE_CHUNK points that share one link.
        geometry = {link: hand.urdf_info.geometry[link] for link in spec.geometry_links}
        point_links, points = sample_link_surfaces(geometry, spec.surface_points, SURFACE_CHUNK, spec.surface_seed)
        chunk_link = [self._link_index[link] for link, p in zip(point_links, points) for _ in range(len(p) // SURFACE_CHUNK)]
        self.surface_links = tuple(link for link, p in zip(point_links, points) for _ in range(len(p)))
        self.register_buffer("chunk_link", torch.tensor(chunk_link, dtype=torch.long))
        chunk_points = np.concatenate(points).reshape(-1, SURFACE_CHUNK, 3)
        self.register_buffer("chunk_points", torch.tensor(chunk_points, dtype=f64))
        # homogeneous copy (x, y, z, 1), so one product applies rotation and translation
        homogeneous = np.concatenate([chunk_points, np.ones(chunk_points.shape[:2] + (1,))], axis=-1)
        self.register_buffer("chunk_points_h", torch.tensor(homogeneous, dtype=f64))

    @property
    def _level_parents(self) -> list[torch.Tensor]:
        return [getattr(self, f"_level_parent_{k}") for k in range(len(self._levels))]

    @property
    def dtype(self) -> torch.dtype:
        return self.top_place.dtype

    @property
    def num_surface_points(self) -> int:
        return self.chunk_points.shape[0] * SURFACE_CHUNK

    # ---- input checks ---------------------------------------------------------------
    def _check_theta(self, theta) -> torch.Tensor:
        dtype = self.top_place.dtype
        if not isinstance(theta, torch.Tensor):
            theta = torch.as_tensor(np.asarray(theta, dtype=np.float64), dtype=dtype, device=self.top_place.device)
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
        """The wrist as (B, 4, 4), or None."""
        if wrist is None:
            return None
        if isinstance(wrist, Grasp):
            pose = make_transform(quat_to_matrix(wrist.q), wrist.t)
        elif isinstance(wrist, torch.Tensor) and wrist.shape[-2:] == (4, 4):
            pose = wrist
        else:
            raise InputError("wrist must be a Grasp or a (..., 4, 4) tensor")
        if pose.dtype != self.top_place.dtype:
            raise InputError(f"wrist has dtype {pose.dtype} but the kinematics runs in {self.top_place.dtype}")
        try:
            return pose.expand(batch + (4, 4)).reshape(-1, 4, 4)
        except RuntimeError:
            raise InputError(f"wrist batch shape {tuple(pose.shape[:-2])} does not match theta's {tuple(batch)}") from None

    # ---- the kernel -----------------------------------------------------------------
    def _frames(self, theta: torch.Tensor, wrist=None) -> torch.Tensor:
        """(B, L, 4, 4) poses of every link, B = the flattened batch."""
        batch = theta.shape[:-1]
        q = theta.reshape(-1, self.dof).index_select(1, self.theta_index)  # (B, J) in level order
        angle = q * self.revolute
        s, c = torch.sin(angle)[..., None, None], torch.cos(angle)[..., None, None]
        # Rodrigues on the placed axis, R_place (I + s K + (1 - c) K^2), as the top rows of
        # a homogeneous transform whose last column is the (prismatic-shifted) placement
        top = self.top_place + s * self.top_k + (1 - c) * self.top_k2 + q[..., None, None] * self.top_axis
        n = q.shape[0]
        local = torch.cat([top, self.bottom_row.expand(n, top.shape[1], 1, 4)], dim=-2)  # (B, J, 4, 4)
        root = self._wrist(wrist, batch)
        levels = []
        previous = None if root is None else root[:, None]
        for (start, stop), parent in zip(self._levels, self._level_parents):
            if previous is None:  # children of a fixed, unmoved root
                current = local[:, start:stop]
            else:
                current = previous.index_select(1, parent) @ local[:, start:stop]
            levels.append(current)
            previous = current
        root_pose = self.identity.expand(n, 1, 4, 4) if root is None else root[:, None]
        joints = torch.cat([root_pose] + levels, dim=1)  # slot 0: the root
        return joints.index_select(1, self.frame_parent) @ self.frame_pose

    # ---- public API -------------------------------------------------------------------
    def link_poses_tensor(self, theta, wrist=None) -> torch.Tensor:
        """(..., L, 4, 4) poses of the links in `link_names` order."""
        theta = self._check_theta(theta)
        poses = self._frames(theta, wrist)
        return poses.reshape(theta.shape[:-1] + poses.shape[1:])

    def link_poses(self, theta, wrist=None) -> dict[str, torch.Tensor]:
        """{URDF link name: (..., 4, 4)} in the hand base frame, or the world given a wrist."""
        poses = self.link_poses_tensor(theta, wrist)
        return {name: poses[..., k, :, :] for k, name in enumerate(self.link_names)}

    def surface_points(self, grasp) -> torch.Tensor:
        """(..., N, 3) posed surface points: world frame for a Grasp, base frame for theta."""
        return self.link_poses_and_surface_points(grasp)[1]

    def link_poses_and_surface_points(self, grasp) -> tuple[torch.Tensor, torch.Tensor]:
        """Both at once, from one kinematics pass: (..., L, 4, 4) and (..., N, 3)."""
        if isinstance(grasp, Grasp):
            theta, wrist = self._check_theta(grasp.theta), grasp
        else:
            theta, wrist = self._check_theta(grasp), None
        batch = theta.shape[:-1]
        poses = self._frames(theta, wrist)
        points = self._pose_points(poses)
        return poses.reshape(batch + poses.shape[1:]), points.reshape(batch + points.shape[1:])

    def _pose_points(self, poses: torch.Tensor) -> torch.Tensor:
        """(B, N, 3) points from link poses (B, L, 4, 4).

        One batched product per chunk over the whole batch: the homogeneous chunk points
        (K, C, 4) times (K, 4, B*3), the chunk's [R | t] for every configuration laid side
        by side. The result is a strided view, not a copy.
        """
        n = poses.shape[0]
        chunk_rt = poses[:, :, :3].index_select(1, self.chunk_link)  # (B, K, 3, 4)
        columns = chunk_rt.permute(1, 3, 0, 2).reshape(len(self.chunk_link), 4, n * 3)
        points = torch.bmm(self.chunk_points_h, columns)  # (K, C, B*3)
        k, c = points.shape[:2]
        return points.view(k, c, n, 3).permute(2, 0, 1, 3).reshape(n, k * c, 3)

    def forward(self, theta, wrist=None) -> torch.Tensor:
        return self.link_poses_tensor(theta, wrist)

    def fingertips(self, grasp, links: tuple[str, ...] | None = None) -> torch.Tensor:
        """(..., F, 3) positions of fingertip links (the spec's by default): a link's frame
        origin, or, for a fingertip link that carries geometry (a distal phalanx or a jaw
        whose frame sits at its joint), the middle of that geometry's far end (`_tip_offsets`)."""
        links = links or self._fingertip_links
        theta, wrist = (grasp.theta, grasp) if isinstance(grasp, Grasp) else (grasp, None)
        poses = self.link_poses_tensor(theta, wrist)
        unknown = [name for name in links if name not in self._link_index]
        if unknown:
            raise InputError(f"hand {self.hand_name!r} has no link {', '.join(map(repr, unknown))}")
        index = [self._link_index[name] for name in links]
        chosen = poses[..., index, :, :]
        offset = torch.stack([self._tip_offset.get(name, torch.zeros(3, dtype=torch.float64)) for name in links])
        offset = offset.to(dtype=chosen.dtype, device=chosen.device)
        return (chosen[..., :3, :3] @ offset[:, :, None]).squeeze(-1) + chosen[..., :3, 3]
