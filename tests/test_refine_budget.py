"""The refinement budget a run keeps: chosen on its seen objects' refined grasps only, by
what they hold above random wrists refined the same way, ties to the preset's number of
steps, and every figure then read at the chosen number."""

from __future__ import annotations

import pytest

from nicag.errors import InputError
from nicag.refine import choose_refine_steps
from nicag.run.budget import budget_rates, choose_budget, refined_at
from nicag.run.presets import RUN_PRESETS


def _quality(rate: float, by_steps: dict[int, float] | None = None) -> dict:
    q = {"success_rate": rate, "n": 20}
    if by_steps:
        q["refined_by_steps"] = {str(s): {"success_rate": r, "n": 20} for s, r in by_steps.items()}
        q["refined"] = q["refined_by_steps"][str(max(by_steps))]
    return q


def test_the_budget_whose_refined_grasps_hold_most_often_is_chosen():
    # means worked by hand: 10 steps (0.6 + 0.8) / 2 = 0.7, 150 steps (0.9 + 0.3) / 2 = 0.6
    assert choose_refine_steps({10: [0.6, 0.8], 150: [0.9, 0.3]}, default=150) == 10
    assert choose_refine_steps({10: [0.6, 0.2], 150: [0.9, 0.3]}, default=150) == 150


def test_a_budget_at_which_random_wrists_hold_as_well_loses_to_one_the_model_earns():
    # the Allegro run's seen figures (benchmarks/README.md): model 75.0% at 10 steps, 78.3% at
    # 150; random wrists refined 6.7% and 28.3%. Above the floor: 68.3 against 50.0 points
    held = {10: [0.55, 0.85, 0.85], 150: [0.65, 0.80, 0.90]}
    floor = {10: [0.0, 0.0, 0.2], 150: [0.3, 0.3, 0.25]}
    assert choose_refine_steps(held, default=150) == 150  # by the held rate alone
    assert choose_refine_steps(held, default=150, floor=floor) == 10
    # the DLR/HIT run's: random wrists never hold, so the held rate decides (83.3% against 78.3%)
    zero = {10: [0.0] * 3, 150: [0.0] * 3}
    assert choose_refine_steps({10: [0.5, 0.9, 0.95], 150: [0.5, 1.0, 1.0]}, default=150, floor=zero) == 150
    with pytest.raises(InputError, match="floor"):
        choose_refine_steps(held, floor={10: [0.0, 0.0, 0.0]})


def test_a_tie_goes_to_the_default_else_to_the_fewest_steps():
    assert choose_refine_steps({10: [0.5, 0.5], 150: [1.0, 0.0]}, default=150) == 150
    assert choose_refine_steps({10: [0.5, 0.5], 150: [1.0, 0.0]}, default=10) == 10
    assert choose_refine_steps({25: [0.5], 10: [0.5], 150: [0.2]}, default=150) == 10


def test_budgets_judged_on_different_objects_are_refused():
    with pytest.raises(InputError, match="same objects"):
        choose_refine_steps({10: [0.5, 0.5], 150: [1.0]})
    with pytest.raises(InputError, match="at least one budget"):
        choose_refine_steps({})


def test_the_unseen_objects_have_no_say_and_are_read_at_the_chosen_budget():
    seen = {"a": _quality(0.2, {10: 0.7, 150: 0.4}), "b": _quality(0.3, {10: 0.6, 150: 0.5})}
    unseen = {"u": _quality(0.1, {10: 0.0, 150: 1.0})}  # would prefer 150 by far
    judged = {**seen, **unseen}
    assert choose_budget(seen, default=150) == 10
    # random wrists refined 150 steps hold nothing, 10 steps hold 0.4: above the floor 150 wins
    # (0.45 against 0.65 - 0.4 = 0.25)
    floor = {n: _quality(0.0, {10: 0.4, 150: 0.0}) for n in ("a", "b", "u")}
    assert choose_budget(seen, default=150, baseline=floor) == 150
    assert choose_budget(seen, default=150, baseline={"a": floor["a"]}) == 10  # no floor for b: held alone
    at_10 = refined_at(judged, 10)
    assert at_10["u"]["refined"]["success_rate"] == 0.0 and at_10["a"]["refined"]["success_rate"] == 0.7
    assert judged["u"]["refined"]["success_rate"] == 1.0  # the judged records themselves are left as they were
    assert budget_rates(judged, ["a", "b"]) == pytest.approx({"10": 0.65, "150": 0.45})


def test_one_budget_only_chooses_nothing_and_changes_nothing():
    seen = {"a": _quality(0.2, {150: 0.7})}
    assert choose_budget(seen, default=150) is None
    assert refined_at(seen, None) is seen


def test_every_preset_that_refines_tries_its_own_number_of_steps():
    for preset in RUN_PRESETS.values():
        choices = preset.refine_choices()
        assert preset.refine_steps in choices and list(choices) == sorted(set(choices))
    assert RUN_PRESETS["quick"].refine_choices() == (10, 150)
