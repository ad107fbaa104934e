"""nicag: continual learning of anthropomorphic grasping.

Heavy dependencies (torch, pinocchio, mujoco) load on first use, so `import nicag`
and the CLI's help stay fast.
"""

from __future__ import annotations

from nicag._lazy import lazy_attributes

__version__ = "0.1.0"

_LAZY = {
    "HandSpec": "nicag.hand",
    "Hand": "nicag.hand",
    "Coupling": "nicag.hand",
    "load_hand": "nicag.hand",
    "Grasp": "nicag.grasp",
    "HandKinematics": "nicag.kinematics",
    "load_run": "nicag.run",
}
_SUBMODULES = (
    "plugins", "rotations", "errors", "urdf", "geometry", "kinematics", "hand", "grasp", "plotting", "io",
    "objects", "contact", "sim", "data", "model", "losses", "train", "evaluate", "offline", "metrics", "cl", "run",
)

__all__ = sorted(_LAZY) + ["__version__"]
__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals(), _SUBMODULES)
