"""nicag: continual learning of anthropomorphic grasping.

Heavy dependencies (torch, pinocchio, mujoco) load on first use, so `import nicag`
and the CLI's help stay fast.
"""

from __future__ import annotations

from nicag import plugins as _plugins
from nicag._lazy import lazy_attributes, lazy_function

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
    "objects", "contact", "sim", "data", "model", "losses", "train", "evaluate", "metrics", "cl", "run",
)

__all__ = sorted(_LAZY) + ["__version__"]
__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals(), _SUBMODULES)

# The registry knows its groups, not the classes their plugins make: the module that owns
# a group's type checks its plugins, imported the first time one is checked.
_plugins.set_validator(_plugins.HANDS, lazy_function("nicag.hand", "check_hand_plugin"))
_plugins.set_validator(_plugins.STRATEGIES, lazy_function("nicag.cl.template", "check_strategy_plugin"))
