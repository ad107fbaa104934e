"""The application layer's main job: `nicag run`, the closed learning loop, and the
Python view of a run folder (`load_run`)."""

from nicag.run.api import Run, load_run
from nicag.run.loop import ClosedLoop, prepare, run
from nicag.run.presets import RUN_PRESETS, RunPreset, run_preset

__all__ = ["ClosedLoop", "RUN_PRESETS", "Run", "RunPreset", "load_run", "prepare", "run", "run_preset"]
