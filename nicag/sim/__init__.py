"""Grasp simulation in MuJoCo: the paper's success test, and pictures of grasps.

`GraspSimulator(hand, obj).evaluate(grasps)` -> list of `GraspResult`;
`render_grasps(hand, obj, grasps, path)` draws them. docs/simulation.md has the protocol.
"""

from __future__ import annotations

import os
import sys

from nicag._lazy import lazy_attributes

# MuJoCo picks its OpenGL backend when it is first imported. Without a display, and
# unless the user chose one (egl on a GPU machine), use osmesa: it renders on any CPU.
if "mujoco" not in sys.modules and sys.platform.startswith("linux"):
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        os.environ.setdefault("MUJOCO_GL", "osmesa")

_LAZY = {
    "SimConfig": "nicag.sim.config",
    "GraspResult": "nicag.sim.result",
    "success_rate": "nicag.sim.result",
    "REASONS": "nicag.sim.result",
    "NO_CONTACT": "nicag.sim.result",
    "INITIAL_PENETRATION": "nicag.sim.result",
    "DROPPED": "nicag.sim.result",
    "SLIPPED": "nicag.sim.result",
    "UNSTABLE": "nicag.sim.result",
    "TOO_FEW_FINGERS": "nicag.sim.result",
    "SIM_PRESETS": "nicag.sim.config",
    "SUCCESS_TEST_VERSION": "nicag.sim.config",
    "check_same_success_test": "nicag.sim.config",
    "paper_reading": "nicag.sim.config",
    "with_rules": "nicag.sim.config",
    "PROTOCOL_FIELDS": "nicag.sim.config",
    "GraspSimulator": "nicag.sim.simulator",
    "GraspScene": "nicag.sim.scene",
    "build_scene": "nicag.sim.scene",
    "approach_direction": "nicag.sim.protocol",
    "RenderError": "nicag.sim.render",
    "render_grasps": "nicag.sim.render",
    "render_scene": "nicag.sim.render",
}

__all__ = sorted(_LAZY)
__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
