"""nicag.sim.render: pictures of grasps through MuJoCo's offscreen renderer."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import trimesh

import nicag
from nicag.sim.render import RenderError, render_grasps


@pytest.fixture(scope="module")
def box():
    return trimesh.creation.box((0.06, 0.06, 0.12))


def grasps_around(hand, count: int) -> nicag.Grasp:
    """The open hand facing the box from a few directions, 12 cm away."""
    t, q = [], []
    for k in range(count):
        yaw = 2 * math.pi * k / count
        t.append([-0.12 * math.cos(yaw), -0.12 * math.sin(yaw), -0.06])
        q.append([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])  # palm normal (+x) turned to the box
    theta = np.tile(hand.spec.pregrasp, (count, 1))
    return nicag.Grasp(torch.tensor(t), torch.tensor(q), torch.tensor(theta))


def render_or_skip(*args, **kwargs):
    try:
        return render_grasps(*args, **kwargs)
    except RenderError as exc:
        pytest.skip(f"no OpenGL backend for offscreen rendering: {exc}")


def test_render_writes_a_grid_png(dlr, box, tmp_path):
    from PIL import Image

    path = render_or_skip(dlr, box, grasps_around(dlr, 3), tmp_path / "grid.png", cols=2, size=(160, 120))
    assert path == tmp_path / "grid.png"
    image = np.asarray(Image.open(path).convert("RGB"))
    assert image.shape == (240, 320, 3)  # 2 x 2 cells of 160 x 120
    first = image[:120, :160].astype(float)
    assert first.std() > 5.0, "the picture is blank"
    assert not any(p.name.startswith(".grid.png") for p in tmp_path.iterdir())  # no temporary left behind


def test_render_one_simulated_grasp(dlr, box, tmp_path):
    from PIL import Image

    path = render_or_skip(dlr, box, grasps_around(dlr, 1)[0], tmp_path / "one.png", size=(96, 64), simulate=True)
    image = np.asarray(Image.open(path).convert("RGB"))
    assert image.shape == (64, 96, 3)
    assert image.astype(float).std() > 5.0


def test_too_small_a_picture_is_refused(dlr, box, tmp_path):
    with pytest.raises(RenderError):
        render_grasps(dlr, box, grasps_around(dlr, 1), tmp_path / "tiny.png", size=(4, 4))
