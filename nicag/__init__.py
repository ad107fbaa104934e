"""nicag: continual learning of anthropomorphic grasping.

Heavy dependencies (torch, pinocchio, mujoco) load on first use, so `import nicag`
and the CLI's help stay fast.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_LAZY = {
    "HandSpec": "nicag.hand",
    "Hand": "nicag.hand",
    "Coupling": "nicag.hand",
    "load_hand": "nicag.hand",
    "Grasp": "nicag.grasp",
    "HandKinematics": "nicag.kinematics",
}
_SUBMODULES = (
    "plugins", "rotations", "errors", "urdf", "geometry", "kinematics", "hand", "grasp", "plotting", "io",
    "objects", "contact", "sim", "data", "model", "losses", "train", "evaluate", "offline",
)

__all__ = sorted(_LAZY) + ["__version__"]


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    if name in _SUBMODULES:
        return importlib.import_module(f"nicag.{name}")
    raise AttributeError(f"module 'nicag' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY) | set(_SUBMODULES))
