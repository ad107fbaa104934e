"""The memory buffer and its policies, on real sample sets and a real (tiny) model."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import stats

from cl_helpers import SMALL_TRAIN, tiny_experiences, tiny_model, tiny_stream
from nicag.cl import make_strategy
from nicag.cl.memory import (STRONG, WEAK, MemoryBuffer, diverse_strongly_learned, interval_pick,
                             learnability_scores, per_sample_loss, rainbow_select, reservoir_update,
                             uncertainty_scores, weakly_learned)
from nicag.errors import InputError


def test_reservoir_keeps_each_grasp_with_probability_capacity_over_seen(dlr):
    """200 grasps in 4 experiences through a buffer of 20, 400 times: each grasp's count of
    keeps is binomial(400, 20 / 200); a chi-square test over all 200 must not reject."""
    experiences = [e.samples("train") for e in tiny_experiences(dlr, count=4, m=84)]
    seen = sum(len(s) for s in experiences)
    capacity, trials = 20, 400
    counts = np.zeros(seen)
    for trial in range(trials):
        buffer = MemoryBuffer(capacity)
        generator = torch.Generator().manual_seed(trial)
        for k, samples in enumerate(experiences):
            # tag every grasp by its position in the stream, in its first joint
            tagged = samples.subset(torch.arange(len(samples)))
            offset = sum(len(s) for s in experiences[:k])
            tagged.grasps.theta[:, 0] = torch.arange(offset, offset + len(samples), dtype=torch.float32)
            reservoir_update(buffer, tagged, f"o{k}", k, generator)
        assert len(buffer) == capacity and buffer.seen == seen
        counts[buffer.grasps.theta[:, 0].long().numpy()] += 1
    expected = trials * capacity / seen
    statistic = ((counts - expected) ** 2 / expected).sum()
    assert stats.chi2.sf(statistic, seen - 1) > 1e-3
    assert abs(counts.mean() - expected) < 1e-9  # every trial keeps exactly capacity


def test_weakly_learned_are_the_lowest_learnability_and_the_interval_spans_the_range():
    learnability = torch.tensor([0.9, 0.1, 0.5, 0.05, 0.7, 0.3, 0.95, 0.2])
    assert sorted(weakly_learned(learnability, 3).tolist()) == [1, 3, 7]
    rest = torch.tensor([0, 2, 4, 5, 6])  # learnability 0.9, 0.5, 0.7, 0.3, 0.95
    picked = diverse_strongly_learned(learnability, rest, 3)
    # descending: 6 (0.95), 0 (0.9), 4 (0.7), 2 (0.5), 5 (0.3); interval 5/3: positions 0, 1, 3
    assert picked.tolist() == [6, 0, 2]
    spread = interval_pick(torch.arange(100), 10)
    assert spread.tolist() == list(range(0, 100, 10))


def test_rainbow_takes_every_object_evenly_across_its_uncertainty_range():
    uncertainty = torch.cat([torch.arange(40.0), torch.arange(10.0)])
    groups = torch.cat([torch.zeros(40, dtype=torch.long), torch.ones(10, dtype=torch.long)])
    chosen = rainbow_select(uncertainty, groups, 8, torch.Generator().manual_seed(0))
    first = sorted(uncertainty[chosen[groups[chosen] == 0]].tolist())
    assert first == [0, 10, 20, 30]  # from least to most uncertain, not the top four
    assert (groups[chosen] == 1).sum() == 4 and len(torch.unique(chosen)) == 8


def test_rainbow_fills_slots_a_small_group_leaves_at_random():
    uncertainty = torch.arange(12.0)
    groups = torch.tensor([0] * 10 + [1] * 2)
    chosen = rainbow_select(uncertainty, groups, 8, torch.Generator().manual_seed(0))
    assert len(chosen) == 8 and len(torch.unique(chosen)) == 8 and set(chosen[10 <= chosen].tolist()) == {10, 11}


def test_scores_are_batched_in_the_samples_order_and_uncertainty_is_a_spread(dlr):
    model = tiny_model(dlr)
    model.eval()
    kin = model.hand.kinematics(dtype=torch.float32)
    sets = [e.samples("train") for e in tiny_experiences(dlr, count=3, m=20)]
    from nicag.data.samples import SampleSet

    pool = SampleSet.concat([sets[2], sets[0], sets[1]])
    shuffled = pool.subset(torch.randperm(len(pool), generator=torch.Generator().manual_seed(1)))
    loss = per_sample_loss(model, kin, shuffled, SMALL_TRAIN.weights)
    one_by_one = torch.cat([per_sample_loss(model, kin, shuffled.subset(torch.tensor([k])), SMALL_TRAIN.weights)
                            for k in range(len(shuffled))])
    assert torch.allclose(loss, one_by_one, rtol=1e-4, atol=1e-3)
    assert torch.allclose(learnability_scores(model, kin, shuffled, SMALL_TRAIN.weights), torch.exp(-loss.double()))
    spread = uncertainty_scores(model, kin, shuffled, SMALL_TRAIN.weights, torch.Generator().manual_seed(0), 4)
    assert spread.shape == (len(shuffled),) and bool((spread > 0).all())


def test_the_buffer_round_trips_and_refuses_what_does_not_fit(dlr):
    buffer = MemoryBuffer(8)
    samples = tiny_experiences(dlr, count=1, m=30)[0].samples("train")
    pool = buffer.pool_with(samples, "o0", 0)
    buffer.keep(pool, torch.arange(8), part=torch.tensor([WEAK] * 4 + [STRONG] * 4), score=torch.rand(8))
    copy = MemoryBuffer(8)
    copy.load_state_dict(buffer.state_dict())
    assert torch.equal(copy.samples().grasps.theta, buffer.samples().grasps.theta)
    assert len(copy.part_index(STRONG)) == 4
    with pytest.raises(InputError, match="do not fit"):
        buffer.keep(pool, torch.arange(9))
    with pytest.raises(InputError, match="positive"):
        MemoryBuffer(0)


def test_ni_memory_holds_the_weakest_half_and_a_diverse_strong_half(dlr):
    """After each experience NI-WL-RM-KD's weak half are the pool's lowest-learnability
    grasps under the model just trained (recomputed here independently)."""
    stream = tiny_stream(dlr, count=3, m=30)
    strategy = make_strategy("ni-wl-rm-kd", tiny_model(dlr), SMALL_TRAIN, memory_size=10)
    checks = []

    def check(s):
        pool = s.memory.pool_with(s.view.train(), s.view.name, s.experience_index)
        s.model.eval()
        learn = learnability_scores(s.model, s.kinematics, pool.samples, s.config.weights)
        checks.append((pool, learn))

    strategy.on("before_experience", lambda s: None)
    strategy.add_plugin(type("Snoop", (), {"after_epoch": lambda self, s: None})())
    original = strategy.update_memory

    def wrapped():
        check(strategy)
        original()
        pool, learn = checks[-1]
        weak = strategy.memory.part_index(WEAK)
        strong = strategy.memory.part_index(STRONG)
        assert len(weak) == 5 and len(strong) == 5
        kept_weak = strategy.memory.score[weak]
        threshold = torch.sort(learn).values[4]
        assert bool((kept_weak <= threshold + 1e-12).all())
        assert float(strategy.memory.score[strong].min()) >= float(threshold) - 1e-12

    strategy.update_memory = wrapped
    strategy.train_stream(stream)
    assert len(checks) == 3
    assert set(strategy.memory.experience.tolist()) <= {0, 1, 2}
