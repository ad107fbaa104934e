"""Retrieval, replay and distillation of the replay strategies: the shares of a minibatch's
retrieval, what lambda_replay weighs, the teacher, the distillation gate and the weights
of the distillation terms, each against numbers worked out by hand or an independent path."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from cl_helpers import SMALL_TRAIN, hand_pool, tagged_samples, tags, tiny_experiences, tiny_model, tiny_stream
from nicag.cl import make_strategy
from nicag.cl.distill import distillation_loss, frozen_copy
from nicag.cl.memory import STRONG, WEAK, per_sample_loss
from nicag.cl.replay import DISTILL, REPLAY
from nicag.errors import InputError


def _with_hand_memory(strategy, parts):
    """The strategy's buffer holding the 12 grasps of `hand_pool()` with `parts` (by tag)."""
    strategy.memory = type(strategy.memory)(12)
    strategy.memory.keep(hand_pool(), torch.arange(12), part=torch.as_tensor(parts))
    return strategy


TWO_PARTS = [WEAK] * 6 + [STRONG] * 6  # tags 0-5 weakly, 6-11 strongly learned


@pytest.mark.parametrize("name, uses", [("ni-wl-rm-kd", [REPLAY, DISTILL]), ("ni-wl-rd", [REPLAY, REPLAY]),
                                        ("ni-wl-rm", [REPLAY, REPLAY])])
def test_a_two_part_memory_gives_half_the_retrieval_from_each_part(dlr, name, uses):
    strategy = _with_hand_memory(make_strategy(name, tiny_model(dlr), SMALL_TRAIN, memory_size=12), TWO_PARTS)
    for count, sizes in ((8, [4, 4]), (7, [4, 3]), (12, [6, 6])):
        retrieved, union = strategy.retrieve_parts(count)
        assert [use for use, _ in retrieved] == uses
        assert [len(rows) for _, rows in retrieved] == sizes
        weak, strong = (tags(union.subset(rows)) for _, rows in retrieved)
        assert set(weak) <= set(range(6)) and set(strong) <= set(range(6, 12))
        assert len(set(weak)) == len(weak) and len(set(strong)) == len(strong)  # no repeats where the part has enough


@pytest.mark.parametrize("name", ["er", "er-rm", "ni-wl"])
def test_a_one_part_memory_gives_the_whole_retrieval(dlr, name):
    strategy = _with_hand_memory(make_strategy(name, tiny_model(dlr), SMALL_TRAIN, memory_size=12), [WEAK] * 12)
    retrieved, union = strategy.retrieve_parts(7)
    assert [(use, len(rows)) for use, rows in retrieved] == [(REPLAY, 7)]
    assert len(set(tags(union))) == 7


def test_distilled_copies_are_turned_as_distill_augmentation_says(dlr):
    """The replayed half is turned about all axes; the distilled half about z only
    ("vertical": the wrists keep their height), not at all ("upright": the wrists are as
    stored), or about all axes ("so3")."""
    stored = hand_pool().samples.grasps.t
    for copies in ("vertical", "upright", "so3"):
        strategy = make_strategy("ni-wl-rm-kd", tiny_model(dlr), SMALL_TRAIN, memory_size=12,
                                 params={"distill_augmentation": copies})
        _with_hand_memory(strategy, TWO_PARTS)
        retrieved, union = strategy.retrieve_parts(12)
        for use, rows in retrieved:
            picked = union.subset(rows)
            t, original = picked.grasps.t.double(), stored[tags(picked)].double()
            kind = "so3" if use == REPLAY else copies
            radius_kept = torch.allclose(t.norm(dim=-1), original.norm(dim=-1), atol=1e-5)
            height_kept = torch.allclose(t[:, 2], original[:, 2], atol=1e-5)
            unchanged = torch.allclose(t, original, atol=1e-6)
            assert radius_kept, (copies, use)
            assert unchanged == (kind == "upright"), (copies, use)
            assert height_kept == (kind in ("upright", "vertical")), (copies, use)


@pytest.mark.parametrize("name", ["ni-wl-rm-kd", "ni-wl-rm", "er-rm"])
def test_replayed_copies_are_turned_as_replay_augmentation_says(dlr, name):
    stored = hand_pool().samples.grasps.t
    for copies in ("vertical", "upright", "so3"):
        strategy = make_strategy(name, tiny_model(dlr), SMALL_TRAIN, memory_size=12,
                                 params={"replay_augmentation": copies})
        _with_hand_memory(strategy, TWO_PARTS if name != "er-rm" else [WEAK] * 12)
        retrieved, union = strategy.retrieve_parts(12)
        replayed = [union.subset(rows) for use, rows in retrieved if use == REPLAY]
        assert replayed
        for picked in replayed:
            t, original = picked.grasps.t.double(), stored[tags(picked)].double()
            assert torch.allclose(t.norm(dim=-1), original.norm(dim=-1), atol=1e-5), (name, copies)
            assert torch.allclose(t, original, atol=1e-6) == (copies == "upright"), (name, copies)
            assert torch.allclose(t[:, 2], original[:, 2], atol=1e-5) == (copies != "so3"), (name, copies)


def test_lambda_replay_weighs_the_replayed_rows_only(dlr):
    """The same step at lambda_replay 0.5 and 2: the current and distillation terms are
    equal, the replay term four times larger; for ER too."""
    for name, extra in (("er", {}), ("ni-wl-rm-kd", {"distill_gate": "none"}), ("ni-wl-rm-kd", {})):
        model = tiny_model(dlr)
        terms = []
        for lam in (0.5, 2.0):
            strategy = make_strategy(name, copy.deepcopy(model), SMALL_TRAIN, memory_size=12, seed=1,
                                     params={"lambda_replay": lam, **extra})
            _with_hand_memory(strategy, TWO_PARTS if name != "er" else [WEAK] * 12)
            strategy.previous = frozen_copy(tiny_model(dlr, seed=3))
            torch.manual_seed(0)
            terms.append(strategy.minibatch_losses(tagged_samples(8, seed=5)))
        low, high = terms
        assert set(low) == set(high) and "replay" in low
        for key in low:
            ratio = 4.0 if key == "replay" else 1.0
            expected = ratio * float(low[key].detach())
            assert float(high[key].detach()) == pytest.approx(expected, rel=1e-5), (name, extra, key)


def test_no_distillation_at_the_first_experience_and_the_teacher_is_the_model_the_last_one_ended_with(dlr):
    strategy = make_strategy("ni-wl-rm-kd", tiny_model(dlr), SMALL_TRAIN, memory_size=8)
    ends, seen = [], []
    strategy.on("after_experience", lambda s: ends.append({k: v.clone() for k, v in s.model.state_dict().items()}))

    def check(s):
        seen.append((s.experience_index, set(s.losses)))
        if s.experience_index == 0:
            assert s.previous is None
        else:
            teacher = s.previous.state_dict()
            assert all(torch.equal(teacher[k], ends[-1][k]) for k in teacher)
            assert not any(p.requires_grad for p in s.previous.parameters())

    strategy.on("after_minibatch", check)
    strategy.train_stream(tiny_stream(dlr, count=3, m=20))
    kd = {"kd_kl", "kd_vertices", "kd_joints"}
    assert {i for i, _ in seen} == {0, 1, 2}
    assert all(not (keys & kd) for i, keys in seen if i == 0)
    assert all(kd <= keys and "replay" in keys for i, keys in seen if i > 0)
    # the teacher at experience 2 is experience 1's model, not experience 0's
    assert any(not torch.equal(ends[0][k], ends[1][k]) for k in ends[0])


def _strong_only_step(dlr, gate):
    """A step whose retrieval is all distilled: a buffer of 12 strong grasps of one object,
    a teacher and a student of different random weights, nothing augmented."""
    student, teacher = tiny_model(dlr, seed=0), tiny_model(dlr, seed=1)
    strategy = make_strategy("ni-wl-rm-kd", student, SMALL_TRAIN, memory_size=12, seed=2,
                             params={"distill_gate": gate, "augment": False})
    samples = tiny_experiences(dlr, 1, 40)[0].samples("train").subset(torch.arange(12))
    strategy.memory.keep(strategy.memory.pool_with(samples, "test/o0", 0), torch.arange(12),
                         part=torch.full((12,), STRONG))
    strategy.previous = frozen_copy(teacher)
    strategy.model.eval()
    state = strategy.generator.get_state()
    torch.manual_seed(0)
    batch = tiny_experiences(dlr, 2, 20)[1].samples("train").subset(torch.arange(8))
    terms = {key: value.detach() for key, value in strategy.minibatch_losses(batch).items()}
    strategy.generator.set_state(state)
    [(use, rows)], union = strategy.retrieve_parts(8)  # the step's own draw again
    assert use == DISTILL
    return strategy, terms, union.subset(rows)


def test_the_gate_distils_where_the_teacher_is_better_and_replays_the_rest(dlr):
    """Per-row losses of teacher and student from nicag's evaluation path (not the step's
    one pass) say which rows the teacher explains better: those are distilled, the rest
    replayed with lambda_replay at their posterior-mean loss."""
    strategy, terms, retrieved = _strong_only_step(dlr, "teacher_better")
    kinematics, weights = strategy.kinematics, strategy.config.weights
    student_loss = per_sample_loss(strategy.model, kinematics, retrieved, weights)
    teacher_loss = per_sample_loss(strategy.previous, kinematics, retrieved, weights)
    expected = teacher_loss < student_loss
    assert 0 < int(expected.sum()) < len(expected), "the case needs rows of both kinds"
    assert strategy.last_distilled.tolist() == expected.tolist()
    replayed = student_loss[~expected].mean() * strategy.params.lambda_replay
    assert float(terms["replay"]) == pytest.approx(float(replayed), rel=1e-4)
    kd = distillation_loss(strategy.model, strategy.previous, kinematics,
                           retrieved.subset(torch.nonzero(expected).flatten()), strategy.kd_weights())
    for key, value in kd.items():
        assert float(terms[key]) == pytest.approx(float(value.detach()), rel=1e-4), key


def test_without_the_gate_every_strong_row_is_distilled_and_none_replayed(dlr):
    strategy, terms, retrieved = _strong_only_step(dlr, "none")
    assert bool(strategy.last_distilled.all()) and "replay" not in terms
    kd = distillation_loss(strategy.model, strategy.previous, strategy.kinematics, retrieved, strategy.kd_weights())
    for key, value in kd.items():
        assert float(terms[key]) == pytest.approx(float(value.detach()), rel=1e-4), key


def test_the_gate_sends_ties_to_replay():
    """The teacher must explain a row strictly better (student losses 3, 1, 2 against the
    teacher's 1, 1, 2.5: only the first row); without the gate every row is distilled."""
    from nicag.cl.replay import ReplayStrategy

    student = torch.tensor([3.0, 1.0, 2.0])
    assert ReplayStrategy.distill_rows(torch.tensor([1.0, 1.0, 2.5]), student).tolist() == [True, False, False]
    assert ReplayStrategy.distill_rows(None, student).tolist() == [True, True, True]


def test_distillation_terms_equal_numbers_worked_out_by_hand(dlr):
    """Two rows, a 2-d code, three surface points, three joints, with Table 1's weights as
    printed in the paper's units (kl 0.1, vertices 30 per (10 cm)^2 = 3000 per m^2, joints
    0.5 per radian summed): KL(N(1, 1) || N(0, 1)) = 0.5 and KL(N(0, 1) || N(0, e^2)) =
    (2 + e^-2 - 1) / 2; the squared point displacements 1e-4 (every point of row 0) and
    4e-4 (one point of row 1 of three); the joint errors 0.1 + 0.2 + 0.3 and 0.6."""
    from nicag.cl.distill import distillation_terms
    from nicag.grasp import Grasp
    from nicag.model.cvae import ModelOutput

    def output(mu, logvar, theta):
        theta = torch.tensor(theta)
        grasp = Grasp(torch.zeros(2, 3), torch.tensor([[1.0, 0, 0, 0]] * 2), theta)
        return ModelOutput(grasp, torch.eye(3).expand(2, 3, 3), torch.tensor(mu), torch.tensor(logvar))

    new = output([[1.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    old = output([[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 2.0]], [[0.1, -0.2, 0.3], [0.0, 0.0, 0.6]])
    v_new = torch.zeros(2, 3, 3)
    v_old = torch.zeros(2, 3, 3)
    v_old[0, :, 0] = 0.01
    v_old[1, 0, 1] = 0.02
    strategy = make_strategy("ni-wl-rm-kd", tiny_model(dlr), SMALL_TRAIN, memory_size=4)
    weights = strategy.kd_weights()
    assert (weights.kl, weights.vertices, weights.joints) == (0.1, 3000.0, 0.5)
    terms = distillation_terms(new, old, None, weights, surface_points=(v_new, v_old))
    kl = np.mean([0.5, (2 + np.exp(-2) - 1) / 2])
    vertices = np.mean([1e-4, 4e-4 / 3])
    joints = np.mean([0.6, 0.6])
    assert float(terms["kd_kl"]) == pytest.approx(0.1 * kl, rel=1e-6)
    assert float(terms["kd_vertices"]) == pytest.approx(3000 * vertices, rel=1e-5)
    assert float(terms["kd_joints"]) == pytest.approx(0.5 * joints, rel=1e-6)
    literal = make_strategy("ni-wl-rm-kd", tiny_model(dlr), SMALL_TRAIN, memory_size=4,
                            params={"loss_scale": "si"}).kd_weights()
    assert (literal.kl, literal.vertices, literal.joints) == (0.1, 30.0, 0.5)


def test_bad_gate_and_copies_and_random_half_are_named(dlr):
    for name, field, value in (("ni-wl-rm-kd", "distill_gate", "sometimes"),
                               ("ni-wl-rm-kd", "distill_augmentation", "tilted"),
                               ("ni-wl-rd", "random_half", "reservior"),
                               ("ni-wl-rd", "replay_augmentation", "sideways"),
                               ("ni-wl-rm-kd", "replay_augmentation", "tilted"),
                               ("er-rm", "replay_augmentation", "so2")):
        with pytest.raises(InputError, match=f"{field} must be one of .*{value}"):
            make_strategy(name, tiny_model(dlr), SMALL_TRAIN, memory_size=4, params={field: value})
