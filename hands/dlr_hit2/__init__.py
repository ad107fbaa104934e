"""The DLR/HIT Hand II (20 joints, J3 coupled 1:1 to J2 on every finger)."""

from __future__ import annotations

import math
from pathlib import Path

URDF = Path(__file__).with_name("dlr_hit2.urdf")
FINGERS = ("thumb", "index", "middle", "ring", "little")


def _open() -> list[float]:
    """Fingers straight and unspread, at the software limit of 5 degrees flexion."""
    return [0.0, math.radians(5), math.radians(5), math.radians(5)] * len(FINGERS)


def _closed() -> list[float]:
    """A power grasp of the empty hand: fingers curled, the thumb abducted and bent over
    them without touching them (J3 = J2)."""
    per_finger = {"thumb": (0.26, 0.3, 0.9), "index": (0.0, 1.2, 0.9), "middle": (0.0, 1.2, 0.9),
                  "ring": (0.0, 1.2, 0.9), "little": (0.0, 1.2, 0.9)}
    theta = []
    for finger in FINGERS:
        j0, j1, j2 = per_finger[finger]
        theta += [j0, j1, j2, j2]
    return theta


def dlr_hit2():
    """HandSpec of the DLR/HIT Hand II: the entry point of nicag.hands 'dlr_hit2'."""
    from nicag.hand import HandSpec

    return HandSpec.from_urdf(
        URDF,
        name="dlr_hit2",
        fingertip_links=tuple(f"{finger}_tip" for finger in FINGERS),
        pregrasp=_open(),
        closed=_closed(),
        metadata={"fingers": FINGERS, "palm_normal": (1.0, 0.0, 0.0), "grasp_frame": "grasp_frame",
                  "source": "hands/dlr_hit2/README.md"},
    )
