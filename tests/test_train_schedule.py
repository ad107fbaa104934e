"""The training loop's schedule (nicag.train.fit): the KL warm-up, worked out by hand, and a
learning rate that a plateau at the mean grasp does not lower."""

from __future__ import annotations

import dataclasses

import pytest
import torch

import nicag
from cl_helpers import TINY_CLOUD, tiny_model, tiny_stream
from model_helpers import mean_grasp_model
from nicag.cl.template import make_strategy
from nicag.errors import InputError
from nicag.losses import LossWeights
from nicag.model.physics import OFF
from nicag.train import LoopHooks, TrainConfig, fit, training_weights


@pytest.fixture(scope="module")
def dlr():
    return nicag.load_hand("dlr_hit2")


def test_kl_warmup_weights_worked_by_hand():
    config = TrainConfig(weights=LossWeights(kl=0.6), kl_warmup_epochs=4)
    assert [training_weights(config, e).kl for e in range(6)] == pytest.approx([0.15, 0.3, 0.45, 0.6, 0.6, 0.6])
    assert training_weights(config, 0).vertices == config.weights.vertices  # only the KL weight warms up
    assert training_weights(TrainConfig(weights=LossWeights(kl=0.6)), 0).kl == 0.6  # no warm-up: full from the start
    # a training shorter than the warm-up still ends at the full weight: 3 epochs, 0.2 / 0.4 / 0.6
    short = TrainConfig(epochs=3, weights=LossWeights(kl=0.6), kl_warmup_epochs=100)
    assert [training_weights(short, e).kl for e in range(3)] == pytest.approx([0.2, 0.4, 0.6])


def test_a_waiting_warmup_counts_only_epochs_that_left_the_mean_grasp():
    config = TrainConfig(weights=LossWeights(kl=0.6), kl_warmup_epochs=4, kl_warmup_waits=True)
    history = [{"at_mean_grasp": at} for at in (True, True, False, True, False, False, False)]
    # epochs 0-2 have 0 left epochs before them, epoch 3 one, 4 one, 5 two, 6 three, 7 four
    expected = [0.15, 0.15, 0.15, 0.3, 0.3, 0.45, 0.6, 0.6]
    assert [training_weights(config, e, history).kl for e in range(8)] == pytest.approx(expected)
    # without waiting, the same history changes nothing: the epoch index is the clock
    plain = TrainConfig(weights=LossWeights(kl=0.6), kl_warmup_epochs=4)
    assert [training_weights(plain, e, history).kl for e in range(4)] == pytest.approx([0.15, 0.3, 0.45, 0.6])
    with pytest.raises(InputError, match="kl_warmup_waits must be True or False"):
        TrainConfig(kl_warmup_waits=1)


@pytest.mark.parametrize("bad", [-1, 2.5, True, "10"])
def test_a_bad_warmup_is_refused_naming_it(bad):
    with pytest.raises(InputError, match="kl_warmup_epochs must be a non-negative integer"):
        TrainConfig(kl_warmup_epochs=bad)


class _Recorder(LoopHooks):
    def __init__(self):
        self.kl = []

    def minibatch_losses(self, model, kinematics, batch, weights):
        self.kl.append(weights.kl)
        return super().minibatch_losses(model, kinematics, batch, weights)


def test_fit_trains_each_epoch_with_the_warmed_kl_weight(dlr):
    stream = tiny_stream(dlr, count=1, m=8)
    with stream.phase(0) as phase:
        train = phase.train()
    hooks = _Recorder()
    config = TrainConfig(epochs=5, batch_size=len(train), weights=LossWeights(kl=0.6), kl_warmup_epochs=4, physics=OFF,
                         early_stop_patience=99)
    fit(tiny_model(dlr), train, None, config, generator=torch.Generator().manual_seed(0), hooks=hooks)
    assert hooks.kl == pytest.approx([0.15, 0.3, 0.45, 0.6, 0.6])  # one batch an epoch


def test_a_strategy_trains_with_the_warmed_weights_and_is_judged_with_full_ones(dlr):
    config = TrainConfig(epochs=2, batch_size=64, weights=LossWeights(kl=0.6), kl_warmup_epochs=2, physics=OFF)
    strategy = make_strategy("er", tiny_model(dlr), config, memory_size=4)
    seen = []
    strategy.on("before_backward", lambda s: seen.append((s.experience_index, s.weights.kl)))
    strategy.train_stream(tiny_stream(dlr, count=2, m=8))
    # the warm-up starts again with each experience
    assert seen == [(0, pytest.approx(0.3)), (0, 0.6), (1, pytest.approx(0.3)), (1, 0.6)]
    assert strategy.weights.kl == 0.6  # outside training: the weights the L is reported in


def _mean_grasp_model(hand, samples):
    torch.manual_seed(0)
    return mean_grasp_model(hand, samples, TINY_CLOUD)


def test_a_plateau_at_the_mean_grasp_keeps_the_learning_rate(dlr):
    """A model at the mean grasp, moving too slowly to improve: every epoch is a plateau.
    With patience 1, ReduceLROnPlateau alone lowers the rate by the third epoch; at the
    mean grasp the rate stays, and no early stop cuts the run short."""
    stream = tiny_stream(dlr, count=1, m=8)
    with stream.phase(0) as phase:
        train = phase.train()
    model = _mean_grasp_model(dlr, train)
    config = TrainConfig(epochs=5, batch_size=len(train), lr=1e-6, min_lr=0.0, plateau_patience=1,
                         early_stop_patience=1, physics=OFF)
    history = fit(model, train, train, config, generator=torch.Generator().manual_seed(0))
    assert all(r["at_mean_grasp"] for r in history)
    assert len(history) == 5 and [r["lr"] for r in history] == [1e-6] * 5

    # the same schedule once the mean grasp is left behind (a detector that never fires) does lower it
    import nicag.train as train_module

    original = train_module.at_mean_grasp
    try:
        train_module.at_mean_grasp = lambda record: False
        history = fit(_mean_grasp_model(dlr, train), train, train, dataclasses.replace(config, early_stop_patience=99),
                      generator=torch.Generator().manual_seed(0))
    finally:
        train_module.at_mean_grasp = original
    assert history[-1]["lr"] < 1e-6


def test_a_step_floor_adds_epochs_worked_by_hand():
    from nicag.train import epochs_for

    # 60 grasps at batch 32: 2 steps an epoch; 600 steps need 300 epochs, 601 need 301
    assert epochs_for(TrainConfig(epochs=150, batch_size=32, min_steps=600), 60) == 300
    assert epochs_for(TrainConfig(epochs=150, batch_size=32, min_steps=601), 60) == 301
    # 720 grasps at batch 32: 23 steps an epoch, 3450 in 150 epochs, above the floor: unchanged
    assert epochs_for(TrainConfig(epochs=150, batch_size=32, min_steps=600), 720) == 150
    assert epochs_for(TrainConfig(epochs=150, batch_size=32), 60) == 150  # no floor


@pytest.mark.parametrize("field, bad", [("min_steps", -1), ("min_steps", 1.5), ("epochs", 0), ("batch_size", True)])
def test_a_bad_step_count_is_refused_naming_it(field, bad):
    with pytest.raises(InputError, match=f"TrainConfig.{field} must be"):
        TrainConfig(**{field: bad})


def test_fit_runs_the_epochs_the_step_floor_asks_for(dlr):
    stream = tiny_stream(dlr, count=1, m=8)
    with stream.phase(0) as phase:
        train = phase.train()
    hooks = _Recorder()
    batch = (len(train) + 1) // 2  # two steps an epoch
    config = TrainConfig(epochs=2, batch_size=batch, min_steps=7, physics=OFF, early_stop_patience=99)
    history = fit(tiny_model(dlr), train, None, config, generator=torch.Generator().manual_seed(0), hooks=hooks)
    assert len(history) == 4 and len(hooks.kl) == 8  # ceil(7 / 2) epochs of 2 steps


def test_a_strategy_plans_the_epochs_the_step_floor_asks_for(dlr):
    """What `nicag run`'s progress bar counts to: 8 training grasps in batches of 4 are two
    steps an epoch, so a floor of 7 steps plans ceil(7 / 2) = 4 epochs where epochs says 2."""
    stream = tiny_stream(dlr, count=1, m=8)
    with stream.phase(0) as phase:
        batch = (len(phase.train()) + 1) // 2
    config = TrainConfig(epochs=2, batch_size=batch, min_steps=7, physics=OFF, early_stop_patience=99)
    strategy = make_strategy("finetune", tiny_model(dlr), config)
    planned, ran = [], []
    strategy.on("before_epoch", lambda s: planned.append(s.planned_epochs))
    strategy.on("after_epoch", lambda s: ran.append(s.epoch))
    strategy.train_stream(stream)
    assert planned == [4, 4, 4, 4] and len(ran) == 4
