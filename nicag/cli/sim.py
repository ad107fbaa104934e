"""`nicag sim eval`: judge grasps of a hand on an object in MuJoCo."""

from __future__ import annotations

import json
import math
from pathlib import Path

from nicag.errors import InputError

RENDER_LIMIT = 16  # pictures in a --render grid; each is simulated again to draw it


def add_parser(sub) -> None:
    """Register `nicag sim` and its actions on an argparse subparsers object."""
    from nicag.cli.options import add_execution_options, add_mesh_scale_options, count

    parser = sub.add_parser("sim", help="grasp simulation (the success test)")
    actions = parser.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True
    evaluate = actions.add_parser("eval", help="simulate grasps on an object and print the success rate")
    evaluate.add_argument("--hand", default="dlr_hit2", help="a registered hand name or a URDF path (default dlr_hit2)")
    evaluate.add_argument("--object", required=True, metavar="PATH",
                          help="a mesh file (.obj .stl .ply .off; grasps in its own frame) or an object name "
                               "like household/mug_03 (grasps in its centred frame)")
    evaluate.add_argument("--grasps", required=True, metavar="FILE",
                          help=".npz with t (N,3), q (N,4) w-x-y-z, theta (N,dof), or one array 'grasps' "
                               "(N, 7+dof); or a .npy (N, 7+dof)")
    add_mesh_scale_options(evaluate)
    evaluate.add_argument("--mesh-frame", action="store_true",
                          help="deprecated, no effect: grasps for a mesh file are always in its own frame")
    evaluate.add_argument("--render", metavar="PNG",
                          help=f"also draw the final state of the first {RENDER_LIMIT} grasps into this PNG")
    evaluate.add_argument("--out", metavar="JSON", help="write the per-grasp results here")
    evaluate.add_argument("--preset", default="headline", choices=("headline", "paper"),
                          help="the success test: headline (six gravity directions, 3 g shake, two fingers, "
                               "initial overlap bounded on the real meshes) or paper (the paper's protocol read "
                               "literally, lenient); default headline")
    evaluate.add_argument("--friction", type=float, help="sliding friction (default 0.9)")
    evaluate.add_argument("--mass", type=float, help="object mass in kg (default: the object's own)")
    evaluate.add_argument("--hull", action="store_true", help="collide the object as one convex hull (faster, coarse)")
    evaluate.add_argument("--quiet", action="store_true", help="print only the summary")
    evaluate.add_argument("--workers", type=count, default=1, metavar="N",
                          help="judge the grasps in chunks on N processes, or N Ray tasks at once (default 1: here)")
    evaluate.add_argument("--chunk-size", type=count, default=16, metavar="N", help="grasps per task (default 16)")
    add_execution_options(evaluate, "the chunks of grasps")
    evaluate.set_defaults(run=run_eval)


def load_grasps(path, dof: int, hand_name: str | None = None):
    """A nicag.Grasp (N,) from an .npz or .npy file; InputError naming the file otherwise.

    A file that records its hand (`hand`, as `nicag generate` writes) must match hand_name.
    """
    import numpy as np

    from nicag.grasp import Grasp

    path = Path(path)
    if not path.is_file():
        raise InputError(f"grasp file {path} does not exist")
    try:
        loaded = np.load(path, allow_pickle=False)
    except Exception as exc:  # numpy raises ValueError, OSError, zipfile errors ...
        raise InputError(f"grasp file {path}: not a .npy or .npz file of plain arrays ({type(exc).__name__})") from None
    try:
        if isinstance(loaded, np.ndarray):
            arrays = {"grasps": loaded}
        else:
            with loaded:
                arrays = {key: loaded[key] for key in loaded.files}
    except Exception as exc:
        raise InputError(f"grasp file {path}: cannot read its arrays ({type(exc).__name__}: {exc})") from None
    recorded = str(arrays["hand"]) if "hand" in arrays and np.asarray(arrays["hand"]).ndim == 0 else None
    if hand_name and recorded and recorded != hand_name:
        raise InputError(f"grasp file {path} holds grasps of hand {recorded!r}, not {hand_name!r}")
    try:
        if {"t", "q", "theta"} <= set(arrays):
            t, q, theta = (np.asarray(arrays[k], dtype=np.float64) for k in ("t", "q", "theta"))
            if t.ndim == 1:
                t, q, theta = t[None], q[None], theta[None]
            if theta.shape[-1] != dof:
                raise InputError(f"theta has {theta.shape[-1]} columns but the hand has {dof} joints")
            grasps = Grasp(t, q, theta)
        elif "grasps" in arrays:
            table = np.asarray(arrays["grasps"], dtype=np.float64)
            grasps = Grasp.from_array(table[None] if table.ndim == 1 else table, dof)
        else:
            raise InputError(f"needs arrays t, q and theta, or one array 'grasps'; found {', '.join(arrays) or 'none'}")
    except InputError as exc:
        raise InputError(f"grasp file {path}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise InputError(f"grasp file {path}: arrays are not numeric ({exc})") from None
    if len(grasps.batch_shape) != 1:
        raise InputError(f"grasp file {path}: expected N grasps in rows, got batch shape {tuple(grasps.batch_shape)}")
    if len(grasps) == 0:
        raise InputError(f"grasp file {path} holds no grasps")
    return grasps


def load_sim_object(spec: str, args):
    """(the object named by `--object`, centred at its centre of mass; where that centre
    lies in the frame the grasps are given in: see `nicag.objects.grasp_frame_origin`)."""
    from nicag.cli.options import load_option_object
    from nicag.objects import grasp_frame_origin

    obj = load_option_object(spec, args)
    return obj, grasp_frame_origin(spec, obj)


def recorded_origin(path):
    """The `origin` a grasp file records (as `nicag generate` writes), or None."""
    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as arrays:
            origin = np.asarray(arrays["origin"], dtype=np.float64) if "origin" in arrays.files else None
    except Exception:  # a .npy, or unreadable: load_grasps has already judged the file
        return None
    return origin if origin is not None and origin.shape == (3,) else None


def run_eval(args) -> int:
    """`nicag sim eval`: print one line per grasp and the success rate."""
    import sys

    import numpy as np

    from nicag.cli.options import execution_from
    from nicag.grasp import Grasp
    from nicag.hand import load_hand
    from nicag.io import write_text_atomic
    from nicag.sim import SimConfig, success_rate
    from nicag.sim.simulator import GraspSimulator

    if args.mesh_frame:
        print("note: --mesh-frame is deprecated and has no effect: grasps for a mesh file are always "
              "in its own frame", file=sys.stderr)
    hand = load_hand(args.hand)
    given = load_grasps(args.grasps, hand.spec.dof, hand.spec.name)
    obj, origin = load_sim_object(args.object, args)
    recorded = recorded_origin(args.grasps)
    if recorded is not None and np.abs(recorded - origin).max() > 1e-5:  # 10 um: a resaved file still agrees
        print(f"warning: {args.grasps} was written for a mesh whose centre of mass lies at "
              f"{np.round(recorded, 4).tolist()} m in the grasps' frame; in {args.object}'s frame it lies at "
              f"{np.round(origin, 4).tolist()} m: are these grasps for this object?", file=sys.stderr)
    # simulated in the centred frame, so a mesh file and the same mesh moved anywhere give
    # the same verdicts for the same grasps
    grasps = Grasp(given.t - given.t.new_tensor(origin), given.q, given.theta)
    changes = {"collision": "hull" if args.hull else "parts"}
    if args.friction is not None:
        changes["friction"] = args.friction
    if args.mass is not None:
        changes["object_mass"] = args.mass
    config = SimConfig.preset(args.preset).replace(**changes)
    simulator = GraspSimulator(hand, obj, config)
    results = simulator.evaluate(grasps, progress=len(grasps) > 20 and not args.quiet, workers=args.workers,
                                 execution=execution_from(args), chunk_size=args.chunk_size)
    if not args.quiet:
        directions = len(config.gravity_directions)
        print(f"{'grasp':>6}  {'result':<22}{'held in':>8}{'moved (mm)':>11}{'turned (deg)':>13}{'fingers':>8}"
              f"{'overlap (mm)':>13}  links touching")
        for k, r in enumerate(results):
            verdict = "held" if r.success else r.reason
            links = ", ".join(r.touching_links)
            overlap = r.initial_depth if config.needs_overlap else r.initial_penetration
            print(f"{k:>6}  {verdict:<22}{f'{r.directions_held}/{directions}':>8}{r.object_displacement * 1000:>11.1f}"
                  f"{math.degrees(r.object_rotation):>13.1f}{r.touching_fingers:>8}{overlap * 1000:>13.1f}  {links}")
    held = sum(r.success for r in results)
    wall = sum(r.wall_time for r in results)
    print(f"success rate {success_rate(results):.3f} ({held}/{len(results)}) on {getattr(obj, 'name', args.object)} "
          f"with {hand.spec.name}, success test {config.label()}; {wall:.2f} s simulating")
    if args.out:
        payload = {"hand": hand.spec.name, "object": str(args.object), "grasps": str(args.grasps),
                   "origin": origin.tolist(), "success_test": config.success_test(),
                   "success_rate": success_rate(results), "results": [r.to_dict() for r in results]}
        write_text_atomic(args.out, json.dumps(payload, indent=1) + "\n")
        print(f"wrote {args.out}")
    if args.render:
        from nicag.sim.render import render_grasps

        shown = grasps[:RENDER_LIMIT]
        path = render_grasps(hand, obj, shown, args.render, simulate=True, config=config)
        note = f" (the first {RENDER_LIMIT} grasps)" if len(grasps) > RENDER_LIMIT else ""
        print(f"wrote {path}{note}")
    return 0
