"""The stream: a seeded order, and phases that read only what training may read."""

from __future__ import annotations

import pytest

from test_data_helpers import fake_experience
from nicag.data.errors import PhaseAccessError
from nicag.data.stream import GraspStream
from nicag.errors import InputError
from nicag.data.samples import SampleSet


@pytest.fixture
def stream(dlr):
    return GraspStream([fake_experience(dlr, f"test/object_{k}", m=10 + k, seed=k) for k in range(4)])


def test_order_is_kept_or_seeded_and_recorded(dlr, stream):
    assert stream.order == [f"test/object_{k}" for k in range(4)]
    experiences = [fake_experience(dlr, f"test/object_{k}", seed=k) for k in range(6)]
    a, b = GraspStream(experiences, seed=5), GraspStream(experiences, seed=5)
    assert a.order == b.order and sorted(a.order) == sorted(e.name for e in experiences)
    assert GraspStream(experiences, seed=6).order != a.order
    with pytest.raises(InputError, match="repeated"):
        GraspStream(experiences + experiences[:1])


def test_a_phase_reads_seen_train_and_val_only(stream):
    phase = stream.phase(1)
    assert phase.name == "test/object_1" and phase.seen_names == ["test/object_0", "test/object_1"]
    assert isinstance(phase.train(), SampleSet) and len(phase.train()) == phase.experience().count("train")
    assert len(phase.val(0)) == phase.experience(0).count("val")
    seen = phase.seen("train")
    assert len(seen) == len(phase.train(0)) + len(phase.train(1)) and len(seen.points) == 2
    with pytest.raises(PhaseAccessError, match="experience 2 .*comes later"):
        phase.experience(2)
    with pytest.raises(PhaseAccessError, match="comes later"):
        phase.train(3)
    with pytest.raises(PhaseAccessError, match="test split .* stream.test_sets"):
        phase.experience(0).samples("test")
    with pytest.raises(PhaseAccessError):
        phase.experience().grasps("test")
    with pytest.raises(PhaseAccessError):
        phase.experience().metrics("test")
    with pytest.raises(InputError):
        stream.phase(4)


def test_a_phase_closes_with_its_block(stream):
    with stream.phase(0) as phase:
        view = phase.experience()
        assert len(view.samples("train")) > 0
    with pytest.raises(PhaseAccessError, match="over"):
        phase.train()
    with pytest.raises(PhaseAccessError, match="over"):
        view.samples("val")


def test_test_sets_come_from_the_evaluation_accessor(stream):
    tests = stream.test_sets(upto=2)
    assert len(tests) == 3 and all(isinstance(t, SampleSet) for t in tests)
    names = [stream.experience_for_evaluation(j) for j in range(3)]
    assert [len(t) for t in tests] == [len(e.indices("test")) for e in names]
    assert len(stream.evaluation_sets("train", upto=3)) == 4
    assert [p.index for p in stream.phases()] == [0, 1, 2, 3]
