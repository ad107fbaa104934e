"""The strategy template: callback order, misspelt callbacks, what a strategy may read."""

from __future__ import annotations

import pytest
import torch

from cl_helpers import SMALL_TRAIN, tiny_model, tiny_stream
from nicag import plugins
from nicag.cl import CALLBACKS, CallbackError, Strategy, make_strategy
from nicag.data.errors import PhaseAccessError
from nicag.errors import PluginError


def test_callbacks_fire_in_the_documented_order(dlr):
    stream = tiny_stream(dlr, count=2, m=10)  # 6 train grasps each: one batch of 8 per epoch
    strategy = make_strategy("finetune", tiny_model(dlr), SMALL_TRAIN)
    strategy.fired = []
    strategy.train_stream(stream, evaluate=lambda i: None)
    epoch = ["before_epoch", "before_minibatch", "before_backward", "after_update", "after_minibatch", "after_epoch"]
    experience = ["before_experience", *epoch, *epoch, "after_experience", "before_evaluation", "after_evaluation"]
    assert strategy.fired == ["before_training", *experience, *experience, "after_training"]
    assert set(strategy.fired) == set(CALLBACKS)


def test_plugins_and_functions_are_called_and_misspelt_names_refused(dlr):
    strategy = make_strategy("finetune", tiny_model(dlr), SMALL_TRAIN)
    seen = []

    class Counter:
        def after_update(self, s):
            seen.append(("plugin", s.experience_index))

    strategy.add_plugin(Counter())
    strategy.on("after_experience", lambda s: seen.append(("function", s.experience_index)))
    strategy.train_stream(tiny_stream(dlr, count=2, m=10))
    assert ("plugin", 1) in seen and seen.count(("function", 0)) == 1 and seen.count(("function", 1)) == 1

    class Typo:
        def before_bakward(self, s):
            pass

    with pytest.raises(CallbackError, match="before_bakward.*did you mean before_backward"):
        strategy.add_plugin(Typo())
    with pytest.raises(CallbackError, match="after_epochs"):
        strategy.on("after_epochs", print)
    with pytest.raises(CallbackError, match="after_updates"):
        class Misspelt(Strategy):
            def after_updates(self):
                pass


class Peeking(Strategy):
    """Reads the previous experience's training split without declaring it."""

    def before_experience(self):
        if self.experience_index > 0:
            self.view.train(self.experience_index - 1)


class PeekingAtUnion(Strategy):
    def training_samples(self):
        return self.view.union("train")


class PeekingAtTest(Strategy):
    def before_experience(self):
        self.view.experience().samples("test")


@pytest.mark.parametrize("cls", [Peeking, PeekingAtUnion, PeekingAtTest])
def test_a_strategy_that_reads_what_it_may_not_is_stopped(dlr, cls):
    strategy = cls(tiny_model(dlr), SMALL_TRAIN)
    with pytest.raises(PhaseAccessError):
        strategy.train_stream(tiny_stream(dlr, count=2, m=10))


def test_only_a_declared_union_reads_earlier_experiences(dlr):
    class Union(PeekingAtUnion):
        trains_on_union = True

    seen = []
    strategy = Union(tiny_model(dlr), SMALL_TRAIN)
    strategy.on("before_epoch", lambda s: seen.append(len(s.training_samples())))
    strategy.train_stream(tiny_stream(dlr, count=3, m=10))
    assert seen[0] == 6 and seen[-1] == 18  # 6 training grasps per experience
    assert plugins.load(plugins.STRATEGIES, "offline").trains_on_union
    declared = [n for n in plugins.names("strategies") if plugins.load(plugins.STRATEGIES, n).trains_on_union]
    assert declared == ["offline"]


def test_every_strategy_reads_only_what_it_may_and_starts_from_the_previous_model(dlr, monkeypatch):
    """Every registered strategy trains through a stream whose every read is recorded: no
    test split, no later experience, no earlier one unless declared; and each experience
    starts from the weights the one before ended with."""
    from nicag.data.stream import ExperienceView

    reads = []
    original = ExperienceView.samples

    def recording(self, split, dtype=None):
        reads.append((self._phase.index, self.name, split))
        return original(self, split, dtype)

    monkeypatch.setattr(ExperienceView, "samples", recording)
    for name in plugins.names("strategies"):
        reads.clear()
        stream = tiny_stream(dlr, count=3, m=10)
        cls = plugins.load(plugins.STRATEGIES, name)
        strategy = make_strategy(name, tiny_model(dlr), SMALL_TRAIN, memory_size=6 if cls.uses_memory else 0)
        starts, ends = [], []
        strategy.on("before_experience", lambda s: starts.append({k: v.clone() for k, v in s.model.state_dict().items()}))
        strategy.on("after_experience", lambda s: ends.append({k: v.clone() for k, v in s.model.state_dict().items()}))
        strategy.train_stream(stream)
        for phase, obj, split in reads:
            assert split in ("train", "val"), (name, split)
            position = stream.order.index(obj)
            assert position <= phase, (name, phase, obj)
            if not cls.trains_on_union:
                assert position == phase, (name, phase, obj)
        for i in (1, 2):
            assert all(torch.equal(starts[i][k], ends[i - 1][k]) for k in ends[0]), name
        trained = 2 if strategy.learns_at_end else 0  # the joint model trains when the stream ends
        assert any(not torch.equal(starts[trained][k], ends[trained][k]) for k in ends[0]), name


@pytest.mark.parametrize("schedule, sizes", [("joint", [18]), ("cumulative", [6, 12, 18])])
def test_iid_offline_trains_one_joint_model_or_one_per_growing_union(dlr, schedule, sizes):
    seen = []
    strategy = make_strategy("offline", tiny_model(dlr), SMALL_TRAIN, params={"schedule": schedule})
    strategy.on("before_epoch", lambda s: seen.append((s.experience_index, len(s.training_samples()))))
    strategy.train_stream(tiny_stream(dlr, count=3, m=10))
    assert strategy.learns_at_end == (schedule == "joint")
    assert sorted({size for _, size in seen}) == sizes
    assert {index for index, _ in seen} == ({2} if schedule == "joint" else {0, 1, 2})
    with pytest.raises(Exception, match="schedule"):
        make_strategy("offline", tiny_model(dlr), SMALL_TRAIN, params={"schedule": "weekly"})


def test_bad_strategy_inputs_are_named(dlr):
    with pytest.raises(Exception, match="memory_size"):
        make_strategy("er", tiny_model(dlr), SMALL_TRAIN, memory_size=0)
    with pytest.raises(Exception, match="lambda_replayy"):
        make_strategy("er", tiny_model(dlr), SMALL_TRAIN, params={"lambda_replayy": 1.0}, memory_size=8)
    with pytest.raises(Exception, match="no plugin 'er-mr'"):
        make_strategy("er-mr", tiny_model(dlr))
    plugins.register("strategies", "not-a-strategy", dict)
    try:
        with pytest.raises(PluginError, match="subclass nicag.cl.Strategy"):
            plugins.load("strategies", "not-a-strategy")
    finally:
        plugins.unregister("strategies", "not-a-strategy")


def test_one_loop_records_every_term_and_a_per_epoch_resume_is_for_one_training_only(dlr, tmp_path):
    from nicag.cl.template import LoopOptions

    stream = tiny_stream(dlr, count=2, m=10)
    strategy = make_strategy("ewc", tiny_model(dlr), SMALL_TRAIN)
    strategy.train_stream(stream)
    record = strategy.history[-1]  # nicag.train.fit's record, the strategy's terms beside the batch's own
    assert {"epoch", "train_loss", "train_ewc", "lr", "val_total", "val_kl", "seconds"} <= set(record)
    assert record["train_ewc"] > 0
    continual = make_strategy("finetune", tiny_model(dlr), SMALL_TRAIN)
    continual.loop_options = LoopOptions(resume_path=tmp_path / "state.pt")
    with pytest.raises(Exception, match="learns at every experience"):
        continual.train_phase(stream.phase(0))
    assert not (tmp_path / "state.pt").exists()
    joint = make_strategy("offline", tiny_model(dlr), SMALL_TRAIN)
    joint.loop_options = LoopOptions(resume_path=tmp_path / "state.pt", log_path=tmp_path / "log.jsonl")
    joint.train_stream(stream)
    assert (tmp_path / "state.pt").is_file()
    assert len((tmp_path / "log.jsonl").read_text().splitlines()) == len(joint.history) > 0


def test_every_strategy_learns_a_stream_of_every_registered_hand(hand):
    """Each registered strategy, on each registered hand: two experiences learned, every
    loss term finite, the buffer holding that hand's grasps."""
    import dataclasses
    import math

    one_epoch = dataclasses.replace(SMALL_TRAIN, epochs=1)
    for name in plugins.names("strategies"):
        cls = plugins.load(plugins.STRATEGIES, name)
        strategy = make_strategy(name, tiny_model(hand), one_epoch, memory_size=6 if cls.uses_memory else 0)
        strategy.train_stream(tiny_stream(hand, count=2, m=10))
        record = strategy.history[-1]
        assert all(math.isfinite(v) for k, v in record.items() if k.startswith(("train_", "val_"))), (name, record)
        if cls.uses_memory:
            assert len(strategy.memory) == 6 and strategy.memory.grasps.theta.shape[-1] == hand.spec.dof, name
