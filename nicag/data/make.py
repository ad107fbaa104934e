"""Make a dataset: synthesize grasps object after object, in processes, resumably.

Objects are taken in the set's order; each is synthesized in a worker process (or a Ray
task), and results are committed in that same order: the experience file is written
atomically, then the manifest. An object with fewer than `min_grasps` grasps is recorded
as skipped. The run stops when `objects_limit` objects are kept or the set runs out, and
with a DatasetError naming the commonest rejection reasons when the first
`give_up_after_empty` objects all give no grasp at all (a hand that cannot grasp). A
killed run, started again with the same settings, continues after the last committed
object; a finished dataset is left as it is. The result does not depend on the number of
workers: each object has its own seed, and commits follow the set's order.
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from nicag.data.errors import DatasetError
from nicag.data.experience import DEFAULT_POINTS, SPLITS, GraspExperience, object_seed
from nicag.data.optimize import OptimizeConfig
from nicag.data.synthesis import SynthesisConfig, _jsonable
from nicag.errors import InputError
from nicag.folder_lock import holds_folder
from nicag.objects.household import DEFAULT_COUNT as HOUSEHOLD_COUNT

# objects in a row, from the start, that give no grasp before a run gives up on the hand
GIVE_UP_AFTER_EMPTY = 3

# the default synthesizer: under the six-direction success test, sample and close finds too
# few grasps for the quick preset's budget (benchmarks/README.md, "Grasp synthesis")
SYNTHESIZER = "optimize"


@dataclass(frozen=True)
class DataPreset:
    """Sizes of a dataset run. objects_limit: experiences in the stream; grasps: grasps per
    object; min_grasps: fewer and the object is skipped; set_size: objects a procedural
    set is made with (room for skipped ones); workers: processes (None: every core)."""

    name: str
    objects_limit: int
    grasps: int
    min_grasps: int
    set_size: int | None
    workers: int | None
    points: int = DEFAULT_POINTS
    synthesis: SynthesisConfig = field(default_factory=SynthesisConfig)  # for sample_and_close
    optimize: OptimizeConfig = field(default_factory=OptimizeConfig)  # for optimize

    def config_for(self, synthesizer: str, factory=None):
        """The preset's config of a synthesizer by name (another plugin: its own defaults, or None)."""
        if synthesizer == "sample_and_close":
            return self.synthesis
        if synthesizer == "optimize":
            return self.optimize
        config_class = getattr(factory, "config_class", None)
        return config_class() if config_class is not None else None


PRESETS = {
    # minutes on a 2-core CPU: 12 household objects x 100 grasps under the six-direction
    # test (a held grasp simulates ~0.2 CPU-s, so 200 per object did not fit 15 minutes);
    # objects the hand cannot enclose are judged out of reach after one batch of 128 poses.
    # set_size is the household set's own default, so `nicag objects list household` shows
    # the very set the stream is drawn from
    "quick": DataPreset("quick", objects_limit=12, grasps=100, min_grasps=100, set_size=HOUSEHOLD_COUNT, workers=None,
                        synthesis=SynthesisConfig(max_attempts=4000, give_up_after=500),
                        optimize=OptimizeConfig(max_attempts=1024, give_up_after=128)),
    # the paper's scale: 278 objects, about a million grasps; every core, or a Ray cluster
    "paper": DataPreset("paper", objects_limit=278, grasps=3600, min_grasps=1000, set_size=400, workers=None,
                        synthesis=SynthesisConfig(max_attempts=200000, give_up_after=5000),
                        optimize=OptimizeConfig(max_attempts=50000, give_up_after=2048)),
}


def resolve_preset(preset: str | DataPreset) -> DataPreset:
    """A DataPreset by name ('quick', 'paper') or as given."""
    if isinstance(preset, DataPreset):
        return preset
    if preset not in PRESETS:
        raise InputError(f"unknown preset {preset!r}; presets: {', '.join(PRESETS)}")
    return PRESETS[preset]


# ---- the work of one object (runs in a worker) ------------------------------------------------
@dataclass
class _Task:
    index: int
    name: str
    hand: Any  # HandSpec: workers need no plugin registry
    source: Any  # (set name, params) or a GraspObject
    synthesizer: str  # a name in the nicag.synthesizers group
    config: Any  # that synthesizer's config
    grasps: int
    required: int
    seed: int
    points: int


def _object_of(task: _Task):
    if isinstance(task.source, tuple):
        from nicag.objects import load_object_set

        set_name, params = task.source
        return load_object_set(set_name, **params)[task.name]
    return task.source


def _run_task(task: _Task, queue=None) -> tuple[int, GraspExperience, dict]:
    from nicag import plugins

    obj = _object_of(task)
    synthesizer = plugins.load(plugins.SYNTHESIZERS, task.synthesizer)(task.hand, task.config)
    last = [0]

    def report(found: int, attempts: int) -> None:
        if queue is not None and found != last[0]:
            queue.put((task.index, found - last[0]))
            last[0] = found

    result = synthesizer.synthesize(obj, task.grasps, seed=task.seed, progress=False, callback=report,
                                    required=task.required)
    experience = GraspExperience.from_synthesis(obj, result, points=task.points, seed=task.seed)
    figures = {"attempts": result.attempts, "simulated": result.simulated, "seconds": round(result.seconds, 3),
               "acceptance": round(result.acceptance, 6), "stopped": result.stopped, "rejections": result.rejections}
    return task.index, experience, figures


# ---- the run ---------------------------------------------------------------------------------
@holds_folder("out", "log")
def make_dataset(
    out: str | Path,
    hand,
    objects: str | Sequence = "household",
    *,
    preset: str | DataPreset = "quick",
    objects_limit: int | None = None,
    grasps: int | None = None,
    min_grasps: int | None = None,
    workers: int | None = None,
    seed: int = 0,
    points: int | None = None,
    object_params: Mapping[str, Any] | None = None,
    synthesis=None,
    synthesizer: str | None = None,
    execution=None,
    progress: bool = True,
    stop_after: int | None = None,
    log: Callable[[str], None] | None = None,
    restart: bool = False,
    give_up_after_empty: int | None = GIVE_UP_AFTER_EMPTY,
):
    """Make (or finish) the dataset in folder `out` and return it as a GraspDataset.

    hand: a Hand, HandSpec or registered name. objects: an object-set name (made with
    `object_params`, and with n = the preset's set_size when the set takes `n` and none is
    given) or a sequence of GraspObjects. Unset sizes come from the preset. seed: the base
    seed (each object's seed is `object_seed(name, seed)`; the stream order is shuffled
    with it). stop_after: commit at most this many objects in this call, then return (the
    dataset stays incomplete and a later call continues). execution: where the objects'
    tasks run (nicag.execution: None or "local" for processes, "ray" or an
    ExecutionConfig for Ray); workers: processes, or Ray tasks in flight (None: every
    core, or every CPU of the Ray cluster). A task whose worker dies is run again; the
    dataset is the same on every backend. The folder records its job (nicag.jobs):
    other settings or objects are refused naming the difference, unless `restart`, which
    deletes the folder and starts over. When the first `give_up_after_empty` objects all
    give no grasp (None or 0: never), the run stops with a DatasetError listing the
    commonest rejection reasons and what to check; what was committed is kept. The run
    holds `out` while it runs (nicag.folder_lock): a second job on it is refused
    (FolderInUseError) naming this one.
    """
    from nicag.data.storage import (GraspDataset, experience_file_name, new_manifest, read_manifest,
                                    write_experience, write_manifest, OBJECTS_DIR, MANIFEST)
    from nicag.hand import load_hand

    say = log or (lambda message: None)
    p = resolve_preset(preset)
    hand = load_hand(hand)
    hand.approach  # a hand without a usable approach direction fails here, not in every worker
    if give_up_after_empty is not None and (isinstance(give_up_after_empty, bool) or
                                            not isinstance(give_up_after_empty, int) or give_up_after_empty < 0):
        raise InputError(f"give_up_after_empty must be a non-negative integer or None, got {give_up_after_empty!r}")
    limit = _positive(p.objects_limit if objects_limit is None else objects_limit, "objects_limit")
    per_object = _positive(p.grasps if grasps is None else grasps, "grasps")
    minimum = min(per_object, _positive(p.min_grasps if min_grasps is None else min_grasps, "min_grasps"))
    n_points = _positive(p.points if points is None else points, "points")
    from nicag.execution import available_config

    execution = available_config(execution)
    workers = p.workers if workers is None else workers
    workers = None if workers is None and execution.backend == "ray" else _workers(workers)
    name = SYNTHESIZER if synthesizer is None else synthesizer
    config = _synthesis_config(p, name, synthesis)
    sim_config = config.sim_config() if hasattr(config, "sim_config") else _default_sim()
    names, sources, set_record = _objects(objects, object_params, p.set_size)

    recipe = _jsonable({"objects": set_record, "objects_limit": limit, "grasps": per_object,
                        "min_grasps": minimum, "points": n_points, "seed": int(seed),
                        "synthesizer": name, "synthesis": config.to_dict() if hasattr(config, "to_dict") else None,
                        # the success test the grasps passed: a folder made under another is not continued
                        "success_test": sim_config.success_test()})
    sim = _jsonable(dataclasses.asdict(sim_config))
    out = Path(out)
    from nicag.jobs import claim_folder

    claim = claim_folder(out, _job(hand, recipe, sources), restart=restart,
                         adopt=lambda folder: _adopt(folder, hand, recipe))
    if claim.resuming and (out / MANIFEST).is_file():
        manifest = read_manifest(out)
        if manifest.get("complete"):
            say(f"{out}: complete, nothing to do")
            return GraspDataset(out)
    else:
        manifest = new_manifest(hand, "nicag data make", recipe, sim, n_points)
        manifest["stream_seed"] = int(seed)
        with claim.writing():
            write_manifest(out, manifest)

    done = {e["name"] for e in manifest["experiences"]} | {s["name"] for s in manifest["skipped"]}
    pending = [k for k, name in enumerate(names) if name not in done]
    kept = len(manifest["experiences"])
    taken = {e["file"] for e in manifest["experiences"]}
    tasks = [_Task(k, names[k], hand.spec, sources[k], name, config, per_object, max(1, minimum),
                   object_seed(names[k], seed), n_points)
             for k in pending]
    if kept and tasks:
        say(f"{out}: resuming at object {len(done) + 1} of {len(names)} ({kept} of {limit} kept so far)")

    def give_up_if_empty() -> None:
        if give_up_after_empty and tasks and _nothing_yet(manifest, give_up_after_empty):
            raise DatasetError(_nothing_found(out, hand, manifest["skipped"][:give_up_after_empty]))

    give_up_if_empty()  # a resumed run that had already given up

    from tqdm.auto import tqdm

    bar = tqdm(total=limit * per_object, initial=kept * per_object, desc="grasps", unit="grasp",
               disable=not progress, dynamic_ncols=True)
    start, found_now = time.perf_counter(), [0]

    def on_grasps(count: int) -> None:
        found_now[0] += count
        bar.update(count)
        rate = found_now[0] / max(time.perf_counter() - start, 1e-9)
        bar.set_postfix(objects=f"{kept}/{limit}", rate=f"{rate:.1f} grasps/s")

    committed = 0

    def commit(experience: GraspExperience, figures: dict, seed_: int) -> None:
        nonlocal kept, committed
        name = experience.name
        if len(experience) >= minimum:
            file = f"{OBJECTS_DIR}/{experience_file_name(name, taken)}"
            taken.add(file.split('/', 1)[1])
            digest, size = write_experience(out / file, experience)
            counts = {s: int((experience.split == k).sum()) for k, s in enumerate(SPLITS)}
            manifest["experiences"].append({"name": name, "file": file, "sha256": digest, "bytes": size,
                                            "grasps": len(experience), "splits": counts, "seed": seed_, **figures})
            kept += 1
            say(f"{name}: {len(experience)} grasps ({figures['acceptance']:.1%} of {figures['attempts']} candidates)")
        else:
            on_grasps(-len(experience))  # the bar counts grasps that will be in the dataset
            manifest["skipped"].append({"name": name, "seed": seed_, "grasps": len(experience),
                                        "reason": f"{len(experience)} grasps, fewer than {minimum}", **figures})
            reasons = _top_rejections([figures])
            say(f"{name}: skipped, {len(experience)} grasps in {figures['attempts']} candidates"
                + (f" (most rejected for: {reasons})" if reasons and not len(experience) else ""))
        committed += 1
        manifest["order"] = _stream_order([e["name"] for e in manifest["experiences"]], seed)
        manifest["complete"] = kept >= limit
        write_manifest(out, manifest)
        give_up_if_empty()

    from nicag.execution import make_backend, set_single_thread

    try:
        with make_backend(execution, workers, set_single_thread) as backend:
            _run_tasks(backend, tasks, commit, on_grasps,
                       lambda: kept >= limit or (stop_after is not None and committed >= stop_after),
                       lambda outstanding: kept + outstanding < limit)
    finally:
        bar.close()
    if (stop_after is None or committed < stop_after) and not manifest["complete"]:
        manifest["complete"] = True  # the set ran out before the limit
        write_manifest(out, manifest)
        if kept < limit:
            say(f"{out}: the object set gave only {kept} of {limit} objects with {minimum} grasps")
    return GraspDataset(out)


def _run_tasks(backend, tasks, commit, on_grasps, finished, may_start) -> None:
    """Run tasks on `backend` (nicag.execution), committing results in the set's order.

    Work starts only while it can be needed (never more than the limit can use), and a
    result is committed once, whichever worker (or retry of a lost one) produced it.
    """
    from concurrent.futures import FIRST_COMPLETED, wait

    todo = list(tasks)
    running, ready = {}, {}
    next_commit = 0
    with backend.channel(lambda item: on_grasps(item[1])) as progress:
        while True:
            while (todo and len(running) < backend.parallel and may_start(len(running) + len(ready))
                   and not finished()):
                task = todo.pop(0)
                running[backend.submit(_run_task, task, progress.sender)] = task
            if not running and not ready:
                return
            done, _ = wait(running, timeout=0.5, return_when=FIRST_COMPLETED)
            progress.pump()
            for future in done:
                ready[running.pop(future).index] = future
            # commit in the set's order
            while next_commit < len(tasks) and tasks[next_commit].index in ready:
                task = tasks[next_commit]
                _, experience, figures = ready.pop(task.index).result()
                commit(experience, figures, task.seed)
                next_commit += 1
                if finished():
                    for future in running:
                        future.cancel()
                    return


# ---- helpers ---------------------------------------------------------------------------------
def _nothing_yet(manifest: dict, count: int) -> bool:
    """True when nothing is kept and the first `count` objects committed gave no grasp."""
    skipped = manifest["skipped"]
    return (not manifest["experiences"] and len(skipped) >= count
            and all(int(s.get("grasps", 0)) == 0 for s in skipped[:count]))


def _top_rejections(records, top: int = 3) -> str:
    """"reason (count), ..." of the commonest rejections over synthesis records."""
    totals: dict[str, int] = {}
    for record in records:
        for reason, count in (record.get("rejections") or {}).items():
            totals[reason] = totals.get(reason, 0) + int(count)
    ranked = sorted(totals.items(), key=lambda item: (-item[1], item[0]))[:top]
    return ", ".join(f"{reason} ({count})" for reason, count in ranked)


def _nothing_found(out: Path, hand, skipped: list) -> str:
    """The one-line reason a run gives up on a hand that grasped none of the first objects."""
    attempts = sum(int(s.get("attempts", 0)) for s in skipped)
    names = ", ".join(s["name"] for s in skipped)
    reasons = _top_rejections(skipped) or "none recorded"
    approach = ", ".join(f"{v:.2f}" for v in hand.approach)
    return (f"{out}: hand {hand.spec.name!r} found no grasp on the first {len(skipped)} objects ({names}) in "
            f"{attempts} candidates; most rejected for: {reasons}. Check the hand's approach direction (now "
            f"({approach}) in its base frame; set metadata palm_normal if it does not point from the palm toward "
            f"a grasped object), its joint limits and closed configuration, and that the objects are sizes its "
            f"fingers can close around")


def synthesis_config(preset: str | DataPreset = "quick", synthesizer: str = "optimize",
                     changes: Mapping[str, Any] | None = None):
    """The config `nicag data make` runs `synthesizer` with under `preset`, some of its
    fields changed (`--set FIELD=VALUE`); an unknown field is refused by name."""
    config = _synthesis_config(resolve_preset(preset), synthesizer, None)
    if not changes:
        return config
    if config is None:
        raise InputError(f"synthesizer {synthesizer!r} declares no config class to change")
    return config.replace(**dict(changes))


def _synthesis_config(preset: DataPreset, name: str, synthesis):
    """The config `name` runs with: the preset's, the class defaults changed by a dict, or the one given."""
    from nicag import plugins

    if not isinstance(name, str):
        raise InputError(f"synthesizer must be a name, got {name!r}")
    factory = plugins.load(plugins.SYNTHESIZERS, name)  # an unknown name lists the available ones
    base = preset.config_for(name, factory)
    if synthesis is None or not isinstance(synthesis, Mapping):
        return base if synthesis is None else synthesis
    if base is None:
        raise InputError(f"synthesizer {name!r} declares no config class; pass its config object")
    return type(base).from_dict(dict(synthesis))


def _default_sim():
    """The success test of a synthesizer whose config names none."""
    from nicag.sim import SimConfig

    return SimConfig()


def _positive(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InputError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _workers(value) -> int:
    if value is None:
        return max(1, os.cpu_count() or 1)
    return _positive(value, "workers")


def _objects(objects, params, set_size) -> tuple[list[str], list, Any]:
    """(names, per-object sources for the workers, the recipe's record of the objects)."""
    if isinstance(objects, str):
        import inspect

        from nicag import plugins
        from nicag.objects import load_object_set

        params = dict(params or {})
        factory = plugins.load(plugins.OBJECT_SETS, objects)
        try:
            takes_n = "n" in inspect.signature(factory).parameters
        except (TypeError, ValueError):
            takes_n = False
        if takes_n and "n" not in params and set_size is not None:
            params["n"] = int(set_size)
        names = load_object_set(objects, **params).names()
        if objects == "folder":  # meshes in other units are refused before anything is written
            from nicag.objects.folder import check_folder_sizes

            check_folder_sizes(**params)
        return names, [(objects, params)] * len(names), {"set": objects, "params": params}
    from nicag.objects import as_object

    items = [as_object(o) for o in objects]
    names = [o.name for o in items]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise InputError(f"objects must have distinct names; repeated: {', '.join(repeated)}")
    return names, items, {"names": names}


def _stream_order(names: list[str], seed: int) -> list[str]:
    import numpy as np

    permutation = np.random.default_rng([int(seed), 2]).permutation(len(names))
    return [names[k] for k in permutation]


def _job(hand, recipe: dict, sources):
    """The job a dataset folder records: hand and recipe as options; the meshes of a folder
    set, or of the objects given, as input by their digest."""
    from nicag.checksum import folder_digest, sha256_bytes
    from nicag.data.storage import hand_record
    from nicag.jobs import Job, input_record
    from nicag.objects.folder import MESH_SUFFIXES

    record, inputs = recipe["objects"], {}
    path = (record.get("params") or {}).get("path") if "set" in record else None
    if path is not None and Path(path).is_dir():
        inputs["objects"] = input_record(path, folder_digest(path, MESH_SUFFIXES))
    elif "names" in record:
        meshes = b"".join(o.mesh.vertices.tobytes() + o.mesh.faces.tobytes() for o in sources)
        inputs["objects"] = {"path": None, "sha256": sha256_bytes(meshes)}
    return Job("nicag data make", inputs, {"hand": _jsonable(hand_record(hand)), **recipe})


def _adopt(folder: Path, hand, recipe: dict) -> bool:
    """A dataset made before folders recorded their job continues when its recipe agrees."""
    from nicag.data.storage import MANIFEST, read_manifest

    if not (folder / MANIFEST).is_file():
        return False
    manifest = read_manifest(folder)
    if manifest.get("created_by") != "nicag data make":
        return False
    _check_same_recipe(folder, manifest, hand, recipe)
    return True


def _check_same_recipe(out: Path, manifest: dict, hand, recipe: dict) -> None:
    from nicag.data.storage import hand_record

    if manifest.get("hand") != _jsonable(hand_record(hand)):
        raise DatasetError(f"{out}: holds grasps of hand {manifest.get('hand', {}).get('name')!r}, not "
                           f"{hand.spec.name!r}; choose another folder")
    old = manifest.get("recipe", {})
    differ = sorted(k for k in set(old) | set(recipe) if old.get(k) != recipe.get(k))
    if differ:
        raise DatasetError(f"{out}: was made with other settings ({', '.join(differ)} differ); "
                           "continue it with the same settings or choose another folder")


def estimate_grasps(preset: str | DataPreset) -> int:
    """Grasps a preset aims at (objects x grasps per object)."""
    p = resolve_preset(preset)
    return p.objects_limit * p.grasps

