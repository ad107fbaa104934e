"""Penetration, distance and contact of many grasps of one hand on one object."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nicag.contact._solids import count_inside_union, solid
from nicag.contact.surface import _check_pitch, surface_of
from nicag.errors import InputError

DEFAULT_CONTACT_TOLERANCE = 0.002  # metres


@dataclass(frozen=True)
class Contacts:
    """Per grasp and link: signed distance to the object and whether the link penetrates it.

    distance (..., L) metres: the FCL distance when the link is clear of the object,
    minus the link's penetration depth when some of its surface points are inside, and 0
    when FCL finds the link intersecting the surface with none of its points inside.
    """

    links: tuple[str, ...]
    distance: np.ndarray
    penetrating: np.ndarray
    tolerance: float

    @property
    def touching(self) -> np.ndarray:
        """(..., L) bool: the link is within `tolerance` of the object, or penetrates it."""
        return (self.distance <= self.tolerance) | self.penetrating

    @property
    def min_distance(self) -> np.ndarray:
        """(...,) signed distance of the closest link."""
        return self.distance.min(axis=-1)

    def touching_links(self, index=()) -> tuple[str, ...]:
        """Names of the links touching the object in grasp `index` of the batch (omit it
        for a single grasp)."""
        return tuple(name for name, hit in zip(self.links, self.touching[index]) if hit)


def _fcl_bvh(mesh):
    import fcl

    model = fcl.BVHModel()
    model.beginModel(len(mesh.vertices), len(mesh.faces))
    model.addSubModel(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32))
    model.endModel()
    return model


def _fcl_shape(geometry):
    """(FCL geometry, its pose in the link frame) of one URDF collision shape."""
    import fcl

    from nicag.geometry import geometry_mesh

    if geometry.kind == "box":
        return fcl.Box(*geometry.size), geometry.origin
    if geometry.kind == "cylinder":
        return fcl.Cylinder(*geometry.size), geometry.origin
    if geometry.kind == "sphere":
        return fcl.Sphere(geometry.size[0]), geometry.origin
    return _fcl_bvh(geometry_mesh(geometry)), np.eye(4)  # geometry_mesh applies the origin


class ContactEvaluator:
    """Penetration depth and volume, distances and contacts of grasps on one object.

    Everything that depends only on the object (its exact inside test, its voxel centres,
    its FCL BVH) and on the hand (its closed parts, FCL shapes, surface points) is built
    once here; each call then takes a batch of grasps (`nicag.Grasp`, batch shape (...)).

    hand: a Hand, HandSpec or registered name. object_mesh: a closed trimesh.Trimesh or an
    object with a `.mesh`. pitch: voxel size (m) of penetration_volume. voxels: "inside"
    (lattice points inside the object) or "trimesh" (`mesh.voxelized(pitch).fill()`).

    The depth uses the hand's fixed surface points (`HandKinematics.surface_points`); the
    volume uses the link meshes of `Hand.link_meshes`, each part tested on its own, so a
    voxel inside two overlapping parts counts once.
    """

    def __init__(self, hand, object_mesh, pitch: float = 0.005, voxels: str = "inside"):
        import torch
        from scipy.spatial import cKDTree

        import nicag
        from nicag.geometry import geometry_mesh

        self.hand = nicag.load_hand(hand)
        self.surface = surface_of(object_mesh, "object mesh")
        self.pitch = _check_pitch(pitch)
        self.voxel_centres = self.surface.voxel_centres(self.pitch, voxels)
        self._voxel_tree = cKDTree(self.voxel_centres) if len(self.voxel_centres) else None
        self._kin = self.hand.kinematics(dtype=torch.float64)
        self.links = tuple(self.hand.spec.geometry_links)
        self._link_frame = [self._kin.link_names.index(link) for link in self.links]
        position = {link: k for k, link in enumerate(self.links)}
        self._point_link = np.array([position[link] for link in self._kin.surface_links], dtype=np.intp)
        self._solids, self._solid_link, self._shapes = [], [], []
        for k, link in enumerate(self.links):
            for geometry in self.hand.urdf_info.geometry[link]:
                self._solids.append(solid(geometry_mesh(geometry), f"{link} {geometry.kind}"))
                self._solid_link.append(k)
                self._shapes.append((k, *_fcl_shape(geometry)))
        self._solid_link = np.array(self._solid_link, dtype=np.intp)
        self._object_bvh = _fcl_bvh(self.surface.mesh)

    def __repr__(self) -> str:
        return f"ContactEvaluator({self.hand.spec.name!r}, {self.surface.name}, pitch={self.pitch})"

    # ---- inputs and poses --------------------------------------------------------------
    def _grasps(self, grasps):
        import torch

        from nicag.grasp import Grasp

        if not isinstance(grasps, Grasp):
            raise InputError(f"grasps must be a nicag.Grasp, got {type(grasps).__name__}")
        if grasps.dof != self.hand.spec.dof:
            spec = self.hand.spec
            raise InputError(f"grasps have {grasps.dof} joint angles but hand {spec.name!r} has {spec.dof}")
        if not all(bool(torch.isfinite(x).all()) for x in (grasps.t, grasps.q, grasps.theta)):
            raise InputError("grasps contain NaN or inf")
        batch = tuple(grasps.batch_shape)
        flat = grasps.to(dtype=torch.float64)
        flat = Grasp(flat.t.reshape(-1, 3), flat.q.reshape(-1, 4), flat.theta.reshape(-1, grasps.dof))
        return flat, batch

    def _link_poses(self, grasps) -> np.ndarray:
        """(B, L, 4, 4) world poses of the geometry links."""
        import torch

        with torch.no_grad():
            poses = self._kin.link_poses_tensor(grasps.theta, wrist=grasps)
        return poses[:, self._link_frame].numpy()

    def _surface_points(self, grasps) -> np.ndarray:
        import torch

        with torch.no_grad():
            return self._kin.surface_points(grasps).numpy()

    # ---- metrics -------------------------------------------------------------------------
    def penetration_depth(self, grasps) -> np.ndarray:
        """(...,) metres: per grasp, the deepest of the hand's surface points inside the object."""
        flat, batch = self._grasps(grasps)
        points = self._surface_points(flat)
        groups = np.repeat(np.arange(len(points)), points.shape[1])
        return self.surface.max_depth(points.reshape(-1, 3), groups, len(points)).reshape(batch)

    def link_penetration_depth(self, grasps) -> np.ndarray:
        """(..., L) metres: per grasp and link (order `links`), its deepest surface point."""
        flat, batch = self._grasps(grasps)
        return self._link_depths(flat).reshape(batch + (len(self.links),))

    def _link_depths(self, flat) -> np.ndarray:
        points = self._surface_points(flat)
        n_links = len(self.links)
        groups = (np.arange(len(points))[:, None] * n_links + self._point_link[None]).ravel()
        depth = self.surface.max_depth(points.reshape(-1, 3), groups, len(points) * n_links)
        return depth.reshape(len(points), n_links)

    def penetration_volume(self, grasps) -> np.ndarray:
        """(...,) cubic metres: object voxel centres inside any part of the hand, times pitch^3."""
        flat, batch = self._grasps(grasps)
        if self._voxel_tree is None:
            return np.zeros(batch)
        poses = self._link_poses(flat)[:, self._solid_link]  # parts are meshed in their link frame
        rotations, translations = poses[..., :3, :3], poses[..., :3, 3]
        counts = count_inside_union(self.voxel_centres, self._voxel_tree, self._solids, rotations, translations)
        return (counts * self.pitch**3).reshape(batch)

    # ---- FCL distances and contacts ----------------------------------------------------
    def _signed_distances(self, flat) -> tuple[np.ndarray, np.ndarray]:
        import fcl

        depth = self._link_depths(flat)
        poses = self._link_poses(flat)
        n, n_links = depth.shape
        clearance = np.full((n, n_links), np.inf)
        colliding = np.zeros((n, n_links), dtype=bool)
        target = fcl.CollisionObject(self._object_bvh, fcl.Transform())
        bodies = [(k, local, fcl.CollisionObject(shape, fcl.Transform())) for k, shape, local in self._shapes]
        collide_request, distance_request = fcl.CollisionRequest(), fcl.DistanceRequest()
        for b in range(n):
            for k, local, body in bodies:
                if colliding[b, k]:
                    continue
                pose = poses[b, k] @ local
                body.setTransform(fcl.Transform(pose[:3, :3], pose[:3, 3]))
                if fcl.collide(body, target, collide_request, fcl.CollisionResult()):
                    colliding[b, k], clearance[b, k] = True, 0.0
                else:
                    gap = fcl.distance(body, target, distance_request, fcl.DistanceResult())
                    clearance[b, k] = min(clearance[b, k], gap)
        # A link wholly inside the object meets no triangle: its inside points say it penetrates.
        signed = np.where(depth > 0, -depth, clearance)
        return signed, colliding | (depth > 0)

    def distance(self, grasps) -> np.ndarray:
        """(..., L) metres: signed distance of each link (order `links`) to the object; see Contacts."""
        flat, batch = self._grasps(grasps)
        return self._signed_distances(flat)[0].reshape(batch + (len(self.links),))

    def contacts(self, grasps, tolerance: float = DEFAULT_CONTACT_TOLERANCE) -> Contacts:
        """Contacts: per grasp and link, signed distance, touching (within `tolerance` m) and penetrating."""
        tolerance = float(tolerance)
        if not np.isfinite(tolerance) or tolerance < 0:
            raise InputError(f"contact tolerance must be a non-negative number of metres, got {tolerance!r}")
        flat, batch = self._grasps(grasps)
        signed, penetrating = self._signed_distances(flat)
        shape = batch + (len(self.links),)
        return Contacts(self.links, signed.reshape(shape), penetrating.reshape(shape), tolerance)

