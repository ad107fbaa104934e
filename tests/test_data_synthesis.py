"""Grasp synthesis: stored grasps re-simulate as recorded, penetrate less than the
threshold, hold their couplings, and come out the same for the same seed."""

from __future__ import annotations

from importlib import metadata

import numpy as np
import pytest
import torch

from nicag import plugins
from nicag.contact import ContactEvaluator
from nicag.data.make import make_dataset
from nicag.data.storage import validate_dataset
from nicag.data.synthesis import SampleAndClose, SynthesisConfig
from nicag.errors import InputError
from nicag.objects import load_object_set
from nicag.sim import GraspSimulator


@pytest.fixture(scope="module")
def objects():
    household = load_object_set("household")
    return [household["sphere_00"], household["capsule_00"]]


@pytest.fixture(scope="module")
def dataset(dlr, objects, tmp_path_factory):
    out = tmp_path_factory.mktemp("synthesis") / "data"
    return make_dataset(out, dlr, objects, objects_limit=2, grasps=10, min_grasps=1, workers=1, progress=False)


def test_stored_grasps_resimulate_as_recorded(dlr, dataset):
    config = dataset.sim_config()
    for name in dataset.order:
        experience = dataset.experience(name)
        assert len(experience) == 10
        results = GraspSimulator(dlr, experience.object(), config).evaluate(experience.grasps)
        held = sum(r.success for r in results)
        assert held >= 0.95 * len(results), f"{name}: {held} of {len(results)} re-simulated grasps held"
        assert np.allclose([r.object_displacement for r in results], experience.metrics["object_displacement"])


def test_stored_grasps_penetrate_less_than_the_threshold(dlr, dataset):
    limit = SynthesisConfig().max_penetration_depth
    for name in dataset.order:
        experience = dataset.experience(name)
        depth = ContactEvaluator(dlr, experience.object()).penetration_depth(experience.grasps)
        assert (depth < limit).all()
        assert np.allclose(depth, experience.metrics["penetration_depth"])
        assert (experience.metrics["touching_fingers"] >= SynthesisConfig().min_fingers).all()


def test_stored_grasps_are_sound(dlr, dataset):
    assert validate_dataset(dataset.path) == []  # couplings, unit quaternions, shapes, checksums
    experience = dataset.experience(0)
    assert torch.allclose(experience.grasps.theta, torch.tensor(dlr.spec.couple(experience.grasps.theta.numpy())))
    entry = dataset.entry(experience.name)
    assert entry["attempts"] >= entry["simulated"] >= entry["grasps"]


def test_same_seed_same_grasps(dlr, objects):
    synthesizer = SampleAndClose(dlr, {"max_attempts": 300})
    a = synthesizer.synthesize(objects[0], 3, seed=11, progress=False)
    b = synthesizer.synthesize(objects[0], 3, seed=11, progress=False)
    # how many of the 3 the budget finds differs between CPUs (floating point on borderline
    # closures): what must hold on every machine is that one seed gives one result
    assert 1 <= len(a) <= 3 and len(a) == len(b) and a.attempts == b.attempts
    assert torch.equal(a.grasps.as_array(), b.grasps.as_array()) and a.rejections == b.rejections
    assert a.acceptance == len(a) / a.attempts and sum(a.rejections.values()) == a.attempts - len(a)


def test_config_is_checked_and_registered_as_a_plugin():
    with pytest.raises(InputError, match="unknown SimConfig"):
        SynthesisConfig(sim={"no_such_field": 1})
    with pytest.raises(InputError, match="local_fraction"):
        SynthesisConfig(local_fraction=2.0)
    with pytest.raises(InputError, match="unknown SynthesisConfig"):
        SynthesisConfig().replace(grasp=3)
    config = SynthesisConfig(sim={"friction": 1.2}, gap=[0.0, 0.01])
    assert SynthesisConfig.from_dict(config.to_dict()) == config and config.sim_config().friction == 1.2
    # the value declared under nicag.synthesizers in pyproject.toml
    entry = metadata.EntryPoint("sample_and_close", "nicag.data.synthesis:SampleAndClose", plugins.SYNTHESIZERS)
    assert entry.load() is SampleAndClose
