"""EWC, SI and the distillation loss: zero at their anchor, growing away from it."""

from __future__ import annotations

import copy

import pytest
import torch

from cl_helpers import SMALL_TRAIN, tiny_experiences, tiny_model, tiny_stream
from nicag.cl import make_strategy
from nicag.cl.distill import DistillationWeights, distillation_loss, distillation_weights, frozen_copy
from nicag.cl.regularizers import EWCState, SIState, empirical_fisher
from nicag.errors import InputError
from nicag.losses import LossWeights


def _nudge(model, scale):
    with torch.no_grad():
        for p in model.parameters():
            p.add_(scale)


def test_distillation_is_zero_against_itself_and_positive_otherwise(dlr):
    model = tiny_model(dlr)
    model.eval()
    kin = model.hand.kinematics(dtype=torch.float32)
    samples = tiny_experiences(dlr, 1, 20)[0].samples("train")
    weights = distillation_weights(0.1, 30, 0.5)
    same = distillation_loss(model, frozen_copy(model), kin, samples, weights)
    assert all(float(v) == pytest.approx(0.0, abs=1e-6) for v in same.values())
    other = frozen_copy(model)
    _nudge(other, 0.01)
    moved = distillation_loss(model, other, kin, samples, weights)
    assert all(float(v) > 0 for v in moved.values())
    total = sum(moved.values())
    total.backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.parameters())
    assert all(p.grad is None for p in other.parameters())


def test_distillation_weights_carry_table_1_over_and_literally():
    w = distillation_weights(0.1, 30, 0.5, "nicag", LossWeights(), dof=20)
    # LossWeights: kl 2, vertices 1e4, joints 10; times 0.1 / 1, 30 / 30, 0.5 / 0.5
    assert (w.kl, w.vertices, w.joints) == pytest.approx((0.2, 1e4, 10.0))
    doubled = distillation_weights(0.2, 60, 1.0)
    assert doubled.kl == pytest.approx(2 * w.kl) and doubled.vertices == 2 * w.vertices and doubled.joints == 2 * w.joints
    assert distillation_weights(0.1, 30, 0.5, "paper", dof=20) == DistillationWeights(0.1, 30, 10.0)
    with pytest.raises(InputError, match="unknown loss scale"):
        distillation_weights(0.1, 30, 0.5, "papr")


def test_ewc_penalty_is_zero_at_the_anchor_and_grows_away(dlr):
    model = tiny_model(dlr)
    kin = model.hand.kinematics(dtype=torch.float32)
    samples = tiny_experiences(dlr, 1, 20)[0].samples("train")
    from nicag.losses import model_loss

    model.eval()
    fisher = empirical_fisher(model, lambda k: model_loss(model, kin, samples.points, samples.grasps[k:k + 1],
                                                          samples.object_index[k:k + 1], sample=False).total.sum(), 6)
    assert all(bool((f >= 0).all()) for f in fisher.values()) and sum(float(f.sum()) for f in fisher.values()) > 0
    state = EWCState()
    state.consolidate(model, fisher)
    assert float(state.penalty(model, 0.1)) == 0.0
    values = []
    for step in (1e-3, 1e-3, 1e-3):
        _nudge(model, step)
        values.append(float(state.penalty(model, 0.1)))
    assert 0 < values[0] < values[1] < values[2]
    assert values[1] == pytest.approx(4 * values[0], rel=1e-3)  # quadratic


def test_si_importance_is_never_negative_and_its_penalty_grows_away(dlr):
    strategy = make_strategy("si", tiny_model(dlr), SMALL_TRAIN)
    strategy.train_stream(tiny_stream(dlr, count=2, m=20))
    omega = strategy.si.omega
    assert omega and all(bool((o >= 0).all()) for o in omega.values())
    assert sum(float(o.sum()) for o in omega.values()) > 0
    model = strategy.model
    assert float(strategy.si.penalty(model, 0.5)) == 0.0
    _nudge(model, 1e-3)
    first = float(strategy.si.penalty(model, 0.5))
    _nudge(model, 1e-3)
    assert 0 < first < float(strategy.si.penalty(model, 0.5))


def test_si_path_counts_the_task_gradient_only(dlr):
    """With a huge c the penalty's gradient dwarfs the task's; taking it back out must
    leave the same path as a run whose penalty is zero at that step (both from one state)."""
    model = tiny_model(dlr)
    state = SIState(1e-3)
    params = dict(model.named_parameters())
    state.anchor = {n: p.detach().clone() - 0.01 for n, p in params.items()}
    state.omega = {n: torch.ones_like(p) for n, p in params.items()}
    state.begin_experience(model)
    state.before_step(model)
    c = 1000.0
    task = sum(p.square().sum() for p in model.parameters())  # a stand-in task loss
    penalty = c * sum((state.omega[n] * (p - state.anchor[n]).square()).sum() for n, p in params.items())
    (task + penalty).backward()
    with torch.no_grad():
        for p in model.parameters():
            p.sub_(1e-4 * torch.sign(p.grad))
    state.after_step(model, c)
    expected = {n: -(2 * state._before[n]) * (p.detach() - state._before[n]) for n, p in params.items()}
    for n in params:
        assert torch.allclose(state.path[n], expected[n], rtol=1e-3, atol=1e-9)


def test_ewc_and_si_state_survive_a_checkpoint(dlr):
    for name in ("ewc", "si"):
        strategy = make_strategy(name, tiny_model(dlr), SMALL_TRAIN)
        strategy.train_stream(tiny_stream(dlr, count=2, m=10))
        copy_ = make_strategy(name, copy.deepcopy(strategy.model), SMALL_TRAIN)
        copy_.load_state_dict(strategy.state_dict())
        batch = tiny_experiences(dlr, 1, 10)[0].samples("train")
        _nudge(copy_.model, 1e-3)
        _nudge(strategy.model, 1e-3)
        assert torch.equal(sum(copy_.extra_losses(batch).values()), sum(strategy.extra_losses(batch).values()))


def test_one_call_replay_and_distillation_equals_separate_calls(hand):
    """NI-WL-RM-KD's minibatch (one model call for batch, replayed and distilled grasps)
    gives the terms of the separate calls it replaced, from the same draws, on every hand."""
    from nicag.cl.replay import DISTILL, REPLAY
    from nicag.data.samples import SampleSet

    stream = tiny_stream(hand, 2, 20)
    strategy = make_strategy("ni-wl-rm-kd", tiny_model(hand), SMALL_TRAIN, memory_size=12, seed=3,
                             params={"distill_gate": "none"})  # the gate: tests/test_cl_replay.py
    strategy.train_phase(stream.phase(0))
    strategy.previous = frozen_copy(strategy.model)
    _nudge(strategy.previous, 0.01)
    strategy.model.train()
    batch = tiny_experiences(hand, 2, 20)[1].samples("train").subset(torch.arange(8))
    generator_state = strategy.generator.get_state()
    torch.manual_seed(5)
    fused = strategy.minibatch_losses(batch)
    assert {"current", "replay", "kd_kl", "kd_vertices", "kd_joints"} <= set(fused)

    strategy.generator.set_state(generator_state)
    torch.manual_seed(5)
    retrieved = strategy.retrieve(len(batch))
    replayed = SampleSet.concat([s for use, s in retrieved if use == REPLAY])
    distilled = SampleSet.concat([s for use, s in retrieved if use == DISTILL])
    loss = strategy.batch_loss(SampleSet.concat([batch, replayed]))  # samples z as training does
    separate = {"current": loss[:len(batch)].mean(),
                "replay": strategy.params.lambda_replay * loss[len(batch):].mean(),
                **distillation_loss(strategy.model, strategy.previous, strategy.kinematics, distilled,
                                    strategy.kd_weights())}
    for key, value in separate.items():
        assert float(fused[key]) == pytest.approx(float(value), rel=1e-4, abs=1e-6), key


def test_a_sample_mask_samples_those_rows_and_decodes_the_mean_of_the_rest(dlr):
    model = tiny_model(dlr)
    samples = tiny_experiences(dlr, 1, 20)[0].samples("train").subset(torch.arange(6))
    args = (samples.points, samples.grasps)
    mask = torch.tensor([True, True, True, False, False, False])
    torch.manual_seed(1)
    masked = model(*args, object_index=samples.object_index, sample=mask)
    mean = model(*args, object_index=samples.object_index, sample=False)
    torch.manual_seed(1)
    first = samples.subset(torch.arange(3))
    drawn = model(first.points, first.grasps, object_index=first.object_index, sample=True)
    assert torch.allclose(masked.grasp.theta[3:], mean.grasp.theta[3:])
    assert torch.allclose(masked.grasp.theta[:3], drawn.grasp.theta, atol=1e-6)
    assert not torch.allclose(masked.grasp.theta[:3], mean.grasp.theta[:3])
    with pytest.raises(InputError, match="sample mask"):
        model(*args, object_index=samples.object_index, sample=torch.ones(4, dtype=torch.bool))
