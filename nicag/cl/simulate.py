"""`nicag bench --simulate`: each final model's generated grasps judged in simulation,
on the stream's (seen) objects and on unseen adversarial ones, shaped like the paper's
Tables 4 and 5: the model's own grasps and, beside them, refined grasps (`nicag.refine`:
grasps generated the same way, refined, the lowest in energy kept). The headline success test decides; the paper's literal reading is
reported beside it (nicag.evaluate)."""

from __future__ import annotations

import json
from pathlib import Path

UNSEEN_SEED = 1  # the adversarial objects: the same for every cell and bench


def unseen_objects(count: int):
    from nicag.objects import load_object_set

    return list(load_object_set("adversarial", n=int(count), seed=UNSEEN_SEED)) if count else []


# every split of a cell's simulation: the model's own grasps and refined grasps
# (nicag.refine.refine_drawn) (reported beside them, never instead)
PARTS = ("seen", "unseen", "seen_refined", "unseen_refined")


def simulate_model(model, objects_seen, objects_unseen, n: int, seed: int = 0, parts=PARTS) -> dict:
    """{part: summary for each of `parts`, "per_object": [...]} for one model: on each
    object `n` generated grasps judged as they are ("seen", "unseen") and after
    refinement ("seen_refined", "unseen_refined": `refine_drawn`, n of REFINE_CANDIDATES
    times as many generated grasps kept by their energy after refinement)."""
    from nicag.evaluate import evaluate_grasps, summarize
    from nicag.model.generate import generate_grasps
    from nicag.refine import refine_drawn

    unknown = sorted(set(parts) - set(PARTS))
    if unknown:
        raise ValueError(f"unknown simulation parts {unknown}; parts: {', '.join(PARTS)}")
    hand = model.hand
    out = {"per_object": []}
    for split, objects in (("seen", objects_seen), ("unseen", objects_unseen)):
        wanted = [part for part in (split, f"{split}_refined") if part in parts]
        qualities = {part: [] for part in wanted}
        for k, obj in enumerate(objects if wanted else ()):
            own = generate_grasps(model, obj, n=n, seed=seed)
            for part in wanted:
                grasps = own if part == split else refine_drawn(
                    hand, obj, lambda m: generate_grasps(model, obj, n=m, seed=seed), n, seed=seed + k)
                quality = evaluate_grasps(hand, obj, grasps)
                qualities[part].append(quality)
                out["per_object"].append({"split": part, **quality.to_dict()})
        for part in wanted:
            out[part] = summarize(qualities[part])
    return out


def missing_parts(result: dict) -> tuple:
    """The parts of PARTS that a cell's result has not simulated yet."""
    done = result.get("simulation") or {}
    return tuple(part for part in PARTS if part not in done)


def simulate_cells(dataset, out: Path, results: list[dict], unseen: int, n: int, progress: bool, data_dir=None,
                   workers: int = 1, execution=None) -> list[dict]:
    """Add to every cell result the parts of "simulation" it lacks (kept in the cell's
    folder; a cell simulated before refined grasps were judged gains only those). With
    `data_dir` and workers > 1 (or Ray), one task per cell on the execution backend."""
    from tqdm.auto import tqdm

    todo = [r for r in results if missing_parts(r)]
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
    """Simulate the parts the cell's final model lacks; its result.json gains them under
    "simulation" (`result` is not changed)."""
    from nicag.io import write_text_atomic
    from nicag.model import load_checkpoint

    model = load_checkpoint(folder / "model.pt")
    done = dict(result.get("simulation") or {})
    added = simulate_model(model, seen, others, n, seed=result["cell"]["seed"], parts=missing_parts(result))
    done["per_object"] = done.get("per_object", []) + added.pop("per_object")
    done.update(added)
    write_text_atomic(folder / "result.json", json.dumps(dict(result, simulation=done), indent=1))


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
