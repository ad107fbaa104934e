"""Write ``dlr_hit2.urdf`` from the published DLR/HIT Hand II numbers.

The URDF is committed; this script is how it was made, and the test suite
checks that the two still agree. Run ``python hands/dlr_hit2/generate_urdf.py``
after changing a number here. Sources of each number: README.md beside this file.
"""

from __future__ import annotations

import math
from pathlib import Path

FINGERS = ("thumb", "index", "middle", "ring", "little")

# Finger base placements in the palm frame: metres and fixed-axis roll, pitch, yaw.
BASES = {
    "thumb": ((0.06218, 0.04437, 0.07873), (0.225810, -1.083656, 0.411355)),
    "index": ((-0.00253, 0.03680, 0.10778), (3.054326, -1.570796, 0.0)),
    "middle": ((-0.00370, 0.01000, 0.11778), (-3.141593, -1.570796, 0.0)),
    "ring": ((0.00000, -0.01680, 0.11258), (-3.054326, -1.570796, 0.0)),
    "little": ((0.00097, -0.04340, 0.09358), (-2.967060, -1.570796, 0.0)),
}

PROXIMAL_LENGTH = 0.055
MIDDLE_LENGTH = 0.025
DISTAL_TIP = 0.026  # fingertip pad centre along the distal link's +y
DISTAL_REACH = 0.0266  # outer end of the distal shell

DEG = math.pi / 180.0
# Software limits (the controller's); J3 follows J2 through the 1:1 coupling.
LIMITS = {
    "j0": (-15 * DEG, 15 * DEG),
    "j1": (5 * DEG, 85 * DEG),
    "j2": (5 * DEG, 65 * DEG),
    "j3": (5 * DEG, 65 * DEG),
}
EFFORT = {"j0": 15.0, "j1": 1.15, "j2": 0.6, "j3": 0.35}
VELOCITY = 3.0  # rad/s; not published, a conservative value for simulation
DAMPING = 0.5

# Primitive geometry, sized to the published lengths (radii are approximate).
KNUCKLE_RADIUS = 0.011
PROXIMAL_RADIUS = 0.010
MIDDLE_RADIUS = 0.0095
DISTAL_RADIUS = 0.009

# Masses are not published per link; chosen so the hand weighs about as the real one.
MASSES = {"base": 0.05, "proximal": 0.08, "middle": 0.04, "distal": 0.03}
PALM_MASS = 1.1485
PALM_COM = (0.0112, 0.0, 0.0566)

# Palm shell as two boxes (min corner, max corner) inside the published outer extent
# x -38..87, y -62..65, z -12..132 mm: the palm body and the thumb's mounting.
PALM_BOXES = (
    ((-0.030, -0.055, -0.012), (0.025, 0.048, 0.100)),
    ((0.020, 0.028, 0.055), (0.070, 0.062, 0.090)),
)
GRASP_FRAME = ((0.020, 0.0, 0.060), (-0.15, -1.3, 0.0))


def _fmt(values) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _cylinder_inertia(mass: float, radius: float, length: float) -> tuple[float, float, float]:
    """Principal moments of a solid cylinder whose axis is its local z."""
    side = mass * (3 * radius**2 + length**2) / 12.0
    return side, side, 0.5 * mass * radius**2


def _inertial(mass: float, xyz, diag) -> str:
    ixx, iyy, izz = diag
    return (
        f'    <inertial>\n      <origin xyz="{_fmt(xyz)}" rpy="0 0 0"/>\n'
        f'      <mass value="{mass:.6g}"/>\n'
        f'      <inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/>\n'
        "    </inertial>\n"
    )


def _geometry(kind: str, xyz, rpy, shape: str) -> str:
    return (
        f"    <{kind}>\n      <origin xyz=\"{_fmt(xyz)}\" rpy=\"{_fmt(rpy)}\"/>\n"
        f"      <geometry>{shape}</geometry>\n    </{kind}>\n"
    )


def _visual_and_collision(xyz, rpy, shape: str) -> str:
    return _geometry("visual", xyz, rpy, shape) + _geometry("collision", xyz, rpy, shape)


def _link(name: str, body: str = "") -> str:
    return f'  <link name="{name}">\n{body}  </link>\n'


def _joint(name, kind, parent, child, xyz, rpy, limit=None, mimic=None) -> str:
    text = (
        f'  <joint name="{name}" type="{kind}">\n'
        f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
        f'    <origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>\n'
    )
    if kind == "revolute":
        lower, upper, effort = limit
        text += (
            '    <axis xyz="0 0 1"/>\n'
            f'    <limit lower="{lower:.9g}" upper="{upper:.9g}" effort="{effort:.6g}" velocity="{VELOCITY:.6g}"/>\n'
            f'    <dynamics damping="{DAMPING:.6g}" friction="0"/>\n'
        )
    if mimic:
        text += f'    <mimic joint="{mimic}" multiplier="1" offset="0"/>\n'
    return text + "  </joint>\n"


def _palm() -> str:
    body = ""
    volumes = []
    for lo, hi in PALM_BOXES:
        size = [h - l for l, h in zip(lo, hi)]
        centre = [(l + h) / 2 for l, h in zip(lo, hi)]
        body += _visual_and_collision(centre, (0, 0, 0), f'<box size="{_fmt(size)}"/>')
        volumes.append(size)
    sx, sy, sz = volumes[0]
    diag = (PALM_MASS * (sy**2 + sz**2) / 12, PALM_MASS * (sx**2 + sz**2) / 12, PALM_MASS * (sx**2 + sy**2) / 12)
    return _link("palm", _inertial(PALM_MASS, PALM_COM, diag) + body)


def _phalanx_along_x(name: str, mass: float, radius: float, length: float) -> str:
    """A link whose body is a cylinder from its origin along +x (turned from z onto x)."""
    side, _, axial = _cylinder_inertia(mass, radius, length)
    return _link(
        name,
        _inertial(mass, (length / 2, 0, 0), (axial, side, side))
        + _visual_and_collision(
            (length / 2, 0, 0), (0, math.pi / 2, 0), f'<cylinder radius="{radius:.6g}" length="{length:.6g}"/>'
        ),
    )


def _finger(finger: str) -> str:
    xyz, rpy = BASES[finger]
    half_pi = math.pi / 2
    text = ""
    # J0 child: the knuckle, a sphere at the joint origin.
    m = MASSES["base"]
    i = 0.4 * m * KNUCKLE_RADIUS**2
    text += _link(
        f"{finger}_base",
        _inertial(m, (0, 0, 0), (i, i, i))
        + _visual_and_collision((0, 0, 0), (0, 0, 0), f'<sphere radius="{KNUCKLE_RADIUS:.6g}"/>'),
    )
    # J1 and J2 children: proximal and middle phalanges along local +x
    text += _phalanx_along_x(f"{finger}_proximal", MASSES["proximal"], PROXIMAL_RADIUS, PROXIMAL_LENGTH)
    text += _phalanx_along_x(f"{finger}_middle", MASSES["middle"], MIDDLE_RADIUS, MIDDLE_LENGTH)
    # J3 child: distal phalanx along local +y, a cylinder capped by a sphere (the pad).
    m = MASSES["distal"]
    shaft = DISTAL_REACH - DISTAL_RADIUS
    side, _, axial = _cylinder_inertia(m, DISTAL_RADIUS, DISTAL_REACH)
    text += _link(
        f"{finger}_distal",
        _inertial(m, (0, shaft / 2, 0), (side, axial, side))
        + _visual_and_collision(
            (0, shaft / 2, 0), (half_pi, 0, 0), f'<cylinder radius="{DISTAL_RADIUS:.6g}" length="{shaft:.6g}"/>'
        )
        + _visual_and_collision((0, shaft, 0), (0, 0, 0), f'<sphere radius="{DISTAL_RADIUS:.6g}"/>'),
    )
    text += _link(f"{finger}_tip")
    text += _joint(f"{finger}_j0", "revolute", "palm", f"{finger}_base", xyz, rpy, (*LIMITS["j0"], EFFORT["j0"]))
    text += _joint(
        f"{finger}_j1", "revolute", f"{finger}_base", f"{finger}_proximal", (0, 0, 0), (half_pi, 0, 0),
        (*LIMITS["j1"], EFFORT["j1"]),
    )
    text += _joint(
        f"{finger}_j2", "revolute", f"{finger}_proximal", f"{finger}_middle", (PROXIMAL_LENGTH, 0, 0), (0, 0, 0),
        (*LIMITS["j2"], EFFORT["j2"]),
    )
    text += _joint(
        f"{finger}_j3", "revolute", f"{finger}_middle", f"{finger}_distal", (MIDDLE_LENGTH, 0, 0), (0, 0, -half_pi),
        (*LIMITS["j3"], EFFORT["j3"]), mimic=f"{finger}_j2",
    )
    text += _joint(f"{finger}_tip_joint", "fixed", f"{finger}_distal", f"{finger}_tip", (0, DISTAL_TIP, 0), (0, 0, 0))
    return text


def build_urdf() -> str:
    parts = [
        '<?xml version="1.0"?>\n',
        "<!-- DLR/HIT Hand II, authored for nicag from published dimensions.\n"
        "     Generated by generate_urdf.py; edit that script, not this file. -->\n",
        '<robot name="dlr_hit2">\n',
        _palm(),
        _link("grasp_frame"),
        _joint("grasp_frame_joint", "fixed", "palm", "grasp_frame", *GRASP_FRAME),
    ]
    parts += [_finger(f) for f in FINGERS]
    parts.append("</robot>\n")
    return "".join(parts)


URDF_PATH = Path(__file__).with_name("dlr_hit2.urdf")

if __name__ == "__main__":
    URDF_PATH.write_text(build_urdf())
    print(f"wrote {URDF_PATH}")
