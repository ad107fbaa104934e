"""How `generate` ranks its draws: the start check first, the energy within it."""

from __future__ import annotations

import numpy as np
import torch
import trimesh

from model_helpers import TINY, cloud
from nicag.model import GraspCVAE
from nicag.model.physics import START_OVERLAP_LIMIT, draw_scores, hand_body, rank_draws


def test_rank_draws_puts_every_draw_that_passes_the_start_check_first():
    # draws 0-5: energy 1, 5, 3, -2, 0.5, 7; deepest overlap 6, 1, 0, 9, 4, 4.5 mm (limit 4 mm)
    energy = torch.tensor([[1.0, 5.0, 3.0, -2.0, 0.5, 7.0]])
    deepest = torch.tensor([[0.006, 0.001, 0.0, 0.009, 0.004, 0.0045]])
    # passing: 4 (0.5), 2 (3), 1 (5) by energy; then failing by overlap: 5 (4.5 mm), 0 (6), 3 (9)
    assert rank_draws(energy, deepest, limit=0.004).tolist() == [[4, 2, 1, 5, 0, 3]]
    assert rank_draws(energy, None).tolist() == [[3, 4, 0, 2, 1, 5]]  # no field: energy alone
    # rows rank apart; a row with no passing draw goes by overlap alone
    two = rank_draws(torch.tensor([[1.0, 2.0], [1.0, 2.0]]), torch.tensor([[0.01, 0.0], [0.02, 0.01]]), limit=0.004)
    assert two.tolist() == [[1, 0], [1, 0]]
    assert START_OVERLAP_LIMIT == 0.004


def test_generate_keeps_no_draw_inside_the_object_while_one_outside_is_left(dlr):
    """A cylinder's field, the draws' deepest sphere overlaps worked out here from the
    hand's spheres and that field: the kept draws are the passing ones of lowest energy."""
    from nicag.energy.object_field import FieldStack

    torch.manual_seed(0)
    model = GraspCVAE(dlr, TINY).eval()
    fields = FieldStack.from_mesh(trimesh.creation.cylinder(radius=0.04, height=0.15))
    generator = lambda: torch.Generator().manual_seed(5)  # noqa: E731
    every = model.generate(cloud(), 40, generator=generator(), oversample=1)
    kept = model.generate(cloud(), 8, generator=generator(), oversample=5, fields=fields)  # the same 40 codes
    kin = dlr.kinematics(dtype=torch.float32)
    body = hand_body(dlr)
    centres = body.sphere_centres(kin.link_poses_tensor(every.theta, wrist=every))
    deepest = (body.sphere_radius - fields.distance(centres, torch.zeros(40, dtype=torch.long))).clamp(min=0).amax(-1)
    passing = deepest <= START_OVERLAP_LIMIT
    assert 0 < int(passing.sum()) < 40, "the case needs draws on both sides of the limit"
    energy, scored_deepest = draw_scores(model, every[None], cloud()[None], fields)
    assert torch.allclose(scored_deepest[0], deepest, atol=1e-6)
    chosen = [int((every.theta - row).abs().sum(-1).argmin()) for row in kept.theta]
    assert chosen == sorted(chosen) and len(set(chosen)) == 8
    left = [k for k in range(40) if k not in chosen]
    if int(passing.sum()) >= 8:
        assert bool(passing[chosen].all())
        outside_left = [k for k in left if passing[k]]
        if outside_left:
            assert float(energy[0, chosen].max()) <= float(energy[0, outside_left].min()) + 1e-5
    else:
        assert bool(passing[[k for k in left]].logical_not().all())  # every passing draw kept
        failing_kept = [k for k in chosen if not passing[k]]
        assert float(deepest[failing_kept].max()) <= float(deepest[[k for k in left]].min()) + 1e-6
    assert np.isfinite(energy.numpy()).all()
