"""Refinement of generated grasps: a short annealing of the grasp energy from each grasp.

DVGG, whose generator the paper uses, follows it with an iterative grasp refinement that
the paper leaves out "for clarity". A CVAE trained on few grasps places the hand about
right but often a centimetre or more inside the object, and the headline success test
refuses a grasp that starts inside it. `refine_grasps` moves each grasp a little: `steps`
annealing steps of the `optimize` synthesizer's grasp energy (pads onto the surface, the
hand out of the object, fingers apart, joints within limits) from the grasp itself, at
`step` of the synthesizer's step sizes and its final temperature. Its verdicts are
reported beside the model's own grasps, never instead of them, and beside the same
refinement of random wrist poses: the floor that shows what the model adds.

With `keep`, every grasp given is refined and the `keep` of lowest grasp energy after the
refinement are returned (no simulation chooses them). Callers that report refined grasps
draw `REFINE_CANDIDATES` grasps for each one they keep: on the quick stream's IID-Offline
model, 8 candidates a kept grasp held 81.7% / 60.0% on seen / unseen objects against
72.5% / 43.8% for one (benchmarks/README.md, "refinement that chooses").

No one number of steps serves every hand: the DLR/HIT hand's own grasps fail and 150 steps
repair them (95% held on unseen objects, 80% with 10), while a public Allegro hand's own
grasps already hold and 150 steps pull them off (27.5% against 62.5% with 10). A run
therefore tries `REFINE_BUDGETS` on the objects it trains on and keeps the budget at which
its refined grasps hold most often above random wrists refined the same way
(`choose_refine_steps`); the objects it never saw have no say in the choice.
"""

from __future__ import annotations

import numpy as np
import torch

from nicag.errors import InputError
from nicag.grasp import Grasp

REFINE_STEPS = 150
REFINE_STEP = 0.5  # of the synthesizer's step sizes
REFINE_CANDIDATES = 8  # grasps refined for each one kept, where refined grasps are reported
REFINE_BUDGETS = (10, 150)  # the numbers of steps a run chooses among on its seen objects


def refine_grasps(hand, obj, grasps: Grasp, steps: int = REFINE_STEPS, seed: int = 0, step: float = REFINE_STEP,
                  config=None, keep: int | None = None) -> Grasp:
    """`grasps` (n,) of `hand` on `obj`, in obj's frame, after `steps` annealing steps of
    the grasp energy; joints clamped to their limits, couplings applied. config: the
    OptimizeConfig whose energy weights, step sizes and final temperature are used
    (default the synthesizer's). keep: return only the `keep` refined grasps of lowest
    energy, lowest first (all n, in their order, when None). Seeded: the same seed gives
    the same grasps."""
    from nicag.data.optimize import GraspOptimizer, OptimizeConfig
    from nicag.objects import as_object
    from nicag.rotations import matrix_to_quat, matrix_to_rot6d, quat_to_matrix, rot6d_to_matrix

    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise InputError(f"refinement steps must be a positive integer, got {steps!r}")
    if not isinstance(step, (int, float)) or isinstance(step, bool) or not 0 < step <= 1:
        raise InputError(f"the refinement step must be a share in (0, 1] of the synthesizer's, got {step!r}")
    if not isinstance(grasps, Grasp) or len(grasps.batch_shape) != 1:
        raise InputError("refine_grasps takes a nicag.Grasp of shape (n,)")
    spec = hand.spec
    if grasps.dof != spec.dof:
        raise InputError(f"grasps have {grasps.dof} joint angles; hand {spec.name!r} has {spec.dof}")
    if keep is not None and (isinstance(keep, bool) or not isinstance(keep, int) or not 1 <= keep <= len(grasps)):
        raise InputError(f"keep must be an integer from 1 to the {len(grasps)} grasps given, got {keep!r}")
    if len(grasps) == 0:
        return grasps
    obj = as_object(obj)
    optimizer = GraspOptimizer(hand, (config or OptimizeConfig()).replace(local_steps=steps, local_step=float(step)))
    n = len(grasps)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the annealing's arithmetic as in synthesis: a seed repeats exactly
    try:
        generator = torch.Generator().manual_seed(int(seed))
        energy = optimizer.energy(obj, seed=seed)
        free_index = [spec.index(name) for name in spec.free_joints]
        t = grasps.t.detach().double()
        r6 = matrix_to_rot6d(quat_to_matrix(grasps.q.detach().double()))
        free = grasps.theta.detach().double()[:, free_index]
        contacts = optimizer.contact_picks(n, generator)
        result = optimizer.optimize(energy, obj, n, generator, start=(t, r6, free, contacts))
    finally:
        torch.set_num_threads(threads)
    theta = grasps.theta.detach().double().numpy().copy()
    theta[:, free_index] = result["free"].numpy()
    theta = spec.couple(np.clip(theta, spec.lower, spec.upper))
    refined = Grasp(result["t"], matrix_to_quat(rot6d_to_matrix(result["r6"])), torch.tensor(theta))
    if keep is None:
        return refined
    best = torch.argsort(result["energy"], stable=True)[:keep]
    return Grasp(refined.t[best], refined.q[best], refined.theta[best])


def refine_drawn(hand, obj, draw, n: int, candidates: int = REFINE_CANDIDATES, **refine_options) -> Grasp:
    """n refined grasps: `draw(n * candidates)` grasps (a callable returning a Grasp, e.g.
    the model's own grasps or random wrists) refined by `refine_grasps`, the n of lowest
    energy kept. candidates 1 refines n drawn grasps and keeps them all."""
    if isinstance(candidates, bool) or not isinstance(candidates, int) or candidates < 1:
        raise InputError(f"refinement candidates must be a positive integer, got {candidates!r}")
    grasps = draw(n * candidates)
    return refine_grasps(hand, obj, grasps, keep=n if candidates > 1 else None, **refine_options)


def choose_refine_steps(held: dict[int, list[float]], default: int = REFINE_STEPS,
                        floor: dict[int, list[float]] | None = None) -> int:
    """The number of refinement steps at which refinement adds most to the model: held maps
    each budget tried to the success rates of the model's refined grasps (one per object,
    all on the same objects), floor (optional, the same shape) to those of random wrists
    refined the same way. The mean of held minus floor decides: a budget at which random
    wrists hold as well is one where refinement, not the model, makes the grasps. A tie
    goes to `default` when it is among the tied, else to the fewest steps (the cheaper
    refinement, and the one that moves the model's grasps least)."""
    if not held:
        raise InputError("choose_refine_steps needs the success rates of at least one budget")
    tables = [held] + ([floor] if floor is not None else [])
    counts = {len(rates) for table in tables for rates in table.values()}
    if len(counts) != 1 or 0 in counts or (floor is not None and set(floor) != set(held)):
        raise InputError("every budget needs a success rate for each of the same objects, "
                         f"got {dict((k, len(v)) for k, v in held.items())}"
                         + (f" and a floor of {dict((k, len(v)) for k, v in floor.items())}" if floor else ""))
    means = {int(steps): float(np.mean(rates) - (np.mean(floor[steps]) if floor is not None else 0.0))
             for steps, rates in held.items()}
    best = max(means.values())
    tied = sorted(steps for steps, mean in means.items() if mean >= best - 1e-12)
    return default if default in tied else tied[0]
