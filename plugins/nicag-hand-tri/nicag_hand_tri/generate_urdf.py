"""Write ``tri_hand.urdf``: a three-fingered hand of 9 revolute joints, designed for nicag.

The URDF is committed as package data; this script is how it was made, and the tests
check that the two still agree. Run ``python generate_urdf.py`` here after changing a
number. README.md (one folder up) explains the design and where each number comes from.

Frames (metres): the palm is the root link; its back lies on z = 0 and its face, the
side that touches the object, on z = PALM_THICKNESS; the palm normal (the approach
direction) is +z. With all joints at zero every finger points straight out along +z.
Two fingers stand side by side at +y, the thumb opposes them at -y, midway between them
in x, so that closing interleaves the three instead of running them into each other.
"""

from __future__ import annotations

import math
from pathlib import Path

DEG = math.pi / 180.0

# palm: a box, 88 mm wide (x) by 90 mm long (y) by 30 mm thick, its back on z = 0
PALM_SIZE = (0.088, 0.090, 0.030)
PALM_THICKNESS = PALM_SIZE[2]
PALM_MASS = 0.40
KNUCKLE_HEIGHT = 0.008  # the flexion (MCP) axes lie this far above the palm's face

# finger bases (x, y) on the palm face and the direction positive flexion curls them:
# +1 about +x (the tip moves toward -y), -1 about -x (toward +y)
FINGERS = ("thumb", "index", "middle")
BASES = {
    "thumb": ((0.0, -0.035), -1),
    "index": ((0.025, 0.035), +1),
    "middle": ((-0.025, 0.035), +1),
}

# phalanges, MCP to tip: lengths and radii (20 mm wide fingers tapering to 16 mm)
PROXIMAL_LENGTH, PROXIMAL_RADIUS = 0.045, 0.010
MIDDLE_LENGTH, MIDDLE_RADIUS = 0.028, 0.009
DISTAL_LENGTH, DISTAL_RADIUS = 0.024, 0.008  # to the end of the rounded tip
KNUCKLE_RADIUS = 0.011

# joint limits, the same on every finger: the MCP extends backwards as far as it flexes, to
# open the hand wide; at every upper limit the closed fingers interleave and their pads
# stop 3 mm above the palm, so closing all the way touches nothing
LIMITS = {
    "mcp": (-40 * DEG, 40 * DEG),
    "pip": (0 * DEG, 90 * DEG),
    "dip": (0 * DEG, 80 * DEG),
}
EFFORT = {"mcp": 2.0, "pip": 1.2, "dip": 0.6}  # N m
VELOCITY = 3.0  # rad/s
DAMPING = 0.5  # N m s / rad
MASSES = {"proximal": 0.060, "middle": 0.035, "distal": 0.025}

# the palm point: the centre of the palm's face
GRASP_FRAME = ((0.0, 0.0, PALM_THICKNESS), (0.0, 0.0, 0.0))


def _fmt(values) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _inertial(mass: float, xyz, diag) -> str:
    ixx, iyy, izz = diag
    return (
        f'    <inertial>\n      <origin xyz="{_fmt(xyz)}" rpy="0 0 0"/>\n'
        f'      <mass value="{mass:.6g}"/>\n'
        f'      <inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/>\n'
        "    </inertial>\n"
    )


def _shape(xyz, shape: str) -> str:
    text = ""
    for kind in ("visual", "collision"):
        text += (f'    <{kind}>\n      <origin xyz="{_fmt(xyz)}" rpy="0 0 0"/>\n'
                 f"      <geometry>{shape}</geometry>\n    </{kind}>\n")
    return text


def _link(name: str, body: str = "") -> str:
    return f'  <link name="{name}">\n{body}  </link>\n'


def _joint(name, kind, parent, child, xyz, rpy=(0, 0, 0), axis=None, limit=None) -> str:
    text = (
        f'  <joint name="{name}" type="{kind}">\n'
        f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
        f'    <origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>\n'
    )
    if kind == "revolute":
        lower, upper, effort = limit
        text += (
            f'    <axis xyz="{_fmt(axis)}"/>\n'
            f'    <limit lower="{lower:.9g}" upper="{upper:.9g}" effort="{effort:.6g}" velocity="{VELOCITY:.6g}"/>\n'
            f'    <dynamics damping="{DAMPING:.6g}" friction="0"/>\n'
        )
    return text + "  </joint>\n"


def _phalanx(name: str, mass: float, radius: float, length: float, knuckle: float = 0.0, rounded: bool = False) -> str:
    """A link along its local +z from its joint: a cylinder of `length` (a sphere-capped
    one when `rounded`, `length` then reaching the end of the cap), and a knuckle sphere
    at the joint when `knuckle` > 0."""
    side = mass * (3 * radius**2 + length**2) / 12.0
    axial = 0.5 * mass * radius**2
    body = _inertial(mass, (0, 0, length / 2), (side, side, axial))
    if knuckle:
        body += _shape((0, 0, 0), f'<sphere radius="{knuckle:.6g}"/>')
    shaft = length - radius if rounded else length
    body += _shape((0, 0, shaft / 2), f'<cylinder radius="{radius:.6g}" length="{shaft:.6g}"/>')
    if rounded:
        body += _shape((0, 0, shaft), f'<sphere radius="{radius:.6g}"/>')
    return _link(name, body)


def _palm() -> str:
    sx, sy, sz = PALM_SIZE
    diag = (PALM_MASS * (sy**2 + sz**2) / 12, PALM_MASS * (sx**2 + sz**2) / 12, PALM_MASS * (sx**2 + sy**2) / 12)
    body = _inertial(PALM_MASS, (0, 0, sz / 2), diag) + _shape((0, 0, sz / 2), f'<box size="{_fmt(PALM_SIZE)}"/>')
    return _link("palm", body)


def _finger(finger: str) -> str:
    (x, y), sign = BASES[finger]
    axis = (float(sign), 0.0, 0.0)
    text = _phalanx(f"{finger}_proximal", MASSES["proximal"], PROXIMAL_RADIUS, PROXIMAL_LENGTH, knuckle=KNUCKLE_RADIUS)
    text += _phalanx(f"{finger}_middle", MASSES["middle"], MIDDLE_RADIUS, MIDDLE_LENGTH)
    text += _phalanx(f"{finger}_distal", MASSES["distal"], DISTAL_RADIUS, DISTAL_LENGTH, rounded=True)
    text += _link(f"{finger}_tip")
    text += _joint(f"{finger}_mcp", "revolute", "palm", f"{finger}_proximal", (x, y, PALM_THICKNESS + KNUCKLE_HEIGHT),
                   axis=axis, limit=(*LIMITS["mcp"], EFFORT["mcp"]))
    text += _joint(f"{finger}_pip", "revolute", f"{finger}_proximal", f"{finger}_middle", (0, 0, PROXIMAL_LENGTH),
                   axis=axis, limit=(*LIMITS["pip"], EFFORT["pip"]))
    text += _joint(f"{finger}_dip", "revolute", f"{finger}_middle", f"{finger}_distal", (0, 0, MIDDLE_LENGTH),
                   axis=axis, limit=(*LIMITS["dip"], EFFORT["dip"]))
    # the fingertip frame: the centre of the rounded pad
    text += _joint(f"{finger}_tip_joint", "fixed", f"{finger}_distal", f"{finger}_tip",
                   (0, 0, DISTAL_LENGTH - DISTAL_RADIUS))
    return text


def build_urdf() -> str:
    parts = [
        '<?xml version="1.0"?>\n',
        "<!-- tri_hand: a three-fingered hand of 9 revolute joints, designed for nicag.\n"
        "     Generated by generate_urdf.py; edit that script, not this file. -->\n",
        '<robot name="tri_hand">\n',
        _palm(),
        _link("grasp_frame"),
        _joint("grasp_frame_joint", "fixed", "palm", "grasp_frame", *GRASP_FRAME),
    ]
    parts += [_finger(f) for f in FINGERS]
    parts.append("</robot>\n")
    return "".join(parts)


URDF_PATH = Path(__file__).with_name("tri_hand.urdf")

if __name__ == "__main__":
    URDF_PATH.write_text(build_urdf())
    print(f"wrote {URDF_PATH}")
