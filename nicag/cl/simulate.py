"""`nicag bench --simulate`: each final model's generated grasps judged in simulation,
on the stream's (seen) objects and on unseen adversarial ones, shaped like the paper's
Tables 4 and 5. The headline success test decides; the paper's literal reading is
reported beside it (nicag.evaluate)."""

from __future__ import annotations

import json
from pathlib import Path

UNSEEN_SEED = 1  # the adversarial objects: the same for every cell and bench


def unseen_objects(count: int):
    from nicag.objects import load_object_set

    return list(load_object_set("adversarial", n=int(count), seed=UNSEEN_SEED)) if count else []


def simulate_model(model, objects_seen, objects_unseen, n: int, seed: int = 0) -> dict:
    """{"seen": summary, "unseen": summary, "per_object": [...]} for one model."""
    from nicag.evaluate import evaluate_grasps, summarize
    from nicag.model.generate import generate_grasps

    hand = model.hand
    out = {"per_object": []}
    for split, objects in (("seen", objects_seen), ("unseen", objects_unseen)):
        qualities = []
        for obj in objects:
            grasps = generate_grasps(model, obj, n=n, seed=seed)
            quality = evaluate_grasps(hand, obj, grasps)
            qualities.append(quality)
            out["per_object"].append({"split": split, **quality.to_dict()})
        out[split] = summarize(qualities)
    return out


def simulate_cells(dataset, out: Path, results: list[dict], unseen: int, n: int, progress: bool) -> list[dict]:
    """Add "simulation" to every cell result that lacks it (kept in the cell's folder)."""
    from tqdm.auto import tqdm

    from nicag.io import write_text_atomic
    from nicag.model import load_checkpoint

    todo = [r for r in results if "simulation" not in r]
    if not todo:
        return results
    seen = [dataset.experience(name).object() for name in dataset.order]
    others = unseen_objects(unseen)
    for result in tqdm(todo, desc="simulate", unit="model", disable=not progress, dynamic_ncols=True):
        folder = out / "cells" / result["key"]
        model = load_checkpoint(folder / "model.pt")
        result["simulation"] = simulate_model(model, seen, others, n, seed=result["cell"]["seed"])
        write_text_atomic(folder / "result.json", json.dumps(result, indent=1))
    return results
