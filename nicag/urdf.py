"""Read the parts of a URDF that nicag needs, with errors that name the bad item.

Pinocchio builds the kinematic model; this reader supplies what Pinocchio does not
expose in a convenient form: the file order of joints, mimic tags, dynamics, and
the collision geometry of each link. A URDF with no collision geometry at all (many
published descriptions carry only visual shapes) gives its visual geometry instead, and
says so once in the `nicag.urdf` log.
"""

from __future__ import annotations

import logging
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nicag.errors import InputError, URDFError

log = logging.getLogger(__name__)
_told_visual: set = set()  # URDFs whose visual fallback was logged already

MOVABLE_JOINT_TYPES = ("revolute", "prismatic")
SUPPORTED_JOINT_TYPES = MOVABLE_JOINT_TYPES + ("fixed",)


class MissingGeometryError(URDFError, InputError):
    """A hand's URDF has no collision or visual geometry to make its surface from."""


@dataclass(frozen=True)
class Geometry:
    """One collision shape of a link (a visual one when the URDF has no collision shapes), in
    the link frame."""

    kind: str  # "box" | "cylinder" | "sphere" | "mesh"
    origin: np.ndarray  # (4, 4) pose of the shape in the link frame
    size: tuple[float, ...] = ()  # box: (x, y, z); cylinder: (radius, length); sphere: (radius,)
    mesh_path: Path | None = None
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class JointInfo:
    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float = -math.inf
    upper: float = math.inf
    effort: float = math.inf
    velocity: float = math.inf
    damping: float = 0.0
    friction: float = 0.0
    mimic: tuple[str, float, float] | None = None  # (source joint, multiplier, offset)


@dataclass(frozen=True)
class UrdfInfo:
    path: Path
    robot_name: str
    root_link: str
    links: tuple[str, ...]
    joints: tuple[JointInfo, ...]
    geometry: dict[str, tuple[Geometry, ...]] = field(default_factory=dict)
    geometry_source: str = "collision"  # "visual" when the URDF has no collision geometry

    @property
    def movable_joints(self) -> tuple[JointInfo, ...]:
        return tuple(j for j in self.joints if j.type in MOVABLE_JOINT_TYPES)

    def joint(self, name: str) -> JointInfo:
        for j in self.joints:
            if j.name == name:
                return j
        raise URDFError(f"{self.path}: no joint named {name!r}")

    def chain(self, link: str) -> tuple[JointInfo, ...]:
        """The joints from the root link down to `link`, root first."""
        parent = {j.child: j for j in self.joints}
        out = []
        while link in parent:
            out.append(parent[link])
            link = parent[link].parent
        return tuple(reversed(out))

    @property
    def palm_links(self) -> tuple[str, ...]:
        """Links reached from the root through fixed joints only (the root among them): the
        palm and the frames fixed to it. None of them moves with a finger."""
        return tuple(link for link in self.links
                     if all(j.type not in MOVABLE_JOINT_TYPES for j in self.chain(link)))

    @property
    def fingertip_links(self) -> tuple[str, ...]:
        """The leaf links that end a finger, in file order.

        A leaf counts when it is reached through at least one movable joint (a frame fixed
        to the palm is no finger) and no other leaf goes through all of its movable joints
        and more (a frame on a finger's inner link is no fingertip). Of leaves behind the
        same movable joints (a tip frame beside a sensor frame on the distal link) the one
        farthest from the last movable joint counts, the first in file order on a tie.
        """
        has_child = {j.parent for j in self.joints}
        movable = {}
        offset = {}
        for link in self.links:
            if link in has_child:
                continue
            chain = self.chain(link)
            moving = tuple(j.name for j in chain if j.type in MOVABLE_JOINT_TYPES)
            if not moving:
                continue
            pose = np.eye(4)
            for j in reversed(chain):
                if j.type in MOVABLE_JOINT_TYPES:
                    break
                pose = j.origin @ pose
            movable[link], offset[link] = moving, float(np.linalg.norm(pose[:3, 3]))
        inner = {link for link, joints in movable.items()
                 if any(len(other) > len(joints) and other[:len(joints)] == joints for other in movable.values())}
        best: dict[tuple, str] = {}
        for link, joints in movable.items():
            if link not in inner and (joints not in best or offset[link] > offset[best[joints]] + 1e-12):
                best[joints] = link
        chosen = set(best.values())
        return tuple(link for link in self.links if link in chosen)


def _floats(text: str | None, n: int, what: str, path: Path, default: tuple[float, ...]) -> tuple[float, ...]:
    if text is None:
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        raise URDFError(f"{path}: {what} has a value that is not a number: {text!r}") from None
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise URDFError(f"{path}: {what} needs {n} finite numbers, got {text!r}")
    return values


def _rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _origin(element: ET.Element | None, what: str, path: Path) -> np.ndarray:
    pose = np.eye(4)
    if element is None:
        return pose
    xyz = _floats(element.get("xyz"), 3, f"{what} origin xyz", path, (0.0, 0.0, 0.0))
    rpy = _floats(element.get("rpy"), 3, f"{what} origin rpy", path, (0.0, 0.0, 0.0))
    pose[:3, :3] = _rpy_matrix(*rpy)
    pose[:3, 3] = xyz
    return pose


def resolve_mesh_path(filename: str, urdf_path: Path) -> Path:
    """Find a mesh referenced by a URDF: package:// and file:// prefixes are stripped and
    the rest is looked up relative to the URDF's folder and its parents."""
    name = filename
    for prefix in ("package://", "file://"):
        if name.startswith(prefix):
            name = name[len(prefix):]
    candidate = Path(name)
    if candidate.is_absolute():
        if candidate.exists():
            return candidate
        raise URDFError(f"{urdf_path}: mesh file {filename!r} does not exist")
    base = urdf_path.parent
    parts = candidate.parts
    # package://<pkg>/meshes/x.stl: try with and without the package name
    for folder in (base, *base.parents[:2]):
        for start in range(len(parts)):
            trial = folder.joinpath(*parts[start:])
            if trial.exists():
                return trial
    raise URDFError(f"{urdf_path}: mesh file {filename!r} does not exist (looked beside the URDF)")


def _geometry(link_name: str, element: ET.Element, path: Path) -> Geometry:
    what = f"link {link_name!r} {element.tag}"
    origin = _origin(element.find("origin"), what, path)
    geom = element.find("geometry")
    if geom is None or len(geom) == 0:
        raise URDFError(f"{path}: {what} has no <geometry>")
    shape = geom[0]
    if shape.tag == "box":
        size = _floats(shape.get("size"), 3, f"{what} box size", path, ())
    elif shape.tag == "cylinder":
        size = (
            _floats(shape.get("radius"), 1, f"{what} cylinder radius", path, ())[0],
            _floats(shape.get("length"), 1, f"{what} cylinder length", path, ())[0],
        )
    elif shape.tag == "sphere":
        size = _floats(shape.get("radius"), 1, f"{what} sphere radius", path, ())
    elif shape.tag == "mesh":
        filename = shape.get("filename")
        if not filename:
            raise URDFError(f"{path}: {what} mesh has no filename")
        scale = _floats(shape.get("scale"), 3, f"{what} mesh scale", path, (1.0, 1.0, 1.0))
        return Geometry("mesh", origin, (), resolve_mesh_path(filename, path), scale)
    else:
        raise URDFError(f"{path}: {what} has unsupported geometry <{shape.tag}>")
    if any(v <= 0 for v in size):
        raise URDFError(f"{path}: {what} {shape.tag} has a non-positive size {size}")
    return Geometry(shape.tag, origin, size)


def _joint(element: ET.Element, path: Path) -> JointInfo:
    name = element.get("name")
    kind = element.get("type")
    if not name:
        raise URDFError(f"{path}: a <joint> has no name")
    if kind not in SUPPORTED_JOINT_TYPES:
        raise URDFError(
            f"{path}: joint {name!r} has type {kind!r}; nicag supports {', '.join(SUPPORTED_JOINT_TYPES)}"
        )
    parent, child = element.find("parent"), element.find("child")
    if parent is None or child is None or not parent.get("link") or not child.get("link"):
        raise URDFError(f"{path}: joint {name!r} needs <parent link=...> and <child link=...>")
    axis = np.array(_floats(element.find("axis").get("xyz") if element.find("axis") is not None else None,
                            3, f"joint {name!r} axis", path, (1.0, 0.0, 0.0)))
    fields: dict = {}
    if kind in MOVABLE_JOINT_TYPES:
        norm = float(np.linalg.norm(axis))
        if norm < 1e-9:
            raise URDFError(f"{path}: joint {name!r} has a zero axis")
        axis = axis / norm
        limit = element.find("limit")
        if limit is None or limit.get("lower") is None or limit.get("upper") is None:
            raise URDFError(f"{path}: joint {name!r} needs <limit lower=... upper=...>")
        lower = _floats(limit.get("lower"), 1, f"joint {name!r} lower limit", path, ())[0]
        upper = _floats(limit.get("upper"), 1, f"joint {name!r} upper limit", path, ())[0]
        if lower > upper:
            raise URDFError(f"{path}: joint {name!r} has lower limit {lower} above upper limit {upper}")
        fields.update(
            lower=lower,
            upper=upper,
            effort=_floats(limit.get("effort"), 1, f"joint {name!r} effort", path, (math.inf,))[0],
            velocity=_floats(limit.get("velocity"), 1, f"joint {name!r} velocity", path, (math.inf,))[0],
        )
        dynamics = element.find("dynamics")
        if dynamics is not None:
            fields["damping"] = _floats(dynamics.get("damping"), 1, f"joint {name!r} damping", path, (0.0,))[0]
            fields["friction"] = _floats(dynamics.get("friction"), 1, f"joint {name!r} friction", path, (0.0,))[0]
        mimic = element.find("mimic")
        if mimic is not None:
            source = mimic.get("joint")
            if not source:
                raise URDFError(f"{path}: joint {name!r} has a <mimic> without joint=")
            fields["mimic"] = (
                source,
                _floats(mimic.get("multiplier"), 1, f"joint {name!r} mimic multiplier", path, (1.0,))[0],
                _floats(mimic.get("offset"), 1, f"joint {name!r} mimic offset", path, (0.0,))[0],
            )
    return JointInfo(
        name=name, type=kind, parent=parent.get("link"), child=child.get("link"),
        origin=_origin(element.find("origin"), f"joint {name!r}", path), axis=axis, **fields,
    )


def read_urdf(path: str | Path) -> UrdfInfo:
    """Parse and check a URDF file; raise URDFError naming the first problem found."""
    path = Path(path)
    if not path.is_file():
        raise URDFError(f"URDF file {path} does not exist")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise URDFError(f"{path}: not valid XML ({exc})") from None
    if root.tag != "robot":
        raise URDFError(f"{path}: top element is <{root.tag}>, expected <robot>")
    links = []
    geometry: dict[str, tuple[Geometry, ...]] = {}
    for link in root.findall("link"):
        name = link.get("name")
        if not name:
            raise URDFError(f"{path}: a <link> has no name")
        if name in geometry:
            raise URDFError(f"{path}: link {name!r} is defined twice")
        links.append(name)
        geometry[name] = tuple(_geometry(name, c, path) for c in link.findall("collision"))
    if not links:
        raise URDFError(f"{path}: no <link> elements")
    source = "collision"
    if not any(geometry.values()):
        # no collision shape anywhere: the visual shapes are the best description of the surface
        visual = {link.get("name"): tuple(_geometry(link.get("name"), v, path) for v in link.findall("visual"))
                  for link in root.findall("link")}
        if any(visual.values()):
            geometry, source = visual, "visual"
            if path.resolve() not in _told_visual:
                _told_visual.add(path.resolve())
                log.warning("%s: no link has <collision> geometry; using the <visual> geometry as the hand's "
                            "surface and collision shapes", path)
    joints = tuple(_joint(j, path) for j in root.findall("joint"))
    names = [j.name for j in joints]
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if duplicated:
        raise URDFError(f"{path}: joint names used twice: {', '.join(duplicated)}")
    children = set()
    for j in joints:
        for link in (j.parent, j.child):
            if link not in geometry:
                raise URDFError(f"{path}: joint {j.name!r} refers to undefined link {link!r}")
        if j.child in children:
            raise URDFError(f"{path}: link {j.child!r} is the child of more than one joint")
        children.add(j.child)
    roots = [name for name in links if name not in children]
    if len(roots) != 1:
        raise URDFError(f"{path}: expected one root link, found {roots or 'none (a cycle)'}")
    if not any(j.type in MOVABLE_JOINT_TYPES for j in joints):
        raise URDFError(f"{path}: has no revolute joints and no prismatic joints, so it cannot be a hand")
    movable = {j.name for j in joints if j.type in MOVABLE_JOINT_TYPES}
    for j in joints:
        if j.mimic and j.mimic[0] not in movable:
            raise URDFError(f"{path}: joint {j.name!r} mimics {j.mimic[0]!r}, which is not a movable joint")
    return UrdfInfo(path.resolve(), root.get("name", path.stem), roots[0], tuple(links), joints, geometry, source)
