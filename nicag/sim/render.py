"""Pictures of a hand grasping an object, drawn by MuJoCo's offscreen renderer.

On a machine without a display MuJoCo needs a headless OpenGL: MUJOCO_GL=osmesa
(software, any CPU; Debian package libosmesa6) or MUJOCO_GL=egl (GPU). nicag.sim sets
osmesa when MUJOCO_GL is unset and mujoco is not yet imported.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import mujoco
import numpy as np

from nicag.errors import NicagError
from nicag.sim.scene import GraspScene

DEFAULT_SIZE = (320, 240)  # width, height of one picture, pixels
BACKGROUND = (255, 255, 255)


class RenderError(NicagError):
    """A picture could not be drawn: no usable OpenGL backend (the message says which was
    tried), a size below 16 x 16 pixels, or nothing to draw."""


def _camera(scene: GraspScene, azimuth: float, elevation: float) -> mujoco.MjvCamera:
    """A free camera that frames every hand and object geom."""
    m, d = scene.model, scene.data
    geoms = np.concatenate([scene.hand_geoms, scene.object_geoms])
    centres = d.geom_xpos[geoms]
    radius = m.geom_rbound[geoms]
    low = (centres - radius[:, None]).min(0)
    high = (centres + radius[:, None]).max(0)
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = (low + high) / 2
    half_fov = math.radians(m.vis.global_.fovy) / 2
    camera.distance = 0.4 * float(np.linalg.norm(high - low)) / math.tan(half_fov)
    camera.azimuth = azimuth
    camera.elevation = elevation
    return camera


class SceneRenderer:
    """An offscreen renderer for one scene; `image()` draws the scene's current state."""

    def __init__(self, scene: GraspScene, size=DEFAULT_SIZE):
        width, height = (int(v) for v in size)
        if width < 16 or height < 16:
            raise RenderError(f"picture size must be at least 16 x 16 pixels, got {width} x {height}")
        self.scene = scene
        vis = scene.model.vis.global_
        vis.offwidth, vis.offheight = max(vis.offwidth, width), max(vis.offheight, height)
        try:
            self._renderer = mujoco.Renderer(scene.model, height=height, width=width)
        except Exception as exc:  # the GL backends raise assorted errors
            backend = os.environ.get("MUJOCO_GL", "(unset: glfw)")
            raise RenderError(
                f"MuJoCo could not render offscreen with MUJOCO_GL={backend}: {exc}. "
                "On a machine without a display install libosmesa6 and set MUJOCO_GL=osmesa "
                "(or MUJOCO_GL=egl with a GPU) before importing mujoco."
            ) from None

    def image(self, azimuth: float = 150.0, elevation: float = -20.0) -> np.ndarray:
        """(height, width, 3) uint8 RGB picture of the scene as it is now."""
        self._renderer.update_scene(self.scene.data, camera=_camera(self.scene, azimuth, elevation))
        return self._renderer.render().copy()

    def close(self) -> None:
        """Free the GL context."""
        self._renderer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def render_scene(scene: GraspScene, size=DEFAULT_SIZE, azimuth: float = 150.0, elevation: float = -20.0) -> np.ndarray:
    """(height, width, 3) uint8 picture of a scene's current state."""
    with SceneRenderer(scene, size) as renderer:
        return renderer.image(azimuth, elevation)


def tile(images: list[np.ndarray], cols: int, labels: list[str] | None = None):
    """A PIL image of the pictures in a grid, `cols` wide, each with an optional caption."""
    from PIL import Image, ImageDraw, ImageFont

    if not images:
        raise RenderError("no pictures to tile")
    cols = max(1, min(int(cols), len(images)))
    rows = math.ceil(len(images) / cols)
    height, width = images[0].shape[:2]
    sheet = Image.new("RGB", (cols * width, rows * height), BACKGROUND)
    draw = ImageDraw.Draw(sheet)
    try:
        font = ImageFont.load_default(size=max(10, height // 18))
    except TypeError:  # Pillow before 10.1 has one fixed-size default font
        font = ImageFont.load_default()
    for k, picture in enumerate(images):
        x, y = (k % cols) * width, (k // cols) * height
        sheet.paste(Image.fromarray(picture), (x, y))
        if labels and labels[k]:
            draw.text((x + 4, y + 3), labels[k], fill=(0, 0, 0), font=font)
    return sheet


def render_grasps(hand, obj, grasps, path, cols: int = 4, size=DEFAULT_SIZE, simulate: bool = False,
                  config=None, azimuth: float = 150.0, elevation: float = -20.0) -> Path:
    """Draw each grasp of `hand` on `obj` into one PNG grid at `path` (written atomically).

    simulate=False shows the hand placed at each grasp pose; simulate=True runs the
    success test first (`config`, default the headline test) and shows the final state
    (the end of the last gravity direction tried), captioned with the verdict and the
    directions held.
    Returns the path. Raises RenderError when no OpenGL backend is available.
    """
    from nicag.io import atomic_path
    from nicag.sim.simulator import GraspSimulator, grasp_arrays

    simulator = GraspSimulator(hand, obj, config)
    scene = simulator.scene
    t, q, theta = grasp_arrays(grasps, simulator.hand.spec.dof)
    images, labels = [], []
    with SceneRenderer(scene, size) as renderer:
        for k in range(len(t)):
            if simulate:
                result = simulator.evaluate_one(t[k], q[k], theta[k])
                held = f" {result.directions_held}/{len(simulator.config.gravity_directions)}"
                labels.append(f"#{k} " + ("held" if result.success else result.reason) + (held if result.direction_reasons else ""))
                if not np.isfinite(scene.data.qpos).all():
                    scene.reset()
                    scene.place(t[k], q[k], scene.hand.spec.couple(theta[k]))
            else:
                scene.reset()
                scene.place(t[k], q[k] / np.linalg.norm(q[k]), scene.hand.spec.couple(theta[k]))
                labels.append(f"#{k}")
            images.append(renderer.image(azimuth, elevation))
    path = Path(path)
    with atomic_path(path) as tmp:
        tile(images, cols, labels if len(images) > 1 or simulate else None).save(tmp, format="PNG")
    return path
