"""tri_hand: a three-fingered hand of 9 revolute joints (thumb, index, middle; MCP, PIP,
DIP each), no couplings. The entry point of nicag.hands 'tri_hand' is `tri_hand`."""

from __future__ import annotations

import math
from pathlib import Path

URDF = Path(__file__).with_name("tri_hand.urdf")
FINGERS = ("thumb", "index", "middle")
JOINTS = ("mcp", "pip", "dip")
PALM_NORMAL = (0.0, 0.0, 1.0)  # the palm's face looks along +z; the fingers point that way


def _pose(mcp: float, pip: float, dip: float) -> list[float]:
    return [math.radians(v) for v in (mcp, pip, dip)] * len(FINGERS)


def open_pose() -> list[float]:
    """The pre-grasp: the fingers bent back 30 degrees at the MCP and slightly curled, the
    thumb's pad 14 cm across the palm from the fingers' (12.6 cm clear): wide enough to pass
    either side of the household objects."""
    return _pose(-30.0, 10.0, 5.0)


def closed_pose() -> list[float]:
    """The empty hand closed: every finger curled over the palm until the thumb's pad has
    passed between the two fingers' pads (the three interleave, none touching another)."""
    return _pose(10.0, 45.0, 35.0)


def tri_hand():
    """HandSpec of tri_hand: the entry point of nicag.hands 'tri_hand'."""
    from nicag.hand import HandSpec

    return HandSpec.from_urdf(
        URDF,
        name="tri_hand",
        fingertip_links=tuple(f"{finger}_tip" for finger in FINGERS),
        pregrasp=open_pose(),
        closed=closed_pose(),
        metadata={"fingers": FINGERS, "palm_normal": PALM_NORMAL, "grasp_frame": "grasp_frame",
                  "source": "plugins/nicag-hand-tri/README.md"},
    )
