"""The memory buffer and its policies, on real sample sets and a real (tiny) model."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import stats

from cl_helpers import (HAND_LOSS, SMALL_TRAIN, tagged_samples, tags, tiny_experiences, tiny_model,
                        with_known_scores)
from nicag.cl import strategy_class
from nicag.cl.memory import (STRONG, WEAK, MemoryBuffer, diverse_strongly_learned, interval_pick,
                             per_sample_loss, rainbow_select, reservoir_update, uncertainty_scores,
                             weakly_learned)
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


def test_weakly_learned_are_the_highest_losses_and_the_interval_spans_the_range():
    loss = torch.tensor([0.1, 2.3, 0.7, 3.0, 0.36, 1.2, 0.05, 1.6], dtype=torch.float64)
    assert weakly_learned(loss, 3).tolist() == [3, 1, 7]  # most weakly learned first
    rest = torch.tensor([0, 2, 4, 5, 6])  # losses 0.1, 0.7, 0.36, 1.2, 0.05
    picked = diverse_strongly_learned(loss, rest, 3)
    # ascending loss: 6 (0.05), 0 (0.1), 4 (0.36), 2 (0.7), 5 (1.2); interval 5/3: positions 0, 1, 3
    assert picked.tolist() == [6, 0, 2]
    spread = interval_pick(torch.arange(100), 10)
    assert spread.tolist() == list(range(0, 100, 10))


def test_learnability_ties_are_broken_by_loss_not_pool_position():
    """exp(-L) is 0 in float64 for every L here: ranked on it, the weak half would be the
    first pool items. Ranked on L, it is the largest losses, in order."""
    from nicag.losses import learnability

    loss = torch.tensor([760.0, 5.0, 750.0, 2.0, 1000.0, 3.0, 800.0, 900.0], dtype=torch.float64)
    assert bool((learnability(loss)[[0, 2, 4, 6, 7]] == 0).all())  # the underflow guarded against
    assert weakly_learned(loss, 3).tolist() == [4, 7, 6]
    rest = torch.tensor([0, 1, 2, 3, 5])  # 760, 5, 750, 2, 3
    assert diverse_strongly_learned(loss, rest, 5).tolist() == [3, 5, 1, 2, 0]
    with pytest.raises(InputError, match="NaN"):
        weakly_learned(torch.tensor([1.0, float("nan")]), 1)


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
    # the reported L and the wrist terms, in the same sample order, make up the total
    paper = per_sample_loss(model, kin, shuffled, SMALL_TRAIN.weights, part="paper")
    wrist = per_sample_loss(model, kin, shuffled, SMALL_TRAIN.weights, part="wrist")
    assert bool((wrist > 0).all()) and torch.allclose(paper + wrist, loss, rtol=1e-5)
    with pytest.raises(InputError, match="unknown loss part 'papr'"):
        per_sample_loss(model, kin, shuffled, SMALL_TRAIN.weights, part="papr")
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




# The memory each policy keeps of the hand-built pool (cl_helpers.hand_pool: losses
# 5 750 2 760 7 800 | 3 900 1 4 1000 6, uncertainties .9 .1 .5 .3 .7 .2 | .8 .6 .4 .05 .35 .15;
# objects a = items 0-5, b = 6-11) in a buffer of 8, worked out by hand:
# - weakly learned (the 4 highest losses): 10 (1000), 7 (900), 5 (800), 3 (760). Ranked on
#   exp(-L) they would be 1 3 5 7, the first of the five zeros in pool order.
# - the rest in ascending loss: 8 (1), 2 (2), 6 (3), 9 (4), 0 (5), 11 (6), 4 (7), 1 (750);
#   the diverse strong half takes positions 0 2 4 6 (interval 8 / 4): 8 6 0 4.
# - NI-WL keeps the 8 highest losses: 10 7 5 3 1 4 11 0.
# - rainbow over the rest, two per object: a's rest 0 1 2 4 by uncertainty is 1 2 4 0, taken
#   at positions 0 2: 1 4; b's rest 6 8 9 11 is 9 11 8 6: 9 8.
# - ER-RM, four per object over the whole pool at positions 0 1 3 4 (interval 6 / 4):
#   a by uncertainty 1 5 3 2 4 0: 1 5 2 4; b 9 11 10 8 7 6: 9 11 8 7.
KEPT_BY_HAND = {
    "ni-wl": ([10, 7, 5, 3, 1, 4, 11, 0], []),
    "ni-wl-rm-kd": ([10, 7, 5, 3], [8, 6, 0, 4]),
    "ni-wl-rm": ([10, 7, 5, 3], [1, 4, 9, 8]),
    "er-rm": ([1, 5, 2, 4, 9, 11, 8, 7], []),
}


@pytest.mark.parametrize("name", sorted(KEPT_BY_HAND))
def test_each_memory_policy_keeps_the_items_worked_out_by_hand(dlr, name):
    strategy = with_known_scores(strategy_class(name))(tiny_model(dlr), SMALL_TRAIN, memory_size=8)
    strategy.update_memory()
    memory = strategy.memory
    weak, strong = KEPT_BY_HAND[name]
    assert tags(memory.samples(memory.part_index(WEAK))) == weak
    assert tags(memory.samples(memory.part_index(STRONG))) == strong if strong else len(memory.part_index(STRONG)) == 0
    if name != "er-rm":  # the NI memories keep each grasp's loss as its score
        assert memory.score.tolist() == HAND_LOSS[weak + strong].tolist()


def test_ni_wl_rd_uniform_half_is_drawn_from_the_rest_of_the_pool(dlr):
    strategy = with_known_scores(strategy_class("ni-wl-rd"))(tiny_model(dlr), SMALL_TRAIN, memory_size=8,
                                                             params={"random_half": "uniform_each_update"})
    strategy.update_memory()
    memory = strategy.memory
    assert tags(memory.samples(memory.part_index(WEAK))) == [10, 7, 5, 3]
    strong = tags(memory.samples(memory.part_index(STRONG)))
    assert len(set(strong)) == 4 and set(strong) <= {0, 1, 2, 4, 6, 8, 9, 11}


def test_ni_wl_rd_reservoir_half_holds_each_stream_grasp_with_probability_half_capacity_over_seen(dlr):
    """4 experiences of 20 grasps through NI-WL-RD's buffer of 10, 200 times: each grasp's
    count in the random half is binomial(200, 5 / 80) (a chi-square test over the 80 must
    not reject); the weak half is the 5 highest losses of the pool outside it. Drawn
    uniformly at each update instead, the first experience keeps far fewer."""
    losses = torch.rand(80, generator=torch.Generator().manual_seed(7), dtype=torch.float64) * 100
    experiences = [tagged_samples(20, first_tag=20 * k, seed=k) for k in range(4)]
    counts = {mode: np.zeros(80) for mode in ("reservoir", "uniform_each_update")}
    trials = 200
    for mode, count in counts.items():
        cls = with_known_scores(strategy_class("ni-wl-rd"))

        class Stream(cls):
            def current_pool(self):
                k = self.experience_index
                return self.memory.pool_with(experiences[k], f"test/o{k}", k)

        strategy = Stream(tiny_model(dlr), SMALL_TRAIN, memory_size=10, params={"random_half": mode})
        strategy.known_loss = losses
        for trial in range(trials):
            strategy.memory = type(strategy.memory)(10)
            strategy.generator.manual_seed(trial)
            for k in range(4):
                strategy.experience_index = k
                if trial == 0:
                    pool = strategy.current_pool()
                strategy.update_memory()
                random_half = strategy.memory.grasps.theta[strategy.memory.part == STRONG, 0].round().long()
                if trial == 0:
                    weak = tags(strategy.memory.samples(strategy.memory.part_index(WEAK)))
                    outside = set(tags(pool.samples)) - set(random_half.tolist())
                    others = sorted(outside, key=lambda t: -float(losses[t]))
                    assert weak == others[:5] and len(random_half) == 5
            count[random_half.numpy()] += 1
    expected = trials * 5 / 80
    statistic = ((counts["reservoir"] - expected) ** 2 / expected).sum()
    assert stats.chi2.sf(statistic, 79) > 1e-3
    first = counts["uniform_each_update"][:20].mean()
    assert first < 0.3 * expected, first  # later objects dominate a draw made afresh at each update
