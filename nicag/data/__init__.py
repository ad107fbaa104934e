"""The data layer: grasp synthesis, experiences, the grasp stream, augmentation and the
dataset on disk.

    from nicag.data import make_dataset, open_dataset
    dataset = make_dataset("my_data", "dlr_hit2", "household", preset="quick")
    stream = dataset.stream()
    with stream.phase(0) as phase:
        train = phase.train()          # nicag.data.SampleSet
    tests = stream.test_sets(upto=0)   # evaluation only

docs/data.md describes the file format, the synthesis algorithm and the stream's rules.
Heavy modules load on first use.
"""

from __future__ import annotations

import importlib

_LAZY = {
    "SampleAndClose": "nicag.data.synthesis",
    "SynthesisConfig": "nicag.data.synthesis",
    "SynthesisResult": "nicag.data.synthesis",
    "GraspExperience": "nicag.data.experience",
    "object_seed": "nicag.data.experience",
    "split_labels": "nicag.data.experience",
    "SPLITS": "nicag.data.experience",
    "GraspStream": "nicag.data.stream",
    "StreamPhase": "nicag.data.stream",
    "ExperienceView": "nicag.data.stream",
    "Augmentation": "nicag.data.augment",
    "jitter": "nicag.data.augment",
    "point_dropout": "nicag.data.augment",
    "random_rotate": "nicag.data.augment",
    "rotate_grasps": "nicag.data.augment",
    "rotate_points": "nicag.data.augment",
    "rotate_samples": "nicag.data.augment",
    "SampleSet": "nicag.data.samples",
    "GraspDataset": "nicag.data.storage",
    "open_dataset": "nicag.data.storage",
    "validate_dataset": "nicag.data.storage",
    "read_experience": "nicag.data.storage",
    "write_experience": "nicag.data.storage",
    "FORMAT_NAME": "nicag.data.storage",
    "FORMAT_VERSION": "nicag.data.storage",
    "import_grasps": "nicag.data.importer",
    "import_folder": "nicag.data.importer",
    "make_dataset": "nicag.data.make",
    "PRESETS": "nicag.data.make",
    "DataPreset": "nicag.data.make",
    "DatasetError": "nicag.data.errors",
    "PhaseAccessError": "nicag.data.errors",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'nicag.data' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
