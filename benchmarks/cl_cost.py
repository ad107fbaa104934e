"""What the continual strategies cost beside Fine-tune, measured in one run:

(a) one training step (forward, backward, Adam step) of a minibatch of 32 grasps of one
    object, as `nicag.train.fit` runs it in the quick bench: the strategy's terms
    (`minibatch_losses`), the training terms every strategy shares (nicag.model.physics,
    on the batch's own grasps, the bench preset's weights) and the step's callbacks
    (`before_backward`, `after_update`). Fine-tune against EWC and SI (their penalty in
    use: a Fisher, an importance and an anchor set), ER (its buffer filled: 480 grasps over
    12 objects) and NI-WL-RM-KD (the same 480 grasps, half weakly half strongly learned; a
    previous model set, so the distillation term runs). A step processes the minibatch's
    grasps plus those it replays and distils; they are counted by a hook on the model's
    forward. Goal: every strategy's step cost per processed grasp at most 1.5x
    Fine-tune's; the cost per step is printed beside it. Beside it, the same steps
    without the shared training terms (the strategy's own code path alone), which is
    where the strategies differ.
(b) the memory update after an experience: NI-WL-RM-KD's `update_memory` (learnability
    of every pool sample, weak / diverse strong selection) over a buffer of 10,000 grasps
    on 100 objects plus one experience of 60 training grasps. Goal: under 5 s. ER-RM's
    (rainbow memory: T = 6 perturbed loss passes) for reference.

    python benchmarks/cl_cost.py [--quick] [--reps N] [--batch 32]

Quick model preset, DLR/HIT Hand II, 1024-point clouds of trimesh primitives, grasps at
random wrist poses facing each object (nicag.evaluate.random_wrist_grasps), torch on one
thread. Step times are medians of N repetitions after warm-up. Beside them, a breakdown of
the NI step, each piece timed alone: retrieval and augmentation, each loss term, the cloud
encoding (canonical frame + point encoder) of the clouds a step encodes, and the hand
kinematics of the grasps it poses. Steps and pieces are interleaved repetition by
repetition, so that load on the machine falls on all alike.
"""
from __future__ import annotations

import argparse
import copy
import statistics
import time
import types

import numpy as np
import torch
import trimesh

import nicag
from nicag.cl import make_strategy
from nicag.cl.bench import bench_preset
from nicag.cl.distill import distillation_loss, frozen_copy
from nicag.cl.memory import STRONG, WEAK, Pool
from nicag.cl.replay import RETRIEVAL_AUGMENTATION
from nicag.data.samples import SampleSet
from nicag.energy.object_field import FieldStack
from nicag.evaluate import random_wrist_grasps
from nicag.grasp import Grasp
from nicag.model import GraspCVAE, make_model_config
from nicag.model.physics import TERMS as PHYSICS_TERMS, PhysicsWeights, physics_losses
from nicag.objects import as_object
from nicag.train import TrainConfig, sharing

STEP_OBJECTS, STEP_PER_OBJECT = 12, 40  # the step's buffer: 480 grasps
UPDATE_OBJECTS, UPDATE_PER_OBJECT = 100, 100  # the update's buffer: 10,000 grasps
NEW_GRASPS = 60  # one experience's training split (the quick stream's)
STEP_GOAL, UPDATE_GOAL = 1.5, 5.0  # per processed grasp, against Fine-tune; seconds


def primitive(k: int, rng: np.random.Generator) -> trimesh.Trimesh:
    """A household-sized primitive: cylinder, box, sphere or capsule of random size."""
    kind = k % 4
    if kind == 0:
        return trimesh.creation.cylinder(radius=rng.uniform(0.025, 0.045), height=rng.uniform(0.08, 0.16))
    if kind == 1:
        return trimesh.creation.box(extents=rng.uniform((0.04, 0.04, 0.06), (0.08, 0.09, 0.15)))
    if kind == 2:
        return trimesh.creation.icosphere(radius=rng.uniform(0.03, 0.05), subdivisions=2)
    return trimesh.creation.capsule(radius=rng.uniform(0.02, 0.035), height=rng.uniform(0.05, 0.1))


def make_objects(hand, count: int, per_object: int, points: int, first: int = 0,
                 fields: bool = False) -> tuple[SampleSet, list[str]]:
    """Objects first..first+count-1, one cloud and `per_object` grasps each, as one SampleSet;
    with `fields`, each object's signed distance field too (as a dataset's experience has)."""
    clouds, grasps, index, names, stacks = [], [], [], [], []
    for i, k in enumerate(range(first, first + count)):
        obj = as_object(primitive(k, np.random.default_rng(k)), name=f"object_{k:03d}", center=True)
        if fields:
            stacks.append(FieldStack.from_mesh(obj.mesh))
        clouds.append(torch.tensor(obj.sample_surface(points, seed=k), dtype=torch.float32))
        g = random_wrist_grasps(hand, obj, per_object, seed=k)
        grasps.append(Grasp(g.t.float(), g.q.float(), g.theta.float()))
        index.append(torch.full((per_object,), i, dtype=torch.long))
        names.append(obj.name)
    return SampleSet(torch.stack(clouds), torch.cat(index), Grasp.cat(grasps),
                     FieldStack.cat(stacks) if fields else None), names


def fill(strategy, samples: SampleSet, names: list[str], two_parts: bool) -> None:
    """Put all of `samples` in the strategy's buffer (alternately weak and strong)."""
    n = len(samples)
    pool = Pool(samples, torch.zeros(n, dtype=torch.long), names)
    parts = (torch.arange(n) % 2) if two_parts else torch.zeros(n, dtype=torch.long)
    strategy.memory.keep(pool, torch.arange(n), part=parts, score=torch.rand(n, dtype=torch.float64))


def step_function(strategy, batch, physics: PhysicsWeights | None):
    """One step as nicag.train.fit runs it for the strategy: its terms, the shared training
    terms `physics` (None: left out) in the same point-feature sharing block, the step and
    the strategy's own step callbacks (SI's path integral); no plugins, no logging."""
    optimizer = torch.optim.Adam(strategy.model.parameters(), lr=strategy.config.lr, foreach=True)  # as _fit makes it
    strategy.model.train()
    model, kinematics = strategy.model, strategy.kinematics

    def step():
        with sharing(model):
            losses = strategy.minibatch_losses(batch)
            if physics is not None:
                losses.update(physics_losses(model, kinematics, batch, physics))
        optimizer.zero_grad(set_to_none=True)
        strategy.before_backward()
        sum(losses.values()).backward()
        optimizer.step()
        strategy.after_update()

    return step


def processed_grasps(strategy, step) -> int:
    """The grasps one step puts through the strategy's own model (current, replayed and
    distilled rows together; the frozen previous model's pass is not counted again)."""
    rows = []
    hook = strategy.model.register_forward_pre_hook(lambda module, args: rows.append(len(args[1].t)))
    try:
        step()
    finally:
        hook.remove()
    return sum(rows)


def set_penalty(strategy) -> None:
    """Give EWC or SI the state of a strategy after its first experience: importances and
    an anchor, so that its penalty (and SI's path integral) runs at every step."""
    named = {n: p for n, p in strategy.model.named_parameters() if p.requires_grad}
    importance = {n: torch.rand_like(p.detach()) for n, p in named.items()}
    if hasattr(strategy, "ewc"):
        strategy.ewc.consolidate(strategy.model, importance)
    else:
        strategy.si.omega, strategy.si.total = importance, dict(importance)
        strategy.si.anchor = {n: p.detach().clone() for n, p in named.items()}
        strategy.si.begin_experience(strategy.model)


def timed_once(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    parser.add_argument("--reps", type=int, help="step repetitions (default 30; --quick 5)")
    parser.add_argument("--batch", type=int, default=32, help="minibatch size (default 32, the quick bench's)")
    parser.add_argument("--points", type=int, default=256,
                        help="points per cloud (default 256, the quick bench's; the quick model preset's is 1024)")
    args = parser.parse_args()
    batch_size = args.batch
    reps = args.reps or (5 if args.quick else 30)
    update_reps = 1 if args.quick else 3
    torch.set_num_threads(1)
    torch.manual_seed(0)

    hand = nicag.load_hand("dlr_hit2")
    model_config = make_model_config("quick", num_points=args.points)
    points = model_config.num_points
    setup = time.perf_counter()
    # object 0 is the current experience; objects 1..100 fill the buffers
    own, own_names = make_objects(hand, 1, max(batch_size, NEW_GRASPS), points, fields=True)
    big_buffer, big_names = make_objects(hand, UPDATE_OBJECTS, UPDATE_PER_OBJECT, points, first=1)
    setup = time.perf_counter() - setup
    current = own.subset(torch.arange(NEW_GRASPS))  # the experience's training split
    batch = own.subset(torch.arange(batch_size))
    small_index = torch.nonzero((big_buffer.object_index < STEP_OBJECTS)
                                & (torch.arange(len(big_buffer)) % UPDATE_PER_OBJECT < STEP_PER_OBJECT)).flatten()
    small_buffer = big_buffer.subset(small_index)
    small_names = big_names[:STEP_OBJECTS]
    assert len(small_buffer) == STEP_OBJECTS * STEP_PER_OBJECT and len(small_buffer.points) == STEP_OBJECTS

    base = GraspCVAE(hand, model_config)
    config = TrainConfig(batch_size=batch_size)
    params = sum(p.numel() for p in base.parameters())

    # ---- (a) training steps ------------------------------------------------------------------
    strategies = {}
    for name in ("finetune", "ewc", "si", "er", "ni-wl-rm-kd"):
        replays = name in ("er", "ni-wl-rm-kd")
        s = make_strategy(name, copy.deepcopy(base), config, memory_size=len(small_buffer) if replays else 0)
        if replays:
            fill(s, small_buffer, small_names, two_parts=(name == "ni-wl-rm-kd"))
        elif name != "finetune":
            set_penalty(s)
        if name == "ni-wl-rm-kd":
            s.previous = frozen_copy(s.model)
            terms = set(s.minibatch_losses(batch))  # the buffer and the previous model are in use
            assert {"kd_kl", "kd_vertices", "kd_joints"} <= terms and any(t.startswith("replay") for t in terms), terms
        strategies[name] = s
    ni = strategies["ni-wl-rm-kd"]
    half = batch_size // 2
    gen = torch.Generator().manual_seed(1)

    def retrieve():
        return [RETRIEVAL_AUGMENTATION(ni.memory.retrieve(half, gen, part), gen) for part in (WEAK, STRONG)]

    draws = [retrieve() for _ in range(50)]
    clouds_weak = statistics.mean(len(d[0].points) for d in draws)
    clouds_strong = statistics.mean(len(d[1].points) for d in draws)
    er_clouds = statistics.mean(len(strategies["er"].memory.retrieve(batch_size, gen).points) for _ in range(50))
    # one typical draw (its cloud counts nearest the means) for the pieces timed alone
    weak, strong = min(draws, key=lambda d: abs(len(d[0].points) - clouds_weak) + abs(len(d[1].points) - clouds_strong))

    def backward(loss_of):
        def run():
            loss_of().backward()
        return run

    def encode(samples, grad: bool):
        """The model's per-cloud conditioning (canonical frame, point encoder) of the clouds of `samples`."""
        model = ni.model if grad else ni.previous

        def run():
            features = model._condition(samples.points, None)[0]
            if grad:
                features.sum().backward()
        return run

    def pose(samples, grad: bool):
        g = samples.grasps

        def run():
            if grad:
                theta = g.theta.clone().requires_grad_(True)
                ni.kinematics.surface_points(Grasp(g.t, g.q, theta)).sum().backward()
            else:
                ni.kinematics.surface_points(g)
        return run

    kd_weights = ni.kd_weights()
    physics = bench_preset("quick").train.physics
    timed = {f"step {name}": step_function(s, batch, physics) for name, s in strategies.items()}
    timed.update({f"own {name}": step_function(s, batch, None) for name, s in strategies.items()})
    timed.update({
        "retrieval": retrieve,
        "term current": backward(lambda: ni.batch_loss(batch).mean()),
        "term replay": backward(lambda: ni.params.lambda_replay * ni.batch_loss(weak).mean()),
        "term kd": backward(lambda: sum(distillation_loss(ni.model, ni.previous, ni.kinematics, strong,
                                                          kd_weights).values())),
        "encode current": encode(batch, True),
        "encode weak": encode(weak, True),
        "encode strong": encode(strong, True),
        "encode previous": encode(strong, False),
        "pose current grad": pose(batch, True), "pose current": pose(batch, False),
        "pose half grad": pose(weak, True), "pose half": pose(weak, False),
    })
    for _ in range(3):  # warm-up
        for fn in timed.values():
            fn()
    grasps = {name: processed_grasps(s, timed[f"own {name}"]) for name, s in strategies.items()}
    samples_ms = {key: [] for key in timed}
    for _ in range(reps):  # interleaved, so that load on the machine falls on every figure alike
        for key, fn in timed.items():
            samples_ms[key].append(1000 * timed_once(fn))
    ms = {key: statistics.median(v) for key, v in samples_ms.items()}
    step_ms = {name: ms[f"step {name}"] for name in strategies}
    own_ms = {name: ms[f"own {name}"] for name in strategies}

    # ---- (b) memory updates ------------------------------------------------------------------
    new_view = types.SimpleNamespace(train=lambda: current, name=own_names[0])
    update_s, perturbations = {}, None
    for name in ("ni-wl-rm-kd", "er-rm"):
        runs = []
        for rep in range(update_reps):
            s = make_strategy(name, copy.deepcopy(base), config, memory_size=len(big_buffer), seed=rep)
            fill(s, big_buffer, big_names, two_parts=(name == "ni-wl-rm-kd"))
            s.view, s.experience_index = new_view, 1
            runs.append(timed_once(s.after_experience))  # model.eval() and update_memory(), as the template calls it
            assert len(s.memory) == len(big_buffer)
            perturbations = getattr(s.params, "perturbations", perturbations)
        update_s[name] = statistics.median(runs)

    # ---- the table -----------------------------------------------------------------------------
    print(f"hand {hand.spec.name}, model preset quick ({params / 1e6:.2f} M parameters), {points}-point clouds, "
          f"torch {torch.__version__} on {torch.get_num_threads()} thread; setup {setup:.1f} s")
    print(f"(a) training step, batch {batch_size} of one object (one cloud); buffers of {len(small_buffer)} grasps over "
          f"{STEP_OBJECTS} objects; median of {reps} after 3 warm-up steps")
    print()
    labels = {"finetune": "Fine-tune", "ewc": "EWC", "si": "SI", "er": "ER", "ni-wl-rm-kd": "NI-WL-RM-KD"}
    terms = ", ".join(f"{t} {getattr(physics, t)}" for t in PHYSICS_TERMS if getattr(physics, t) > 0)
    for title, times in ((f"the bench's step: the strategy's terms and the shared training terms ({terms}; "
                          f"{physics.prior_draws} prior draw a grasp)", step_ms),
                         ("the strategy's own terms alone (no shared training terms)", own_ms)):
        print(f"{title}:")
        print()
        print("| strategy | grasps a step | step ms | vs Fine-tune | ms per grasp | vs Fine-tune per grasp | goal |")
        print("|---|---:|---:|---:|---:|---:|---|")
        ft, ft_per_grasp = times["finetune"], times["finetune"] / grasps["finetune"]
        for name, step in times.items():
            per_grasp = step / grasps[name]
            ratio = per_grasp / ft_per_grasp
            goal = "" if name == "finetune" else \
                f"at most {STEP_GOAL}x per grasp - {'met' if ratio <= STEP_GOAL else 'NOT met'}"
            print(f"| {labels[name]} | {grasps[name]} | {step:.1f} | {step / ft:.2f}x | {per_grasp:.3f} | "
                  f"{ratio:.2f}x | {goal} |")
        print()
    ft = own_ms["finetune"]
    print()
    kinematics_cur = ms["pose current grad"] + ms["pose current"]
    kinematics_extra = 2 * (ms["pose half grad"] + ms["pose half"])
    encoding_extra = ms["encode weak"] + ms["encode strong"] + ms["encode previous"]
    print(f"NI-WL-RM-KD step, where the time goes: each piece timed alone (median of {reps}, interleaved with "
          f"the steps), on one draw of {len(weak.points)} weak and {len(strong.points)} strong clouds "
          f"({clouds_weak:.1f} and {clouds_strong:.1f} a step on average)")
    print()
    print("| piece | ms | in Fine-tune's step too |")
    print("|---|---:|---|")
    print(f"| retrieval + augmentation of 2 x {half} buffer grasps | {ms['retrieval']:.1f} | no |")
    print(f"| current term: {batch_size} grasps, 1 cloud, fwd + bwd | {ms['term current']:.1f} | yes |")
    print(f"| weak replay term: {half} grasps, {len(weak.points)} clouds, fwd + bwd | {ms['term replay']:.1f} | no |")
    print(f"| distillation term: {half} grasps, {len(strong.points)} clouds, model fwd + bwd, previous model fwd "
          f"| {ms['term kd']:.1f} | no |")
    print(f"| - of these: cloud encoding (canonical frame + point encoder), current, 1 cloud, fwd + bwd "
          f"| {ms['encode current']:.1f} | yes |")
    print(f"| - cloud encoding, weak replay, {len(weak.points)} clouds, fwd + bwd | {ms['encode weak']:.1f} | no |")
    print(f"| - cloud encoding, distillation, {len(strong.points)} clouds, fwd + bwd (model) and fwd (previous) "
          f"| {ms['encode strong']:.1f} + {ms['encode previous']:.1f} | no |")
    print(f"| - kinematics, current, {batch_size} grasps fwd + bwd and {batch_size} fwd | {kinematics_cur:.1f} | yes |")
    print(f"| - kinematics, replay and distillation, 2 x ({half} grasps fwd + bwd and {half} fwd) "
          f"| {kinematics_extra:.1f} | no |")
    print()
    print(f"NI-WL-RM-KD's own terms cost {own_ms['ni-wl-rm-kd'] - ft:.1f} ms more than Fine-tune's: its two extra "
          f"terms and the retrieval take {ms['term replay'] + ms['term kd'] + ms['retrieval']:.1f} ms alone, of "
          f"which cloud encoding {encoding_extra:.1f} and kinematics {kinematics_extra:.1f}. ER's step encodes "
          f"{er_clouds:.1f} clouds a step (its {batch_size} retrieved grasps), Fine-tune's 1.")
    print()
    print(f"(b) memory update after one experience of {NEW_GRASPS} training grasps, buffer of {len(big_buffer):,} "
          f"grasps over {UPDATE_OBJECTS} objects; median of {update_reps}")
    print()
    print("| strategy | seconds | goal |")
    print("|---|---:|---|")
    ni_s = update_s["ni-wl-rm-kd"]
    print(f"| NI-WL-RM-KD | {ni_s:.2f} | under {UPDATE_GOAL:.0f} s - {'met' if ni_s < UPDATE_GOAL else 'NOT met'} |")
    print(f"| ER-RM (rainbow memory, T = {perturbations}) | {update_s['er-rm']:.2f} | (reference) |")


if __name__ == "__main__":
    main()
