"""Refinement that chooses: `refine_grasps(keep=k)` and `refine_drawn` on real grasps."""

import pytest
import torch

from nicag.errors import InputError


def _deep_and_clear(dlr, obj):
    """Four random wrists facing a 5 cm sphere from outside, and the same four moved 5 cm
    toward its centre: the first four barely touch it, the last four sit deep inside."""
    from nicag.evaluate import random_wrist_grasps
    from nicag.grasp import Grasp

    clear = random_wrist_grasps(dlr, obj, 4, seed=3)
    deep = Grasp(clear.t - clear.t / clear.t.norm(dim=-1, keepdim=True) * 0.05, clear.q, clear.theta)
    return Grasp(torch.cat([deep.t, clear.t]), torch.cat([deep.q, clear.q]), torch.cat([deep.theta, clear.theta]))


def test_keep_returns_the_lowest_energy_refined_grasps_and_they_are_the_clear_ones(dlr):
    """Two refinement steps cannot bring a hand out from 5 cm inside a sphere, so the four
    grasps of lowest energy are the four that started outside it. Judged by FCL (the
    contact evaluator), not by the energy that chose them."""
    from nicag.contact import ContactEvaluator
    from nicag.objects import load_object
    from nicag.refine import refine_grasps

    obj = load_object("household/sphere_00")
    grasps = _deep_and_clear(dlr, obj)
    every = refine_grasps(dlr, obj, grasps, steps=2, seed=1)
    kept = refine_grasps(dlr, obj, grasps, steps=2, seed=1, keep=4)
    assert len(kept) == 4
    depth = ContactEvaluator(dlr, obj).penetration_depth(every)
    assert depth[:4].min() > depth[4:].max() + 0.01, depth  # the set-up holds: deep ones are deeper
    # each kept grasp is one of the four refined clear ones, none repeated
    rows = [int(torch.cdist(kept.t[i:i + 1], every.t).argmin()) for i in range(4)]
    assert sorted(rows) == [4, 5, 6, 7], rows
    assert torch.allclose(kept.t, every.t[rows]) and torch.allclose(kept.theta, every.theta[rows])


def test_refine_drawn_draws_candidates_times_n_and_keeps_n(dlr):
    from nicag.evaluate import random_wrist_grasps
    from nicag.objects import load_object
    from nicag.refine import refine_drawn

    obj = load_object("household/sphere_00")
    asked = []

    def draw(m):
        asked.append(m)
        return random_wrist_grasps(dlr, obj, m, seed=5)

    out = refine_drawn(dlr, obj, draw, 3, candidates=4, steps=2, seed=0)
    assert asked == [12] and len(out) == 3
    same = refine_drawn(dlr, obj, draw, 3, candidates=1, steps=2, seed=0)
    assert asked == [12, 3] and len(same) == 3
    with pytest.raises(InputError, match="candidates"):
        refine_drawn(dlr, obj, draw, 3, candidates=0)


def test_keep_outside_the_grasps_given_is_refused(dlr):
    from nicag.evaluate import random_wrist_grasps
    from nicag.objects import load_object
    from nicag.refine import refine_grasps

    obj = load_object("household/sphere_00")
    grasps = random_wrist_grasps(dlr, obj, 3, seed=1)
    for bad in (0, 4, True, 1.5):
        with pytest.raises(InputError, match="keep"):
            refine_grasps(dlr, obj, grasps, steps=2, keep=bad)
