"""The training terms score every grasp a step trains on: a replay strategy's retrieved
grasps as well as the batch's, each in its own object's signed distance field, which the
buffer keeps beside the object's cloud."""

from __future__ import annotations

import pytest
import torch

from cl_helpers import SMALL_TRAIN, tiny_experiences, tiny_model
from nicag.cl import make_strategy
from nicag.cl.memory import MemoryBuffer
from nicag.train import LoopHooks

# fake_experience's object: a 5 x 6 x 7 cm box about the origin of its cloud's frame


def _depth_at_centre(fields, index: int = 0) -> float:
    return float(fields.distance(torch.zeros(1, 1, 3), torch.tensor([index]))[0, 0])


def test_the_buffer_keeps_each_objects_field_and_round_trips_it(dlr):
    experiences = tiny_experiences(dlr, count=1, m=30)
    buffer = MemoryBuffer(8)
    buffer.keep(buffer.pool_with(experiences[0].samples("train"), "o0", 0), torch.arange(8))
    fields = buffer.samples().fields
    assert fields is not None and len(fields) == 1
    # the box's centre lies half its thinnest side (2.5 cm) inside; 10 cm out along x, 7.5 cm outside
    assert _depth_at_centre(fields) == pytest.approx(-0.025, abs=0.002)
    far = float(fields.distance(torch.tensor([[[0.10, 0.0, 0.0]]]), torch.tensor([0]))[0, 0])
    assert far == pytest.approx(0.075, abs=0.002)
    copy = MemoryBuffer(8)
    copy.load_state_dict(buffer.state_dict())
    assert torch.equal(copy.samples().fields.values, fields.values)
    old = {k: v for k, v in buffer.state_dict().items() if k != "fields"}  # a buffer saved before fields were kept
    copy.load_state_dict(old)
    assert copy.samples().fields is None and len(copy.samples()) == 8


@pytest.mark.parametrize("name", ["er", "ni-wl-rm-kd"])
def test_a_replay_step_gives_the_training_terms_its_retrieved_grasps(dlr, name):
    experiences = tiny_experiences(dlr, count=2, m=30)
    strategy = make_strategy(name, tiny_model(dlr), SMALL_TRAIN, memory_size=12, params={"augment": False})
    stored = experiences[0].samples("train")
    strategy.memory.keep(strategy.memory.pool_with(stored, "o0", 0), torch.arange(12),
                         part=torch.tensor([0] * 6 + [1] * 6))
    batch = experiences[1].samples("train").subset(torch.arange(8))
    strategy.minibatch_losses(batch)
    scored = strategy.physics_samples(batch)
    assert len(scored) == 16  # the batch's 8 and |B| = 8 retrieved
    assert torch.equal(scored.grasps.theta[:8], batch.grasps.theta)
    kept = {tuple(row) for row in stored.grasps.theta[:12].tolist()}
    assert all(tuple(row) in kept for row in scored.grasps.theta[8:].tolist())
    assert scored.fields is not None and len(scored.fields) == len(scored.points)
    replayed_cloud = int(scored.object_index[8])
    assert _depth_at_centre(scored.fields, replayed_cloud) == pytest.approx(-0.025, abs=0.002)


def test_without_fields_in_the_buffer_the_terms_score_the_batch_alone(dlr):
    """A buffer saved before fields were kept: the batch keeps its hand-in-object term."""
    experiences = tiny_experiences(dlr, count=2, m=30)
    strategy = make_strategy("er", tiny_model(dlr), SMALL_TRAIN, memory_size=12)
    strategy.memory.keep(strategy.memory.pool_with(experiences[0].samples("train"), "o0", 0), torch.arange(12))
    strategy.memory.fields = {}
    batch = experiences[1].samples("train").subset(torch.arange(8))
    strategy.minibatch_losses(batch)
    assert strategy.physics_samples(batch) is batch


def test_the_training_loop_scores_what_the_strategy_gives(dlr):
    """fit's training terms see physics_samples, not the batch: a strategy whose retrieved
    grasps the loop would otherwise leave out."""
    from nicag.cl.template import _StrategyHooks

    seen = []

    class Recording(_StrategyHooks):
        def physics_samples(self, batch):
            out = super().physics_samples(batch)
            seen.append((len(batch), len(out)))
            return out

    experiences = tiny_experiences(dlr, count=2, m=30)
    strategy = make_strategy("er", tiny_model(dlr), SMALL_TRAIN, memory_size=12)
    strategy.memory.keep(strategy.memory.pool_with(experiences[0].samples("train"), "o0", 0), torch.arange(12))
    from nicag.train import fit

    fit(strategy.model, experiences[1].samples("train"), None, SMALL_TRAIN, generator=strategy.generator,
        hooks=Recording(strategy),
        kinematics=strategy.kinematics)
    assert seen and all(scored == 2 * size for size, scored in seen)
    assert LoopHooks().physics_samples(experiences[1].samples("train")) is not None
