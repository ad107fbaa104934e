"""Hand-built DLR/HIT Hand II poses that are not grasps, for the success test's own tests.

Every pose is in the object's frame; the object is centred at the origin. The hand's palm
box spans x -0.03 to 0.025 (its face, palm normal +x), y -0.055 to 0.048 and z -0.012 to
0.1 in the hand base frame, and the open fingers run up +z to 0.22.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import trimesh

import nicag

CUBE = 0.06  # m, edge of the test cube
CUBE_MASS = 0.2  # kg
PALM_FACE, PALM_BACK, PALM_CENTRE_Z = 0.025, -0.03, 0.044


def cube() -> trimesh.Trimesh:
    return trimesh.creation.box((CUBE, CUBE, CUBE))


def plate(thickness: float = 0.004) -> trimesh.Trimesh:
    return trimesh.creation.box((0.12, 0.12, thickness))


def _quat_y(degrees: float) -> torch.Tensor:
    half = math.radians(degrees) / 2
    return torch.tensor([math.cos(half), 0.0, math.sin(half), 0.0], dtype=torch.float64)


def _grasp(t, q, theta) -> nicag.Grasp:
    return nicag.Grasp(torch.as_tensor(np.asarray(t, dtype=np.float64)), q, torch.tensor(np.array(theta, dtype=np.float64)))


def palm_support(hand, sink: float = 0.0, closed: bool = False) -> nicag.Grasp:
    """The hand palm up (its +x along world +z) under the cube, the cube lying on the palm.

    sink: how far the palm face starts inside the cube (m). closed: the fingers closed
    (they then curl over the cube's far side) rather than open (touching nothing).
    """
    # R_y(-90 deg): base x -> world +z, base z -> world -x
    theta = hand.spec.closed if closed else hand.spec.pregrasp
    t = (PALM_CENTRE_Z, 0.0035, -CUBE / 2 - PALM_FACE + sink)
    return _grasp(t, _quat_y(-90), theta)


def back_support(hand, closed: bool = False, sink: float = 0.001) -> nicag.Grasp:
    """The cube lying on the back of the hand (the hand's -x along world +z), its bottom
    `sink` into the back so that the two touch."""
    # R_y(+90 deg): base x -> world -z, base z -> world +x
    theta = hand.spec.closed if closed else hand.spec.pregrasp
    t = (-PALM_CENTRE_Z, 0.0035, -CUBE / 2 + PALM_BACK + sink)
    return _grasp(t, _quat_y(90), theta)


def pierced_plate(hand, height: float = 0.17) -> nicag.Grasp:
    """Four straight fingers run through a plate lying across them at `height` up the hand.

    The hand stands upright (fingers along world +z) with the plate's midplane at
    `height` in the hand frame, so each finger passes through the plate.
    """
    theta = np.array(hand.spec.lower, dtype=np.float64)
    theta[[0, 4, 8, 12, 16]] = 0.0  # no spread: straight fingers
    return _grasp((0.0, 0.0, -height), torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64), hand.spec.couple(theta))
