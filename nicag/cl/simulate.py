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


def simulate_cells(dataset, out: Path, results: list[dict], unseen: int, n: int, progress: bool, data_dir=None,
                   workers: int = 1, execution=None) -> list[dict]:
    """Add "simulation" to every cell result that lacks it (kept in the cell's folder).
    With `data_dir` and workers > 1 (or Ray), one task per cell on the execution backend."""
    from tqdm.auto import tqdm

    todo = [r for r in results if "simulation" not in r]
    if not todo:
        return results
    bar = tqdm(total=len(todo), desc="simulate", unit="model", disable=not progress, dynamic_ncols=True)
    try:
        from nicag.execution import execution_config

        local = execution_config(execution).backend == "local"
        if data_dir is None or (local and ((workers or 1) <= 1 or len(todo) <= 1)):
            seen = [dataset.experience(name).object() for name in dataset.order]
            others = unseen_objects(unseen)
            for result in todo:
                _simulate_cell(seen, others, out / "cells" / result["key"], result, n)
                bar.update(1)
        else:
            _simulate_parallel(data_dir, out, todo, unseen, n, workers, execution, bar)
    finally:
        bar.close()
    return [json.loads((out / "cells" / r["key"] / "result.json").read_text()) for r in results]


def _simulate_cell(seen, others, folder: Path, result: dict, n: int) -> None:
    """Simulate the cell's final model; its result.json gains "simulation" (`result` is not changed)."""
    from nicag.io import write_text_atomic
    from nicag.model import load_checkpoint

    model = load_checkpoint(folder / "model.pt")
    result = dict(result, simulation=simulate_model(model, seen, others, n, seed=result["cell"]["seed"]))
    write_text_atomic(folder / "result.json", json.dumps(result, indent=1))


def _simulate_task(data_dir: str, out: str, key: str, unseen: int, n: int) -> str:
    from nicag.data.storage import open_dataset

    dataset = open_dataset(data_dir)
    folder = Path(out) / "cells" / key
    result = json.loads((folder / "result.json").read_text())
    seen = [dataset.experience(name).object() for name in dataset.order]
    _simulate_cell(seen, unseen_objects(unseen), folder, result, n)
    return key


def _simulate_parallel(data_dir, out: Path, todo: list[dict], unseen: int, n: int, workers, execution, bar) -> None:
    from concurrent.futures import as_completed

    from nicag.execution import make_backend, set_single_thread

    workers = None if workers is None else min(workers, len(todo))
    data, folder = str(Path(data_dir).resolve()), str(Path(out).resolve())  # absolute: Ray workers start elsewhere
    with make_backend(execution, workers, initializer=set_single_thread) as backend:
        futures = [backend.submit(_simulate_task, data, folder, r["key"], unseen, n) for r in todo]
        for future in as_completed(futures):
            bar.set_postfix_str(f"{future.result()} simulated")
            bar.update(1)
