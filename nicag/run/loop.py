"""`nicag run`: the paper's three layers in a closed loop.

Objects arrive one after another. For each: the data layer synthesizes its grasps (an
experience), the algorithm layer's strategy learns it without forgetting the ones before,
and the application layer generates grasps for every object seen so far and for unseen
ones, judges them with the headline success test, and sends each object whose success
rate is below the threshold back to the data layer for fresh grasps (a new experience,
at most `max_requeues` times per object).

The run folder is one job (nicag.jobs). After every experience a sealed checkpoint holds
the model, the strategy's state (buffer, regularizers), every RNG and the run's state
(queue, records, re-queue events); experience data files are written atomically as they
are made. A killed run, started again with resume, continues from its last checkpoint and
ends with the same numbers as an uninterrupted one: synthesis and judging are seeded per
object, training runs on one thread from the restored state.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Callable

import torch

from nicag.errors import InputError
from nicag.folder_lock import folder_contents, holds_folder
from nicag.run.budget import budget_rates, choose_budget, refined_at
from nicag.run.presets import RunPreset, run_preset
from nicag.train import best_record, mean_grasp_reading, stalled

CHECKPOINT_FORMAT = "nicag-run-checkpoint"
CHECKPOINTS = "checkpoints"
DATA = "data"
ROUND_SEED_STRIDE = 1000  # an object's round r draws its grasps from seed + 1000 (r - 1)
DEFAULT_STRATEGY = "ni-wl-rm-kd"
DEFAULT_HAND = "dlr_hit2"


def experience_key(name: str, round_: int) -> str:
    """The stream name of an object's round: its own name first, 'name@2' when it comes back."""
    return name if round_ == 1 else f"{name}@{round_}"


@dataclasses.dataclass
class RunSetup:
    """Everything a run is made from, checked."""

    hand: object
    strategy: str
    objects: list
    unseen: list
    preset: RunPreset
    seed: int
    threshold: float
    max_requeues: int
    workers: int | None  # processes, or Ray tasks in flight (None: every CPU of the Ray cluster)
    dataset: object = None  # a GraspDataset when the data come from --data
    limit: int | None = None  # objects drawn from a set: the first this many that give enough grasps
    execution: object = None  # where synthesis and judging run (nicag.execution); not part of the job

    def options(self) -> dict:
        from nicag import plugins
        from nicag.data.storage import hand_record

        hand = hand_record(self.hand)
        urdf = Path(self.hand.spec.urdf).resolve()
        name = self.hand.spec.name
        registered = name in plugins.names(plugins.HANDS) and Path(plugins.load(plugins.HANDS, name).urdf).resolve()
        if registered != urdf:
            # a hand given as a URDF file (an edited copy of a registered one too): where
            # to find it again (`load_run`)
            hand["urdf"] = str(urdf)
        return {"hand": hand, "strategy": self.strategy, "preset": self.preset.to_dict(),
                "seed": self.seed, "threshold": self.threshold, "max_requeues": self.max_requeues,
                "objects": [o.name for o in self.objects], "objects_kept": self.limit,
                "unseen": [o.name for o in self.unseen]}


def prepare(hand=DEFAULT_HAND, strategy: str = DEFAULT_STRATEGY, objects=None, unseen=None, data=None,
            preset="quick", seed: int = 0, threshold: float | None = None, max_requeues: int | None = None,
            workers: int | None = None, execution=None, mesh_params: dict | None = None) -> RunSetup:
    """Check every input of a run before anything is written (errors name the bad item).

    mesh_params: {"scale": metres per mesh unit, "units": "m"|"cm"|"mm"} for the folders and
    mesh files named in `objects` and `unseen` (see `nicag.objects.size`)."""
    import os

    from nicag import plugins
    from nicag.hand import load_hand
    from nicag.run.inputs import UNSEEN_SEED, resolve_objects

    p = run_preset(preset)
    hand = load_hand(hand)
    plugins.load(plugins.STRATEGIES, strategy)  # an unknown name lists the registered ones
    from nicag.cl.template import strategy_class

    cls = strategy_class(strategy)
    if cls.uses_memory and p.buffer < 2:
        raise InputError(f"strategy {strategy!r} needs a buffer; preset {p.name!r} has {p.buffer}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    threshold = p.threshold if threshold is None else threshold
    if isinstance(threshold, bool) or not isinstance(threshold, (int, float)) or not 0 <= threshold <= 1:
        raise InputError(f"threshold must be a success rate between 0 and 1, got {threshold!r}")
    max_requeues = p.max_requeues if max_requeues is None else max_requeues
    if isinstance(max_requeues, bool) or not isinstance(max_requeues, int) or max_requeues < 0:
        raise InputError(f"max_requeues must be a non-negative integer, got {max_requeues!r}")
    from nicag.execution import available_config

    execution = available_config(execution)
    if workers is None and execution.backend != "ray":
        workers = p.workers or max(1, os.cpu_count() or 1)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise InputError(f"workers must be a positive integer, got {workers!r}")
    dataset = None
    if data is not None:
        from nicag.data.storage import open_dataset

        dataset = open_dataset(data)
        if dataset.hand_name != hand.spec.name:
            raise InputError(f"{data}: a dataset of hand {dataset.hand_name!r}, not of {hand.spec.name!r}")
        if len(dataset) == 0:
            raise InputError(f"{data}: the dataset has no experiences")
        names = dataset.order
        if objects is not None:
            wanted = [str(o) for o in (objects if isinstance(objects, (list, tuple)) else [objects])]
            missing = [n for n in wanted if n not in dataset]
            if missing:
                raise InputError(f"{data}: has no experience of {', '.join(missing)}; it holds {', '.join(names)}")
            names = wanted
        seen = [dataset.experience(n).object() for n in names]
    else:
        seen, limit = resolve_objects(objects, "household", p.objects, "--objects", candidates=True,
                                      mesh_params=mesh_params)
    if isinstance(unseen, int) and not isinstance(unseen, bool):
        others = resolve_objects(None, "adversarial", unseen, "--unseen", {"seed": UNSEEN_SEED}) if unseen else []
    elif unseen in ("none", "0"):
        others = []
    else:
        others = resolve_objects(unseen, "adversarial", p.unseen, "--unseen", {"seed": UNSEEN_SEED},
                                 mesh_params=mesh_params)
    both = sorted({o.name for o in seen} & {o.name for o in others})
    if both:
        raise InputError(f"--unseen: {', '.join(both)} also in the stream; unseen objects are never trained on")
    return RunSetup(hand, strategy, seen, others, p, int(seed), float(threshold), int(max_requeues), workers, dataset,
                    limit if data is None else None, execution)


# ---- the work done in worker processes -----------------------------------------------------------
def _synthesize(task):
    from nicag.data.make import _run_task

    return _run_task(task)


def _judge(hand_spec, model_blob, obj, n: int, seed: int, refine_steps=0, refine_candidates: int = 1) -> dict:
    """The headline test and penetration of n grasps on obj: the model's (model_blob) or,
    with model_blob None, random wrists'; with refine_steps (a number of steps, or a tuple
    of them), also of n refined grasps for each number under "refined_by_steps" (its keys
    the numbers as text) and the first under "refined": `refine_candidates` times as many
    drawn the same way, refined, the n of lowest energy kept (nicag.refine.refine_drawn)."""
    import io

    from nicag.evaluate import evaluate_grasps, random_wrist_grasps
    from nicag.hand import load_hand

    hand = load_hand(hand_spec)
    if model_blob is None:
        def draw(m):
            return random_wrist_grasps(hand, obj, m, seed=seed)
    else:
        from nicag.model import GraspCVAE, ModelConfig
        from nicag.model.generate import generate_grasps

        config, state = model_blob
        with torch.random.fork_rng(devices=[]):  # judging leaves training's RNG as it was
            model = GraspCVAE(hand, ModelConfig.from_dict(config))
        model.load_state_dict(torch.load(io.BytesIO(state), weights_only=True))

        def draw(m):
            return generate_grasps(model, obj, n=m, seed=seed)
    out = evaluate_grasps(hand, obj, draw(n)).to_dict()
    budgets = (refine_steps,) if isinstance(refine_steps, int) else tuple(refine_steps)
    budgets = tuple(b for b in budgets if b)
    if budgets:
        from nicag.refine import refine_drawn

        drawn = draw(n * refine_candidates)  # the same candidates for every budget
        out["refined_by_steps"] = {
            str(steps): evaluate_grasps(hand, obj, refine_drawn(hand, obj, lambda m: drawn, n,
                                                                candidates=refine_candidates, steps=steps,
                                                                seed=seed)).to_dict()
            for steps in budgets}
        out["refined"] = out["refined_by_steps"][str(budgets[0])]
    return out


def verdict(quality: dict) -> float:
    """The success rate an object is judged by: after refinement when there was one."""
    return quality.get("refined", quality)["success_rate"]


# ---- the run -----------------------------------------------------------------------------------------
class ClosedLoop:
    """One run in folder `out` (see the module doc). `run()` does or finishes it."""

    def __init__(self, setup: RunSetup, out: Path, progress: bool = True, say: Callable[[str], None] | None = None):
        self.setup, self.out = setup, Path(out)
        self.progress, self.say = progress, say or (lambda message: None)
        self.hand = setup.hand
        self.state: dict = {}
        self.pool = None
        self._pending: dict = {}  # experience key -> (task, future): synthesis started ahead

    # -- state ------------------------------------------------------------------------------
    def _fresh_state(self) -> dict:
        return {"experiences": [], "queue": [{"object": o.name, "round": 1, "reason": "new object"}
                                             for o in self.setup.objects],
                "skipped": [], "requeues": {}, "events": [], "records": [], "baseline": None, "done": False}

    def _latest_checkpoint(self):
        from nicag.sealed import load_sealed

        files = sorted((self.out / CHECKPOINTS).glob("experience_*.pt"))
        for file in reversed(files):
            return file, load_sealed(file, CHECKPOINT_FORMAT, "run checkpoint")
        return None, None

    # -- the objects and their data ------------------------------------------------------------
    def objects_by_name(self) -> dict:
        return {o.name: o for o in self.setup.objects + self.setup.unseen}

    def _data_index_path(self) -> Path:
        return self.out / DATA / "index.json"

    def _data_index(self) -> dict:
        path = self._data_index_path()
        return json.loads(path.read_text()) if path.is_file() else {}

    def _round_seed(self, name: str, round_: int) -> int:
        from nicag.data.experience import object_seed

        return object_seed(name, self.setup.seed + ROUND_SEED_STRIDE * (round_ - 1))

    def ensure_data(self, items: list[dict], limit: int | None = None) -> list[dict]:
        """Make the experience data of queue items that have none yet, in order; returns
        the items that have enough grasps (the others are recorded as skipped, with their
        reasons). limit: keep at most this many, making data only while it can be needed
        (the items are candidates, as a stream drawn from an object set)."""
        from nicag.data.storage import experience_file_name, write_experience
        from nicag.io import write_text_atomic

        index = self._data_index()
        p = self.setup.preset
        taken = {Path(e.get("file", "")).name for e in index.values()}
        limit = len(items) if limit is None else limit

        def usable(item) -> bool:
            record = index[experience_key(item["object"], item["round"])]
            return record["source"] == "dataset" or "file" in record

        def record(task, experience, figures) -> None:
            entry = {"source": "synthesized", "seed": task.seed, "grasps": len(experience),
                     "attempts": figures["attempts"], "seconds": figures["seconds"], "rejections": figures["rejections"]}
            if len(experience) >= p.min_grasps:
                file = f"{DATA}/{experience_file_name(task.name, taken)}"
                taken.add(Path(file).name)
                entry["sha256"], _ = write_experience(self.out / file, dataclasses.replace(experience, name=task.name))
                entry["file"] = file
            index[task.name] = entry
            write_text_atomic(self._data_index_path(), json.dumps(index, indent=1))

        from tqdm.auto import tqdm

        kept, running = [], {}
        bar = None
        position = 0
        try:
            while position < len(items) and len(kept) < limit:
                # start work ahead, never more than the limit can still use
                ahead = position + len(running)
                while (ahead < len(items) and len(running) < self.pool.parallel
                       and len(kept) + len(running) < limit):
                    item = items[ahead]
                    key = experience_key(item["object"], item["round"])
                    if key not in index and not (self.setup.dataset is not None and item["round"] == 1):
                        if bar is None:
                            bar = tqdm(total=min(limit, len(items)), desc="data", unit="experience",
                                       disable=not self.progress, dynamic_ncols=True)
                            self.say(f"data: synthesizing up to {p.grasps} grasps per experience")
                        running[ahead] = self._pending.pop(key, None) or self._submit(self._task(item))
                    else:
                        running[ahead] = (None, None)
                    ahead += 1
                item = items[position]
                key = experience_key(item["object"], item["round"])
                task, future = running.pop(position)
                if future is not None:
                    _, experience, figures = future.result()
                    record(task, experience, figures)
                elif key not in index:  # the stream's first data, from --data
                    index[key] = {"source": "dataset", "name": item["object"],
                                  "grasps": len(self.setup.dataset.experience(item["object"]))}
                    write_text_atomic(self._data_index_path(), json.dumps(index, indent=1))
                position += 1
                if usable(item):
                    kept.append(item)
                    if bar is not None:
                        bar.update(1)
                else:
                    entry = index[key]
                    top = sorted(entry.get("rejections", {}).items(), key=lambda kv: -kv[1])[:3]
                    reason = (f"{entry['grasps']} grasps, fewer than {p.min_grasps}"
                              + (f" (rejected: {', '.join(f'{k} {v}' for k, v in top)})" if top else ""))
                    if not any(s["object"] == item["object"] and s["round"] == item["round"]
                               for s in self.state["skipped"]):
                        self.state["skipped"].append({**item, "reason": reason})
                    self.say(f"data: {key} skipped: {reason}")
                    if not kept:
                        self._give_up_if_nothing(index)
                if bar is not None:
                    bar.set_postfix_str(f"{len(kept)} kept, {key}")
        finally:
            if bar is not None:
                bar.close()
        return kept

    def _give_up_if_nothing(self, index: dict) -> None:
        """Stop, as `nicag data make` does, when the first objects of a run all give no grasp:
        the hand cannot grasp them, and trying the rest would only take longer to say so."""
        from nicag.data.make import GIVE_UP_AFTER_EMPTY

        state = self.state
        if state["experiences"] or len(state["skipped"]) < GIVE_UP_AFTER_EMPTY:
            return
        first = state["skipped"][:GIVE_UP_AFTER_EMPTY]
        if any(index.get(experience_key(s["object"], s["round"]), {}).get("grasps") for s in first):
            return
        raise InputError(f"the first {GIVE_UP_AFTER_EMPTY} objects gave no grasp at all: "
                         + "; ".join(f"{s['object']}: {s['reason']}" for s in first)
                         + f". Check the hand {self.hand.spec.name!r} (its approach direction, pre-grasp and closed "
                           "poses, joint limits) against the objects' sizes")

    def _submit(self, task):
        return task, self.pool.submit(_synthesize, task)

    def prefetch(self, items: list[dict]) -> None:
        """Start synthesizing the data of queue items now, in the workers, while the main
        process trains; `ensure_data` collects them when their turn comes."""
        index = self._data_index()
        for item in items:
            key = experience_key(item["object"], item["round"])
            if key in index or key in self._pending or (self.setup.dataset is not None and item["round"] == 1):
                continue
            self._pending[key] = self._submit(self._task(item))

    def _task(self, item: dict):
        """The synthesis of one queue item's data (an object's round, seeded by both)."""
        from nicag.data.make import _Task

        p = self.setup.preset
        return _Task(0, experience_key(item["object"], item["round"]), self.hand.spec,
                     self.objects_by_name()[item["object"]], "optimize", p.optimize, p.grasps, p.min_grasps,
                     self._round_seed(item["object"], item["round"]), p.points)

    def load_experience(self, key: str):
        from nicag.data.storage import read_experience

        record = self._data_index()[key]
        if record["source"] == "dataset":
            experience = self.setup.dataset.experience(record["name"])
            if len(experience.points) > self.setup.preset.points:
                experience = experience.with_points(self.setup.preset.points)
        else:
            experience = read_experience(self.out / record["file"], dof=self.hand.spec.dof)
        return dataclasses.replace(experience, name=key)

    def stream(self):
        from nicag.data.stream import GraspStream

        return GraspStream([(e["key"], (lambda k=e["key"]: self.load_experience(k)))
                            for e in self.state["experiences"]])

    # -- judging ------------------------------------------------------------------------------------
    def judge(self, names: list[str], model_blob, desc: str) -> dict:
        from tqdm.auto import tqdm

        objects = self.objects_by_name()
        p = self.setup.preset
        futures = {n: self.pool.submit(_judge, self.hand.spec, model_blob, objects[n], p.judge_grasps, self.setup.seed,
                                       p.refine_choices(), p.refine_candidates)
                   for n in names}
        out = {}
        with tqdm(total=len(names), desc=desc, unit="object", disable=not self.progress, dynamic_ncols=True) as bar:
            for name, future in futures.items():
                out[name] = future.result()
                bar.update(1)
        return out

    # -- the loop ------------------------------------------------------------------------------------
    def run(self, stop_after: int | None = None) -> dict:
        from nicag.cl.template import make_strategy
        from nicag.model import GraspCVAE, make_model_config
        from nicag.execution import make_backend, set_single_thread
        from nicag.sealed import save_sealed

        setup, p = self.setup, self.setup.preset
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # the same arithmetic in every run: a resumed run ends bit-identical
        try:
            torch.manual_seed(setup.seed)
            model = GraspCVAE(self.hand, make_model_config(p.model, num_points=p.points))
            config = dataclasses.replace(p.train, seed=setup.seed)
            strategy = make_strategy(setup.strategy, model, config, memory_size=p.buffer if _uses_memory(setup.strategy) else 0,
                                     seed=setup.seed)
            file, saved = self._latest_checkpoint()
            if saved is not None:
                model.load_state_dict(saved["model"])
                strategy.load_state_dict(saved["strategy"])
                self.state = saved["run"]
                self.say(f"{self.out}: resuming after experience {len(self.state['experiences'])} "
                         f"({self.state['experiences'][-1]['key']})")
            else:
                self.state = self._fresh_state()
            done_now = 0
            with make_backend(setup.execution, setup.workers, set_single_thread) as backend:
                self.pool = backend
                if not self.state["done"]:
                    self.state["queue"] = self.ensure_data(self.state["queue"], limit=setup.limit)
                    if not self.state["queue"] and not self.state["experiences"]:
                        raise InputError("no object gave enough grasps to learn from: " + "; ".join(
                            f"{s['object']}: {s['reason']}" for s in self.state["skipped"])
                            + f". Check the hand {self.hand.spec.name!r} (its palm_normal, pre-grasp and closed "
                              "poses) against the objects' sizes, or give the preset more attempts")
                    if self.state["baseline"] is None:
                        # the stream's objects (those kept) and the unseen ones: the floor each is compared with
                        names = list(dict.fromkeys([q["object"] for q in self.state["queue"]]
                                                   + [e["object"] for e in self.state["experiences"]]
                                                   + [o.name for o in setup.unseen]))
                        self.state["baseline"] = self.judge(names, None, "random wrists")
                self.prefetch(self.state["queue"])  # re-queued rounds a killed run had started
                while self.state["queue"] and (stop_after is None or done_now < stop_after):
                    if not self.ensure_data(self.state["queue"][:1]):  # its fresh data fell short: skipped
                        self.state["queue"].pop(0)
                        continue
                    self._one_experience(model, strategy, config)
                    k = len(self.state["experiences"]) - 1
                    save_sealed(self.out / CHECKPOINTS / f"experience_{k:03d}.pt",
                                {"model": model.state_dict(), "strategy": strategy.state_dict(), "run": self.state},
                                CHECKPOINT_FORMAT)
                    self._write_metrics()
                    done_now += 1
                if not self.state["queue"] and not self.state["done"]:
                    self.state["done"] = True
                    self._finish(model)
                elif self.state["done"]:
                    self._finish(model)
            self.pool = None
            return self.state
        finally:
            torch.set_num_threads(threads)

    def _one_experience(self, model, strategy, config) -> None:
        import io

        from tqdm.auto import tqdm

        from nicag.cl.cell import mean_loss

        setup, state = self.setup, self.state
        item = state["queue"].pop(0)
        k = len(state["experiences"])
        key = experience_key(item["object"], item["round"])
        state["experiences"].append({"index": k, "key": key, "object": item["object"], "round": item["round"],
                                     "reason": item["reason"]})
        stream = self.stream()
        total = len(state["experiences"]) + len(state["queue"])
        self.say(f"experience {k + 1} of {total}: {key} ({item['reason']})")
        bar = tqdm(total=config.epochs, desc=f"train {k + 1}/{total}", unit="epoch", disable=not self.progress,
                   dynamic_ncols=True)

        def count_to_plan(s):  # a step floor (config.min_steps) can plan more epochs than config.epochs
            if bar.total != s.planned_epochs:
                bar.total = s.planned_epochs
                bar.refresh()

        strategy.on("before_epoch", count_to_plan)
        strategy.on("after_epoch", lambda s: bar.update(1))
        start = time.perf_counter()
        try:
            strategy.train_stream(stream, start=k)
        finally:
            strategy._extra_callbacks["after_epoch"].pop()
            strategy._extra_callbacks["before_epoch"].pop()
            bar.close()
        seconds = time.perf_counter() - start
        epochs = len(strategy.history)
        at_mean = stalled(strategy.history)
        if at_mean:
            self.say(f"experience {k + 1} ({item['object']}): training ended at the mean grasp "
                     f"({mean_grasp_reading(best_record(strategy.history))})")
        losses = [mean_loss(model, strategy.kinematics, s, config.weights) for s in stream.test_sets(upto=k)]
        buffer = io.BytesIO()
        torch.save(model.state_dict(), buffer)
        blob = (model.config.to_dict(), buffer.getvalue())
        seen = list(dict.fromkeys(e["object"] for e in state["experiences"]))
        collapse = self._collapse_warning(model, stream)
        judged = self.judge(seen + [o.name for o in setup.unseen], blob, f"judge {k + 1}/{total}")
        # the refinement budget is chosen on the objects trained on; the unseen ones follow it
        budget = choose_budget({n: judged[n] for n in seen}, setup.preset.refine_steps, state["baseline"])
        judged = refined_at(judged, budget)
        before = state["records"][-1].get("refine_steps") if state["records"] else setup.preset.refine_steps
        if budget is not None and budget != before:
            floor = budget_rates(state["baseline"] or {}, seen)
            self.say(f"refinement: {budget} steps from now on; on the seen objects refined grasps held "
                     + ", ".join(f"{rate:.0%} at {steps} steps (random wrists {floor.get(steps, float('nan')):.0%})"
                                 for steps, rate in budget_rates(judged, seen).items()))
        requeued = []
        waiting = {q["object"] for q in state["queue"]}
        for name in seen:
            rate = verdict(judged[name])
            count = state["requeues"].get(name, 0)
            if rate < setup.threshold and count < setup.max_requeues and name not in waiting:
                round_ = max(e["round"] for e in state["experiences"] if e["object"] == name) + 1
                reason = f"success rate {rate:.0%} < {setup.threshold:.0%} after experience {k + 1}"
                requeued.append({"object": name, "round": round_, "reason": reason})
        if requeued:
            for r in requeued:
                state["requeues"][r["object"]] = state["requeues"].get(r["object"], 0) + 1
                self.say(f"re-queued {r['object']}: {r['reason']}")
            state["queue"].extend(requeued)
            state["events"].extend({"after_experience": k, **r} for r in requeued)
            self.prefetch(requeued)
        state["records"].append({
            "experience": k, "key": key, "object": item["object"], "round": item["round"],
            "train_seconds": round(seconds, 3), "epochs": epochs,
            "best_val_loss": min((h["val_total"] for h in strategy.history if "val_total" in h), default=None),
            "at_mean_grasp": at_mean,
            "test_losses": losses,
            "seen": {n: judged[n] for n in seen},
            "unseen": {o.name: judged[o.name] for o in setup.unseen},
            "requeued": [r["object"] for r in requeued],
            "collapse": collapse,
            "refine_steps": budget if budget is not None else (setup.preset.refine_steps or None),
        })

    def _collapse_warning(self, model, stream) -> str:
        """The collapse warning of the model on the clouds of its experiences ("" when fine)."""
        from nicag.model.collapse import collapse_check

        clouds = {}
        for j, key in enumerate(stream.order):
            name = self.state["experiences"][j]["object"]
            clouds.setdefault(name, stream.experience_for_evaluation(j).points)
        with torch.random.fork_rng(devices=[]):
            warning = collapse_check(model, clouds).warning()
        if warning:
            self.say(f"warning: {warning}")
        return warning

    def _write_metrics(self) -> None:
        from nicag.io import write_text_atomic

        lines = [json.dumps(r) for r in self.state["records"]]
        write_text_atomic(self.out / "metrics.jsonl", "\n".join(lines) + ("\n" if lines else ""))

    def _finish(self, model) -> None:
        from nicag.io import write_text_atomic
        from nicag.model import save_checkpoint
        from nicag.run.report import summary, write_report

        save_checkpoint(model, self.out / "model.pt", extra={"run": str(self.out)})
        result = summary(self.state, self.setup)
        write_text_atomic(self.out / "summary.json", json.dumps(result, indent=1))
        self._write_metrics()
        write_report(self.out, self.state, result, self.setup, say=self.say)


def _uses_memory(strategy: str) -> bool:
    from nicag.cl.template import strategy_class

    return bool(strategy_class(strategy).uses_memory)


@holds_folder("out", "say")
def run(out, hand=DEFAULT_HAND, strategy: str = DEFAULT_STRATEGY, objects=None, unseen=None, data=None,
        preset="quick", seed: int = 0, threshold: float | None = None, max_requeues: int | None = None,
        workers: int | None = None, resume: bool = False, progress: bool = True,
        say: Callable[[str], None] | None = None, stop_after: int | None = None, execution=None,
        mesh_params: dict | None = None) -> dict:
    """Run the closed loop into folder `out` (see the module doc); returns the run's summary.

    out must not exist (or be empty) unless `resume`, which continues the run there with
    the same inputs and options. The run holds `out` (nicag.folder_lock) from its first
    step: a second job on it is refused (FolderInUseError) naming this one. stop_after: train at most this many experiences in this
    call, then return (the run stays unfinished; resume continues it). execution: where
    synthesis and judging run (nicag.execution: "local" processes by default, or "ray");
    the run's numbers are the same on either. mesh_params: the units of the mesh files named
    in objects and unseen ({"scale": ...} or {"units": "mm"}; see `prepare`).
    """
    from nicag.jobs import Job, claim_folder, input_record, read_job
    from nicag.run.inputs import objects_digest

    setup = prepare(hand, strategy, objects, unseen, data, preset, seed, threshold, max_requeues, workers, execution,
                    mesh_params)
    out = Path(out)
    inputs = {"objects": {"path": None, "sha256": objects_digest(setup.objects)},
              "unseen": {"path": None, "sha256": objects_digest(setup.unseen)}}
    if setup.dataset is not None:
        inputs["data"] = input_record(data, setup.dataset.digest())
    job = Job("nicag run", inputs, setup.options())
    exists = bool(folder_contents(out))  # the folder is there now: the lock made it
    if exists and not resume:
        raise InputError(f"{out}: exists and is not empty; give --resume to continue the run in it, "
                         "or choose a new folder")
    if resume:
        record = read_job(out) if out.is_dir() else None
        if record is None:
            raise InputError(f"{out}: holds no run to resume" + ("" if exists else " (it is empty or did not exist)"))
        differences = job.differences(record) if record.get("command") == job.command else []
        if differences:
            raise InputError(f"{out}: holds a run with other inputs or options ({'; '.join(differences)}); "
                             "resume it with the same ones, or choose a new --out folder")
    claim = claim_folder(out, job)
    with claim.writing():
        from nicag.io import write_text_atomic

        write_text_atomic(out / "config.json", json.dumps(setup.options(), indent=1))
        loop = ClosedLoop(setup, out, progress=progress, say=say)
        state = loop.run(stop_after=stop_after)
    summary_path = out / "summary.json"
    return json.loads(summary_path.read_text()) if state["done"] else {"done": False,
                                                                       "experiences": len(state["experiences"])}
