"""EWC, SI and the distillation loss: zero at their anchor, growing away from it."""

from __future__ import annotations

import copy

import pytest
import torch

from cl_helpers import SMALL_TRAIN, tiny_experiences, tiny_model, tiny_stream
from nicag.cl import make_strategy
import nicag
from nicag.cl.distill import (DistillationWeights, distillation_loss, distillation_terms, distillation_weights,
                              frozen_copy)
from nicag.cl.regularizers import EWCState, SIState, empirical_fisher, ewc_fisher
from nicag.errors import InputError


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


def test_distillation_weights_are_table_1_as_printed_in_the_papers_units():
    # lambda_v 30 per (10 cm)^2 is 3000 per m^2; lambda_kl and lambda_theta per nat and radian
    assert distillation_weights(0.1, 30, 0.5) == DistillationWeights(0.1, 3000.0, 0.5)
    # the literal SI reading: 30 per m^2
    assert distillation_weights(0.1, 30, 0.5, "si") == DistillationWeights(0.1, 30.0, 0.5)
    with pytest.raises(InputError, match="unknown loss scale 'nicag'"):
        distillation_weights(0.1, 30, 0.5, "nicag")


def test_distillation_terms_worked_by_hand(dlr):
    """Outputs that differ by a 1 cm wrist shift: kd_vertices 3000 x (0.01 m)^2 = 0.3 and
    nothing else; by 0.1 rad on every joint (kd_vertices then depends on the fingers'
    pose, not checked): kd_joints 0.5 x 20 x 0.1 = 1.0; and N(1, 1) against N(0, 1) in 4
    dimensions: kd_kl 0.1 x 2 = 0.2."""
    from types import SimpleNamespace

    from model_helpers import random_grasps

    kin = dlr.kinematics(dtype=torch.float64)
    grasp = random_grasps(dlr, 3, dtype=torch.float64)
    moved = nicag.Grasp(grasp.t + torch.tensor([0.01, 0.0, 0.0], dtype=torch.float64), grasp.q, grasp.theta)
    zeros, ones = torch.zeros(3, 4, dtype=torch.float64), torch.ones(3, 4, dtype=torch.float64)
    old = SimpleNamespace(grasp=grasp, mu=zeros, logvar=zeros)
    shifted = distillation_terms(SimpleNamespace(grasp=moved, mu=zeros, logvar=zeros), old, kin,
                                 distillation_weights(0.1, 30, 0.5))
    assert float(shifted["kd_vertices"]) == pytest.approx(0.3, rel=1e-9)  # 3000 x (0.01 m)^2
    assert float(shifted["kd_joints"]) == 0.0 and float(shifted["kd_kl"]) == 0.0
    bent = nicag.Grasp(grasp.t, grasp.q, grasp.theta + 0.1)
    terms = distillation_terms(SimpleNamespace(grasp=bent, mu=ones, logvar=zeros), old, kin,
                               distillation_weights(0.1, 30, 0.5))
    assert float(terms["kd_joints"]) == pytest.approx(1.0, rel=1e-9)
    assert float(terms["kd_kl"]) == pytest.approx(0.2, rel=1e-9)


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
    strategy = make_strategy("si", tiny_model(dlr), SMALL_TRAIN, params={"path_from": "experience"})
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


# ---- EWC and SI on a two-parameter linear model, against numbers worked out by hand ----

def _line(a: float, b: float) -> torch.nn.Linear:
    """y = a x + b: two parameters, weight a and bias b."""
    line = torch.nn.Linear(1, 1)
    with torch.no_grad():
        line.weight.fill_(a)
        line.bias.fill_(b)
    return line


def _ab(tensors: dict) -> tuple[float, float]:
    return float(tensors["weight"].flatten()[0]), float(tensors["bias"].flatten()[0])


# four samples (x, y); at a = 1, b = 0 the residuals a x + b - y are 1, 1, -1, -2, so each
# squared loss's gradient (2 r x, 2 r) is (2, 2), (4, 2), (0, -2), (-4, -4)
X = torch.tensor([[1.0], [2.0], [0.0], [1.0]])
Y = torch.tensor([0.0, 1.0, 1.0, 3.0])


def _squared_loss(line):
    return lambda rows: (line(X[rows]).flatten() - Y[rows]).square()


def test_ewc_fisher_per_sample_and_minibatch_by_hand():
    line = _line(1.0, 0.0)
    # per sample: the mean of the squares, a: (4 + 16 + 0 + 16) / 4 = 9, b: (4 + 4 + 4 + 16) / 4 = 7
    assert _ab(ewc_fisher(line, _squared_loss(line), 4, "per_sample")) == pytest.approx((9.0, 7.0))
    # minibatches {0, 1}, {2, 3}: mean gradients (3, 2) and (-2, -3), squared (9, 4) and (4, 9): mean 6.5, 6.5
    assert _ab(ewc_fisher(line, _squared_loss(line), 4, "minibatch", batch_size=2)) == pytest.approx((6.5, 6.5))
    # batches of 3: {0, 1, 2} mean gradient (2, 2/3), {3} (-4, -4): a (4 + 16) / 2 = 10, b (4/9 + 16) / 2 = 74/9
    assert _ab(ewc_fisher(line, _squared_loss(line), 4, "minibatch", batch_size=3)) == pytest.approx((10.0, 74 / 9))
    # a minibatch of one is a sample
    assert _ab(ewc_fisher(line, _squared_loss(line), 4, "minibatch", batch_size=1)) == pytest.approx((9.0, 7.0))
    with pytest.raises(InputError, match="fisher must be one of per_sample, minibatch"):
        ewc_fisher(line, _squared_loss(line), 4, "per_batch")


@pytest.mark.parametrize("fisher, half, expected", [
    # at (a, b) = (1.5, -1) against the anchor (1, 0): (w - w*)^2 = (0.25, 1)
    ("per_sample", True, 0.05 * (9 * 0.25 + 7 * 1)),  # the original: (lambda / 2) sum F (w - w*)^2 = 0.4625
    ("per_sample", False, 0.1 * (9 * 0.25 + 7 * 1)),  # 0.925
    ("minibatch", False, 0.1 * (6.5 * 0.25 + 6.5 * 1)),  # Avalanche: lambda sum F (w - w*)^2 = 0.8125
    ("minibatch", True, 0.05 * (6.5 * 0.25 + 6.5 * 1)),  # 0.40625
])
def test_ewc_penalty_by_hand_for_both_readings(fisher, half, expected):
    line = _line(1.0, 0.0)
    state = EWCState(half=half)
    state.consolidate(line, ewc_fisher(line, _squared_loss(line), 4, fisher, batch_size=2))
    assert float(state.penalty(line, 0.1)) == 0.0
    moved = _line(1.5, -1.0)
    assert float(state.penalty(moved, 0.1)) == pytest.approx(expected)
    # a second experience adds its Fisher (online EWC) and moves the anchor to (1.5, -1)
    state.consolidate(moved, {"weight": torch.ones(1, 1), "bias": torch.ones(1)})
    assert float(state.penalty(_line(1.5, -1.0), 0.1)) == 0.0
    assert _ab(state.fisher) == pytest.approx((10.0, 8.0) if fisher == "per_sample" else (7.5, 7.5))


def _two_step_path(state: SIState, c: float, steps) -> tuple[float, float]:
    """Drive SIState through optimizer steps given as (total gradient, weights after), end
    the experience, and return the path as it stood before."""
    line = _line(0.0, 0.0)
    state.begin_experience(line)
    for (grad_a, grad_b), (a, b) in steps:
        state.before_step(line)
        line.weight.grad = torch.tensor([[grad_a]])
        line.bias.grad = torch.tensor([grad_b])
        with torch.no_grad():
            line.weight.fill_(a)
            line.bias.fill_(b)
        state.after_step(line, c)
    path = _ab(state.path)
    state.end_experience(line)
    return path


# The experience starts at w = (0, 0), which is also the anchor w* of an earlier
# experience with importance Omega = (1, 2); c = 0.5, xi = 0.01.
# Step 1 at w = (0, 0): total gradient (2, -1), to w = (-0.2, 0.1). The penalty's gradient
#   is zero at its anchor, so -g * dw = (0.4, 0.1) for every reading.
# Step 2 at w = (-0.2, 0.1): total gradient (1, 2), to w = (-0.3, 0.2), dw = (-0.1, 0.1).
#   The penalty's gradient there: 2 s c Omega (w - w*) = s * (-0.2, 0.2) with s = 1 (the
#   original) or 1/2 (half). Task gradient = total - penalty's:
#   s = 1: (1.2, 1.8), -g * dw = (0.12, -0.18), path (0.52, -0.08);
#   s = 1/2: (1.1, 1.9), -g * dw = (0.11, -0.19), path (0.51, -0.09);
#   total gradient: -g * dw = (0.1, -0.2), path (0.5, -0.1).
# End: (w_end - w_start)^2 + xi = (0.09, 0.04) + 0.01 = (0.1, 0.05).
STEPS = [((2.0, -1.0), (-0.2, 0.1)), ((1.0, 2.0), (-0.3, 0.2))]


@pytest.mark.parametrize("reading, expected_path, expected_omega", [
    # the original: task gradient, ReLU floor: gain (5.2, -1.6) -> (5.2, 0); Omega (6.2, 2)
    (dict(task_gradient=True, floor=0.0), (0.52, -0.08), (6.2, 2.0)),
    # task gradient, half: gain (5.1, -1.8) -> (5.1, 0); Omega (6.1, 2)
    (dict(task_gradient=True, floor=0.0, half=True), (0.51, -0.09), (6.1, 2.0)),
    # Avalanche: total gradient, no floor: gain (5, -2); Omega (6, 0)
    (dict(task_gradient=False, floor=None), (0.5, -0.1), (6.0, 0.0)),
    # Avalanche's cap on the accumulated importance (here 5.5 instead of its 0.001)
    (dict(task_gradient=False, floor=None, cap=5.5, half=True), (0.5, -0.1), (5.5, 0.0)),
])
def test_si_omega_on_a_two_step_path_by_hand(reading, expected_path, expected_omega):
    state = SIState(0.01, **reading)
    state.anchor = {"weight": torch.zeros(1, 1), "bias": torch.zeros(1)}
    state.omega = {"weight": torch.ones(1, 1), "bias": torch.full((1,), 2.0)}
    state.total = dict(state.omega)
    assert _two_step_path(state, 0.5, STEPS) == pytest.approx(expected_path, abs=1e-6)
    assert _ab(state.omega) == pytest.approx(expected_omega, abs=1e-5)
    assert _ab(state.anchor) == pytest.approx((-0.3, 0.2))
    # the penalty at w = (0, 0) against w* = (-0.3, 0.2): s c sum Omega (w - w*)^2
    s = 0.5 if reading.get("half") else 1.0
    omega_a, omega_b = expected_omega
    assert float(state.penalty(_line(0.0, 0.0), 0.5)) == pytest.approx(s * 0.5 * (omega_a * 0.09 + omega_b * 0.04))


def test_si_floor_and_cap_act_where_they_should():
    """Without an earlier importance (a first experience), the original keeps no negative
    gain and Avalanche's reading keeps it: step 1 then 2 of STEPS give a path of
    (0.5, -0.1) for both gradients, gain (5, -2)."""
    relu = SIState(0.01)
    _two_step_path(relu, 0.5, STEPS)
    assert _ab(relu.omega) == pytest.approx((5.0, 0.0), abs=1e-5)
    bare = SIState(0.01, task_gradient=False, floor=None, cap=0.001)
    _two_step_path(bare, 0.5, STEPS)
    assert _ab(bare.total) == pytest.approx((5.0, -2.0)) and _ab(bare.omega) == pytest.approx((0.001, -2.0), rel=1e-5)


def test_si_path_waits_until_training_leaves_the_mean_grasp(dlr):
    """path_from "learned": with no importance yet, the path begins after the first epoch
    that has left the mean grasp (nicag.train.stalled: the best validation loss under 0.8
    of the mean-grasp baseline, here 12), at the weights of that moment; "experience"
    begins it at the experience's first step."""
    waiting = make_strategy("si", tiny_model(dlr), SMALL_TRAIN)
    literal = make_strategy("si", tiny_model(dlr), SMALL_TRAIN, params={"path_from": "experience"})
    for strategy in (waiting, literal):
        strategy.before_experience()
    assert not waiting.si.on_path and literal.si.on_path
    def record(loss):
        return {"val_total": loss, "val_kl": 0.0, "val_baseline": 12.0}

    waiting.history = [record(13.0)]
    waiting.after_epoch()
    waiting.history.append(record(10.0))
    waiting.after_epoch()
    assert not waiting.si.on_path  # 10 >= 0.8 x 12: still at the mean grasp
    waiting.before_backward()
    waiting.after_update()  # a step before the path begins adds nothing
    _nudge(waiting.model, 1e-3)
    waiting.history.append(record(5.0))
    waiting.after_epoch()
    assert waiting.si.on_path
    assert all(torch.equal(waiting.si.start[n], p.detach()) for n, p in waiting.model.named_parameters())
    waiting.si.end_experience(waiting.model)
    assert waiting.si.omega and not waiting.si.on_path


def test_si_without_a_path_gathers_no_importance_and_adds_no_term(dlr):
    strategy = make_strategy("si", tiny_model(dlr), SMALL_TRAIN)
    strategy.si.end_experience(strategy.model)  # an experience that never left the mean grasp
    assert strategy.si.anchor and not strategy.si.omega
    assert strategy.extra_losses(None) == {}
    assert strategy._path_waits()  # the next experience waits again


def test_regularizer_parameters_are_checked_by_name(dlr):
    for name, params, field in [("ewc", {"fisher": "batch"}, "fisher"), ("ewc", {"half": 1}, "half"),
                                ("ewc", {"lam": -1.0}, "lam"), ("si", {"gradient": "penalty"}, "gradient"),
                                ("si", {"damping": 0.0}, "damping"), ("si", {"floor": "relu"}, "floor"),
                                ("si", {"cap": 0}, "cap"), ("si", {"path_from": "start"}, "path_from")]:
        with pytest.raises(InputError, match=f"^{field} must"):
            make_strategy(name, tiny_model(dlr), SMALL_TRAIN, params=params)


def test_ewc_and_si_state_survive_a_checkpoint(dlr):
    for name, params in (("ewc", None), ("si", {"path_from": "experience"})):
        strategy = make_strategy(name, tiny_model(dlr), SMALL_TRAIN, params=params)
        strategy.train_stream(tiny_stream(dlr, count=2, m=10))
        copy_ = make_strategy(name, copy.deepcopy(strategy.model), SMALL_TRAIN, params=params)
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
