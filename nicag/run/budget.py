"""The refinement budget of a run: which number of refinement steps its judging keeps.

Every judging refines each object's grasps with each of the preset's numbers of steps
(`RunPreset.refine_choices`); the run keeps the number at which its refined grasps held
most often above random wrists refined the same way, on the objects it trained on
(`choose_budget`), and every figure of the run, the unseen objects' included, is then read
at that number (`refined_at`).
"""

from __future__ import annotations


def refined_at(judged: dict, steps: int | None) -> dict:
    """The judged objects with "refined" set to the grasps refined `steps` steps (where
    they were refined that many; unchanged otherwise, and for steps None)."""
    if steps is None:
        return judged
    out = {}
    for name, quality in judged.items():
        by_steps = (quality or {}).get("refined_by_steps") or {}
        out[name] = {**quality, "refined": by_steps[str(steps)]} if str(steps) in by_steps else quality
    return out


def budget_rates(judged: dict, names: list[str]) -> dict[str, float]:
    """Each number of refinement steps tried (as text) and the mean success rate of its refined grasps on `names`."""
    tried = [((judged.get(n) or {}).get("refined_by_steps") or {}) for n in names]
    if not tried or not all(t.keys() == tried[0].keys() for t in tried):  # older runs: one budget, not recorded
        return {}
    return {steps: sum(t[steps]["success_rate"] for t in tried) / len(tried) for steps in tried[0]}


def choose_budget(judged_seen: dict, default: int, baseline: dict | None = None) -> int | None:
    """The number of refinement steps the run keeps, from its seen objects' refined grasps
    and random wrists refined the same way on them (`baseline`, the run's floor; where it
    lacks a budget, the model's rates decide alone): nicag.refine.choose_refine_steps.
    None when the grasps were refined with one number only."""
    from nicag.refine import choose_refine_steps

    names = list(judged_seen)
    tried = [judged_seen[n].get("refined_by_steps") or {} for n in names]
    if not tried or len(tried[0]) < 2:
        return None
    held = {int(steps): [t[steps]["success_rate"] for t in tried] for steps in tried[0]}
    floors = [((baseline or {}).get(n) or {}).get("refined_by_steps") or {} for n in names]
    floor = None
    if all(f.keys() == tried[0].keys() for f in floors):
        floor = {int(steps): [f[steps]["success_rate"] for f in floors] for steps in tried[0]}
    return choose_refine_steps(held, default=default, floor=floor)
