"""HandSpec (what a hand is) and Hand (what you do with one)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from nicag._fields import check_field_names
from nicag.errors import HandSpecError, InputError, PluginError
from nicag.geometry import SURFACE_CHUNK
from nicag.urdf import MOVABLE_JOINT_TYPES, MissingGeometryError, UrdfInfo, read_urdf

DEFAULT_SURFACE_POINTS = 1536
UNIT_TOLERANCE = 1e-3  # how far from length 1 a given palm_normal may be


class ApproachError(HandSpecError, InputError):
    """A hand's approach direction is missing, not a unit vector, or points into its palm."""


@dataclass(frozen=True)
class Coupling:
    """theta[follower] = multiplier * theta[source] + offset (e.g. DIP = PIP)."""

    follower: str
    source: str
    multiplier: float = 1.0
    offset: float = 0.0


def _array(values, name: str, n: int) -> np.ndarray:
    try:
        array = np.array(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise HandSpecError(f"{name} must be {n} numbers") from None
    if array.shape != (n,):
        raise HandSpecError(f"{name} must have {n} entries (one per joint), got {array.size}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class HandSpec:
    """Everything nicag needs to know about a hand, with the URDF as the source of truth.

    `joint_names` fixes the order of theta. Limits are in radians (metres for prismatic
    joints). `couplings` are joints driven by others (J3 = J2 on the DLR/HIT Hand II):
    theta still has an entry for them and a feasible grasp satisfies them.
    """

    name: str
    urdf: Path
    joint_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    couplings: tuple[Coupling, ...] = ()
    geometry_links: tuple[str, ...] = ()
    fingertip_links: tuple[str, ...] = ()
    pregrasp: np.ndarray | None = None  # open configuration; default: zero, clipped into the limits
    closed: np.ndarray | None = None  # a closed power-grasp configuration
    effort: np.ndarray | None = None  # N m (N for prismatic)
    velocity: np.ndarray | None = None  # rad/s
    damping: np.ndarray | None = None  # N m s/rad
    surface_points: int = DEFAULT_SURFACE_POINTS
    surface_seed: int = 0
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise HandSpecError("a hand needs a non-empty name")
        set_ = lambda key, value: object.__setattr__(self, key, value)  # noqa: E731 (frozen)
        set_("urdf", Path(self.urdf))
        set_("joint_names", tuple(self.joint_names))
        n = len(self.joint_names)
        if n == 0:
            raise HandSpecError(f"hand {self.name!r} has no joints")
        repeated = sorted({j for j in self.joint_names if self.joint_names.count(j) > 1})
        if repeated:
            raise HandSpecError(f"hand {self.name!r} lists joints twice: {', '.join(repeated)}")
        for key in ("lower", "upper"):
            set_(key, _array(getattr(self, key), f"hand {self.name!r} {key}", n))
        bad = [j for j, lo, hi in zip(self.joint_names, self.lower, self.upper) if not lo <= hi]
        if bad:
            raise HandSpecError(f"hand {self.name!r}: lower limit above upper limit for {', '.join(bad)}")
        set_("couplings", tuple(c if isinstance(c, Coupling) else Coupling(*c) for c in self.couplings))
        self._check_couplings()
        lower = np.where(np.isfinite(self.lower), self.lower, 0.0)
        upper = np.where(np.isfinite(self.upper), self.upper, lower)
        defaults = {
            "pregrasp": self.couple(np.clip(0.0, lower, upper)),
            "closed": self.couple(lower + 0.7 * (upper - lower)),
            "effort": np.full(n, math.inf),
            "velocity": np.full(n, math.inf),
            "damping": np.zeros(n),
        }
        for key, default in defaults.items():
            value = getattr(self, key)
            set_(key, _array(default if value is None else value, f"hand {self.name!r} {key}", n))
        for key in ("pregrasp", "closed"):
            self._check_configuration(getattr(self, key), key)
        set_("geometry_links", tuple(self.geometry_links))
        set_("fingertip_links", tuple(self.fingertip_links))
        if int(self.surface_points) < SURFACE_CHUNK:
            raise HandSpecError(f"hand {self.name!r}: surface_points must be at least {SURFACE_CHUNK}")
        set_("metadata", dict(self.metadata))
        if self.metadata.get("palm_normal") is not None:
            self._check_palm_normal(self.metadata["palm_normal"])

    def _check_palm_normal(self, value) -> None:
        try:
            normal = np.array(value, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise ApproachError(f"hand {self.name!r}: metadata palm_normal must be 3 numbers, got {value!r}") from None
        if normal.shape != (3,) or not np.isfinite(normal).all():
            raise ApproachError(f"hand {self.name!r}: metadata palm_normal must be 3 finite numbers, got {value!r}")
        length = float(np.linalg.norm(normal))
        if abs(length - 1.0) > UNIT_TOLERANCE:
            raise ApproachError(f"hand {self.name!r}: metadata palm_normal {tuple(normal.tolist())} must be a unit "
                                f"vector (its length is {length:.4g})")

    def couple(self, theta):
        """A copy of theta (..., dof) with every coupled joint set from its source.

        A torch tensor stays a tensor (differentiably); anything else becomes float64 numpy.
        """
        out = theta.clone() if hasattr(theta, "clone") else np.array(theta, dtype=np.float64, copy=True)
        for c in self.couplings:
            i, j = self.joint_names.index(c.follower), self.joint_names.index(c.source)
            out[..., i] = c.multiplier * out[..., j] + c.offset
        return out

    def _check_couplings(self) -> None:
        followers = [c.follower for c in self.couplings]
        for c in self.couplings:
            for role in ("follower", "source"):
                joint = getattr(c, role)
                if joint not in self.joint_names:
                    raise HandSpecError(f"hand {self.name!r}: coupling {role} {joint!r} is not one of its joints")
            if c.follower == c.source or c.source in followers:
                raise HandSpecError(
                    f"hand {self.name!r}: coupling {c.follower!r} <- {c.source!r} must be driven by a free joint"
                )
        if len(set(followers)) != len(followers):
            raise HandSpecError(f"hand {self.name!r}: a joint is coupled twice")

    def _check_configuration(self, theta: np.ndarray, what: str, tol: float = 1e-9) -> None:
        out = [j for j, v, lo, hi in zip(self.joint_names, theta, self.lower, self.upper)
               if not lo - tol <= v <= hi + tol]
        if out:
            raise HandSpecError(f"hand {self.name!r}: {what} is outside the joint limits at {', '.join(out)}")
        for c in self.couplings:
            i, j = self.index(c.follower), self.index(c.source)
            if abs(theta[i] - (c.multiplier * theta[j] + c.offset)) > 1e-6:
                raise HandSpecError(f"hand {self.name!r}: {what} breaks the coupling {c.follower} <- {c.source}")

    # ---- construction -------------------------------------------------------------
    @classmethod
    def from_urdf(cls, path: str | Path, name: str | None = None, **overrides) -> "HandSpec":
        """A spec with defaults read from the URDF; any field can be overridden by keyword.

        Defaults: joints in file order (revolute and prismatic), their limits, effort,
        velocity and damping, couplings from <mimic> tags (a mimic of a mimic is followed
        to the free joint that drives both), every link with collision
        geometry (visual geometry when the URDF has no collision shapes), and as fingertips
        the leaf links that end a finger (`UrdfInfo.fingertip_links`: reached through a
        movable joint; frames fixed to the palm are not fingers). Unless either is given,
        pregrasp and closed follow the way each joint closes (`nicag.hand_closing`).
        """
        info = read_urdf(path)
        check_field_names(cls, overrides, exclude=("name", "urdf"), error=HandSpecError)
        joint_names = tuple(overrides.pop("joint_names", [j.name for j in info.movable_joints]))
        movable = {j.name: j for j in info.movable_joints}
        missing = [j for j in joint_names if j not in movable]
        if missing:
            raise HandSpecError(f"{info.path}: no movable joint named {', '.join(map(repr, missing))}")
        joints = [movable[j] for j in joint_names]
        fields: dict[str, Any] = {
            "joint_names": joint_names,
            "lower": [j.lower for j in joints],
            "upper": [j.upper for j in joints],
            "effort": [j.effort for j in joints],
            "velocity": [j.velocity for j in joints],
            "damping": [j.damping for j in joints],
            "couplings": _mimic_couplings(info, joints),
            "geometry_links": [link for link in info.links if info.geometry[link]],
            "fingertip_links": info.fingertip_links,
        }
        fields.update(overrides)
        spec = cls(name=name or info.robot_name, urdf=info.path, **fields)
        spec.check_against_urdf(info)
        if "pregrasp" not in overrides and "closed" not in overrides and spec.geometry_links:
            from dataclasses import replace

            from nicag.hand_closing import default_open_and_closed

            pregrasp, closed = default_open_and_closed(spec, {j.name: j.type for j in joints},
                                                       _fingertip_positions(spec))
            if not (np.allclose(pregrasp, spec.pregrasp) and np.allclose(closed, spec.closed)):
                spec = replace(spec, pregrasp=pregrasp, closed=closed)
        return spec

    def check_against_urdf(self, info: UrdfInfo | None = None) -> None:
        """Raise HandSpecError unless every joint and link named here is in the URDF."""
        info = info or read_urdf(self.urdf)
        movable = {j.name for j in info.joints if j.type in MOVABLE_JOINT_TYPES}
        missing = [j for j in self.joint_names if j not in movable]
        if missing:
            raise HandSpecError(f"hand {self.name!r}: {info.path} has no movable joint {', '.join(missing)}")
        unlisted = sorted(movable - set(self.joint_names))
        if unlisted:
            raise HandSpecError(f"hand {self.name!r}: URDF joints {', '.join(unlisted)} are missing from joint_names")
        for key in ("geometry_links", "fingertip_links"):
            unknown = [link for link in getattr(self, key) if link not in info.geometry]
            if unknown:
                raise HandSpecError(f"hand {self.name!r}: {key} names links not in the URDF: {', '.join(unknown)}")
        if not self.geometry_links:
            bare = [link for link in info.links if not info.geometry[link]]
            raise MissingGeometryError(
                f"{info.path}: hand {self.name!r} has no geometry to make its surface from: no <collision> or "
                f"<visual> shape on {'its links ' if len(bare) > 1 else 'link '}{', '.join(bare)}")
        bare = [link for link in self.geometry_links if not info.geometry[link]]
        if bare:
            raise HandSpecError(f"hand {self.name!r}: geometry_links without {info.geometry_source} geometry: "
                                f"{', '.join(bare)}")

    # ---- queries -------------------------------------------------------------------
    @property
    def dof(self) -> int:
        return len(self.joint_names)

    def index(self, joint: str) -> int:
        try:
            return self.joint_names.index(joint)
        except ValueError:
            raise HandSpecError(f"hand {self.name!r} has no joint {joint!r}") from None

    @property
    def free_joints(self) -> tuple[str, ...]:
        """Joints not driven by a coupling: the hand's actuated degrees of freedom."""
        followers = {c.follower for c in self.couplings}
        return tuple(j for j in self.joint_names if j not in followers)


class Hand:
    """A loaded hand: its spec plus kinematics, meshes and input checks."""

    def __init__(self, spec: HandSpec):
        if not isinstance(spec, HandSpec):
            raise HandSpecError(f"Hand needs a HandSpec, got {type(spec).__name__}")
        self.spec = spec
        spec.check_against_urdf(self.urdf_info)
        self._kinematics: dict = {}

    def __repr__(self) -> str:
        return f"Hand({self.spec.name!r}, dof={self.spec.dof}, urdf={str(self.spec.urdf)!r})"

    @cached_property
    def urdf_info(self) -> UrdfInfo:
        return read_urdf(self.spec.urdf)

    @cached_property
    def link_fingers(self) -> dict:
        """{URDF link: its finger, or None for the palm}.

        A finger is a chain of links that carries exactly one fingertip
        (`spec.fingertip_links`, else `UrdfInfo.fingertip_links`), up to the link where
        chains branch; it is named by the topmost movable joint of that chain (the link's
        name when the chain has none). The palm is never a finger of its own: links reached
        from the root through fixed joints only (`UrdfInfo.palm_links`), links that carry
        several fingertips (the palm, and a wrist or slider above it) are None; a link that
        carries none (a sensor frame) belongs to the finger of the link it hangs from.
        """
        info = self.urdf_info
        parent = {j.child: j for j in info.joints}
        palm = set(info.palm_links)
        tips = self.spec.fingertip_links or info.fingertip_links
        carried: dict[str, set] = {link: set() for link in info.links}
        for tip in tips:
            link = tip
            while True:
                carried[link].add(tip)
                if link not in parent:
                    break
                link = parent[link].parent

        def finger(link):
            while link in parent and not carried[link] and link not in palm:
                link = parent[link].parent  # a frame on a finger link (a sensor) goes with that finger
            if link in palm or len(carried[link]) != 1:
                return None
            name = link
            while link in parent and len(carried[parent[link].parent]) == 1 and parent[link].parent not in palm:
                joint = parent[link]
                if joint.type != "fixed":
                    name = joint.name
                link = joint.parent
            joint = parent.get(link)
            return joint.name if joint is not None and joint.type != "fixed" else name

        return {link: finger(link) for link in info.links}

    @cached_property
    def approach(self) -> np.ndarray:
        """(3,) unit vector in the hand base frame along which the hand moves onto an object.

        Found from the geometry: from the palm's centre (the area centroid of the links of
        no finger, with the hand closed; the base frame's origin when the palm has no
        shape) to the centroid of the closed fingertips, where a grasped object sits. A
        `palm_normal` in the metadata is used instead, after a check that it does not point
        into the palm (more than 90 degrees from that direction). ApproachError when the
        geometry gives no direction and no palm_normal is given, or the one given points
        into the palm.
        """
        spec = self.spec
        found = self._palm_to_fingers()
        given = spec.metadata.get("palm_normal")
        if given is not None:
            normal = np.asarray(given, dtype=np.float64)
            normal = normal / np.linalg.norm(normal)
            if found is not None and float(normal @ found) < 0:
                raise ApproachError(
                    f"hand {spec.name!r}: metadata palm_normal {tuple(np.round(normal, 4).tolist())} points into the "
                    f"palm (the closed fingertips lie toward {tuple(np.round(found, 3).tolist())} from it); reverse it")
            return normal
        if found is None:
            raise ApproachError(
                f"hand {spec.name!r}: its approach direction cannot be found from its geometry (the closed fingertips "
                f"are at the palm's centre); add metadata palm_normal=(x, y, z), the unit vector from the palm toward "
                f"a grasped object in the frame of link {self.urdf_info.root_link!r}")
        return found

    def _palm_to_fingers(self) -> np.ndarray | None:
        """Unit vector from the palm's centre to the closed fingertips' centroid, or None when
        they are closer than 2% of the hand's size."""
        meshes = self.link_meshes(self.spec.closed)
        fingers = self.link_fingers
        palm = [mesh for link, mesh in meshes.items() if fingers.get(link) is None]
        centre = _area_centroid(palm) if palm else np.zeros(3)
        if self.spec.fingertip_links:
            import torch

            kin = self.kinematics(dtype=torch.float64)
            with torch.no_grad():
                tips = kin.fingertips(torch.tensor(self.spec.closed)).numpy().mean(0)
        else:
            carried = [mesh for link, mesh in meshes.items() if fingers.get(link) is not None]
            if not carried:
                return None
            tips = _area_centroid(carried)
        vector = tips - centre
        size = float(np.ptp(np.concatenate([m.vertices for m in meshes.values()]), axis=0).max())
        length = float(np.linalg.norm(vector))
        return vector / length if length > 0.02 * size else None

    @cached_property
    def pinocchio_model(self):
        """The Pinocchio model of the URDF (joint order is Pinocchio's, not theta's)."""
        import pinocchio

        try:
            return pinocchio.buildModelFromUrdf(str(self.spec.urdf))
        except Exception as exc:  # pinocchio raises ValueError/RuntimeError with terse text
            from nicag.errors import URDFError

            raise URDFError(f"{self.spec.urdf}: Pinocchio could not build a model: {exc}") from None

    def kinematics(self, dtype=None, device=None):
        """A batched, differentiable forward-kinematics module (cached per dtype and device)."""
        import torch

        from nicag.kinematics import HandKinematics

        dtype = dtype or torch.get_default_dtype()
        device = torch.device(device or "cpu")
        key = (dtype, device)
        if key not in self._kinematics:
            self._kinematics[key] = HandKinematics(self).to(dtype=dtype, device=device)
        return self._kinematics[key]

    def check_theta(self, theta, name: str = "theta") -> np.ndarray:
        """Joint vector(s) as a float64 array (..., dof); raises InputError on a wrong length or NaN."""
        array = np.asarray(theta.detach().cpu() if hasattr(theta, "detach") else theta)
        if not np.issubdtype(array.dtype, np.number) or np.issubdtype(array.dtype, np.complexfloating):
            raise InputError(f"{name} must be real numbers, got dtype {array.dtype}")
        array = array.astype(np.float64)
        if array.ndim == 0 or array.shape[-1] != self.spec.dof:
            raise InputError(
                f"{name} must have {self.spec.dof} entries for hand {self.spec.name!r}, got shape {array.shape}"
            )
        if not np.isfinite(array).all():
            raise InputError(f"{name} contains NaN or inf")
        return array

    def apply_couplings(self, theta):
        """theta with every coupled joint set from its source (numpy or torch, batched)."""
        return self.spec.couple(theta)

    def within_limits(self, theta, tol: float = 1e-9) -> np.ndarray:
        """Boolean (...) array: every joint within its limits."""
        array = self.check_theta(theta)
        return ((array >= self.spec.lower - tol) & (array <= self.spec.upper + tol)).all(-1)

    def link_meshes(self, grasp=None) -> dict:
        """{link: posed trimesh.Trimesh} for every geometry link of one grasp (or theta)."""
        import torch

        from nicag.geometry import link_mesh

        grasp = self._single_grasp(grasp)
        kin = self.kinematics(dtype=torch.float64)
        with torch.no_grad():
            poses = kin.link_poses(grasp.theta, wrist=grasp)
        meshes = {}
        for link in self.spec.geometry_links:
            mesh = link_mesh(self.urdf_info.geometry[link])
            mesh.apply_transform(poses[link].numpy())
            meshes[link] = mesh
        return meshes

    def mesh(self, grasp=None):
        """The posed hand as one trimesh.Trimesh (one grasp; None = the pregrasp at the origin)."""
        import trimesh

        return trimesh.util.concatenate(list(self.link_meshes(grasp).values()))

    def _single_grasp(self, grasp):
        import torch

        from nicag.grasp import Grasp

        if grasp is None:
            grasp = self.spec.pregrasp
        if not isinstance(grasp, Grasp):
            grasp = Grasp.identity(torch.as_tensor(self.check_theta(grasp)))
        grasp = grasp.to(dtype=torch.float64)
        if grasp.batch_shape not in ((), (1,)):
            raise InputError(f"a hand mesh is made for one grasp, got a batch of shape {tuple(grasp.batch_shape)}")
        self.check_theta(grasp.theta, "grasp theta")
        return grasp[0] if grasp.batch_shape else grasp


def _fingertip_positions(spec: HandSpec):
    """theta -> (F, 3) fingertip positions of `spec`'s hand, its kinematics built on first use."""
    kinematics = []

    def positions(theta) -> np.ndarray:
        import torch

        if not kinematics:
            kinematics.append(Hand(spec).kinematics(dtype=torch.float64))
        with torch.no_grad():
            return kinematics[0].fingertips(torch.as_tensor(np.asarray(theta, dtype=np.float64))).numpy()

    return positions


def _mimic_couplings(info: UrdfInfo, joints) -> list:
    """Couplings from the <mimic> tags of `joints`, each expressed in the free joint at the
    end of its mimic chain (follower = m1 * (m2 * free + o2) + o1)."""
    by_name = {j.name: j for j in info.movable_joints}
    couplings = []
    for joint in joints:
        if not joint.mimic:
            continue
        source, multiplier, offset = joint.mimic
        seen = [joint.name]
        while by_name[source].mimic:
            if source in seen:
                raise HandSpecError(f"{info.path}: the <mimic> tags of joints {', '.join(seen)} form a cycle")
            seen.append(source)
            source, m, o = by_name[source].mimic
            multiplier, offset = multiplier * m, multiplier * o + offset
        couplings.append(Coupling(joint.name, source, multiplier, offset))
    return couplings


def _area_centroid(meshes) -> np.ndarray:
    """The centroid of the surfaces of trimeshes, weighted by area (exact for symmetric shapes)."""
    centres = np.concatenate([m.triangles_center for m in meshes])
    areas = np.concatenate([m.area_faces for m in meshes])
    return (centres * areas[:, None]).sum(0) / areas.sum()


def load_hand(name_or_spec: "str | HandSpec | Hand") -> Hand:
    """A Hand from a registered name (see `nicag plugins list`), a HandSpec, or a Hand."""
    if isinstance(name_or_spec, Hand):
        return name_or_spec
    if isinstance(name_or_spec, HandSpec):
        return Hand(name_or_spec)
    if isinstance(name_or_spec, (str, Path)) and str(name_or_spec).endswith(".urdf"):
        return Hand(HandSpec.from_urdf(name_or_spec))
    if not isinstance(name_or_spec, str):
        raise HandSpecError(f"load_hand needs a hand name, a HandSpec or a URDF path, got {type(name_or_spec).__name__}")
    from nicag import plugins

    return Hand(plugins.load(plugins.HANDS, name_or_spec))


def check_hand_plugin(spec, name: str) -> None:
    """The check of a hand plugin (what its factory made) in the registry: a HandSpec that
    agrees with its URDF; raises PluginError or the URDF's error."""
    if not isinstance(spec, HandSpec):
        raise PluginError(f"hand plugin {name!r} returned {type(spec).__name__}, not a nicag.HandSpec "
                          f"(a hand plugin is a zero-argument callable returning one)")
    spec.check_against_urdf()
