"""Grasp simulation speed: full-protocol evaluations per second per core, and raw MuJoCo
steps per second, for the DLR/HIT Hand II on a decomposed household object.

    python benchmarks/sim.py [--object household/mug_00] [--grasps 60] [--variants] [--append]

Grasps come from a simple sample-and-close: the palm faces the object from a random
direction and roll, backs off until the open hand overlaps the object by under 5 mm,
and each finger closes until it first touches; grasps where fewer than three fingers
reach the object are dropped. They are a realistic mix of holds, slips and drops, and
every one runs the protocol through; their making is not timed. Rates are per CPU second of this process
(time.process_time), so they are per core whatever else the machine runs.
Every run times the headline success test (the default SimConfig) and the paper preset
side by side on the same grasps; --variants also times the settings the defaults were
chosen against; --append adds the table, dated, to benchmarks/README.md under "Simulation".
"""

from __future__ import annotations

from _machine import cpu_name  # benchmarks/_machine.py, beside this script
import argparse
import datetime
import math
import platform
import time
from pathlib import Path

import mujoco
import numpy as np
import torch

import nicag
from nicag.sim import GraspSimulator, SimConfig, success_rate

README = Path(__file__).with_name("README.md")
GRASP_CENTRE = np.array([0.06, 0.0, 0.165])  # DLR hand frame: where fingers and thumb meet around a bottle
FLEX_RATIO = (1.0, 0.8)  # j1 and j2 (= j3) sweep together from the lower limit, j2 a little behind
MIN_FINGERS = 3  # a sampled grasp is kept when at least this many fingers reach the object


def load_object(name: str):
    """A nicag household object (convex parts from CoACD), else a trimesh bottle-sized cylinder."""
    try:
        from nicag.objects import load_object as load

        return load(name)
    except Exception as exc:  # nicag.objects missing or the name unknown: still benchmark
        import trimesh

        print(f"(no nicag object {name!r}: {exc}; using a 3.5 x 20 cm cylinder)")
        return trimesh.creation.cylinder(radius=0.035, height=0.2, sections=32)


def _rotation_facing(direction: np.ndarray, roll: float) -> np.ndarray:
    """Hand rotation whose palm normal (+x) points along -direction, rolled about it."""
    x = -direction / np.linalg.norm(direction)
    helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(helper, x)
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    y, z = math.cos(roll) * y + math.sin(roll) * z, -math.sin(roll) * y + math.cos(roll) * z
    return np.stack([x, y, z], axis=1)


def sample_grasps(simulator: GraspSimulator, count: int, seed: int = 0) -> nicag.Grasp:
    """Sample-and-close grasps (see the module doc), `count` of them."""
    scene, spec = simulator.scene, simulator.hand.spec
    rng = np.random.default_rng(seed)
    opened = spec.couple(spec.pregrasp)
    lower, upper = spec.lower, spec.upper
    names = spec.metadata["fingers"]
    fingers = [[k for k, j in enumerate(spec.joint_names) if j.startswith(f)] for f in names]
    ts, qs, thetas = [], [], []
    while len(ts) < count:
        direction = rng.normal(size=3)
        direction[2] *= 0.5  # mostly from the side, as a bottle on a table is grasped
        direction /= np.linalg.norm(direction)
        rotation = _rotation_facing(direction, rng.uniform(-math.pi, math.pi))
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, rotation.reshape(-1))
        for distance in np.arange(0.0, 0.08, 0.005):
            position = direction * distance - rotation @ GRASP_CENTRE
            scene.place(position, quat, opened)
            _, dist = scene.hand_object_contacts()
            if -dist.min(initial=0.0) < 0.005:
                break
        else:
            continue
        theta, touching = opened.copy(), 0
        for finger, joints in zip(names, fingers):
            j0, j1, j2, j3 = joints
            for s in np.linspace(0.0, 1.0, 41):
                trial = theta.copy()
                trial[j1] = lower[j1] + s * FLEX_RATIO[0] * (upper[j1] - lower[j1])
                trial[j2] = trial[j3] = lower[j2] + s * FLEX_RATIO[1] * (upper[j2] - lower[j2])
                if _finger_touches(scene, position, quat, trial, finger):
                    touching += 1
                    break
            theta = trial
        if touching < MIN_FINGERS:
            continue
        ts.append(position)
        qs.append(quat)
        thetas.append(spec.couple(theta))
    return nicag.Grasp(torch.tensor(np.array(ts)), torch.tensor(np.array(qs)), torch.tensor(np.array(thetas)))


def _finger_touches(scene, position, quat, theta, finger: str) -> bool:
    """Whether a link of `finger` touches the object with the hand posed so."""
    if not scene.hand_touches_object(position, quat, theta):
        return False
    geoms, _ = scene.hand_object_contacts()
    return any(scene.geom_link(g).startswith(finger) for g in geoms)


def time_protocol(simulator: GraspSimulator, grasps: nicag.Grasp) -> dict:
    """Run the protocol on every grasp; CPU-time rates and the outcome counts."""
    simulator.evaluate(grasps[:2])  # warm up
    cpu, wall = time.process_time(), time.perf_counter()
    results = simulator.evaluate(grasps)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    steps = sum(r.sim_time for r in results) / simulator.config.timestep
    reasons = {}
    for r in results:
        reasons[r.reason or "held"] = reasons.get(r.reason or "held", 0) + 1
    held = [r.wall_time for r in results if r.success]
    return {"grasps_per_core_s": len(results) / cpu, "wall_per_grasp_ms": 1000 * wall / len(results),
            "directions_held": float(np.mean([r.directions_held for r in results])),
            "held_ms": 1000 * float(np.mean(held)) if held else float("nan"),
            "protocol_steps_per_core_s": steps / cpu,
            "sim_s_per_grasp": steps * simulator.config.timestep / len(results),
            "success_rate": success_rate(results), "reasons": reasons, "results": results}


def time_raw_steps(simulator: GraspSimulator, grasps: nicag.Grasp, results, steps: int = 1000) -> dict:
    """mj_step rates: the hand alone in the air, and the hand holding the object."""
    scene = simulator.scene
    model, data = scene.model, scene.data
    out = {}
    scene.reset()
    scene.place([0.0, 0.0, 1.0], [1.0, 0, 0, 0], simulator.hand.spec.couple(simulator.hand.spec.closed))
    start = time.process_time()
    mujoco.mj_step(model, data, nstep=steps)
    out["hand alone, closed, in the air"] = steps / (time.process_time() - start)
    held = [k for k, r in enumerate(results) if r.success]
    if held:
        simulator.evaluate(grasps[held[0]])  # leaves the scene holding the object, gravity on
        contacts = data.ncon
        start = time.process_time()
        mujoco.mj_step(model, data, nstep=steps)
        out[f"hand holding the object ({contacts} contacts)"] = steps / (time.process_time() - start)
    return out


DEFAULT = "headline (defaults: 2 ms, pyramidal cones)"
PAPER = "paper preset"
VARIANTS = {
    DEFAULT: {},
    PAPER: "paper",
    "5 no-slip passes": {"noslip_iterations": 5},
    "elliptic cones, impratio 10": {"elliptic_cones": True, "impratio": 10.0},
    "1 ms timestep": {"timestep": 0.001},
    "4 ms timestep": {"timestep": 0.004},
    "object as one convex hull": {"collision": "hull"},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hand", default="dlr_hit2")
    parser.add_argument("--object", default="household/mug_00")
    parser.add_argument("--grasps", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variants", action="store_true", help="also time the alternatives to the defaults")
    parser.add_argument("--append", action="store_true", help="append the table to benchmarks/README.md")
    args = parser.parse_args()

    hand = nicag.load_hand(args.hand)
    obj = load_object(args.object)
    name = getattr(obj, "name", "cylinder")
    parts = len(obj.convex_parts()) if hasattr(obj, "convex_parts") else 1
    base = GraspSimulator(hand, obj)
    grasps = sample_grasps(base, args.grasps, args.seed)
    rows = []
    raw = {}
    for label, changes in VARIANTS.items() if args.variants else [(DEFAULT, {}), (PAPER, "paper")]:
        config = SimConfig.preset(changes) if isinstance(changes, str) else SimConfig(**changes)
        simulator = base if not changes else GraspSimulator(hand, obj, config)
        row = time_protocol(simulator, grasps)
        rows.append((label, row))
        if not changes:
            raw = time_raw_steps(simulator, grasps, row["results"])

    lines = [f"{hand.spec.name} on {name} ({parts} convex parts), {len(grasps)} sample-and-close grasps", "",
             "| settings | grasps/s/core | wall ms/grasp | ms per held grasp | sim s/grasp | steps/s/core (protocol) "
             "| success | directions held | outcomes |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for label, row in rows:
        outcomes = ", ".join(f"{k} {v}" for k, v in sorted(row["reasons"].items()))
        lines.append(f"| {label} | {row['grasps_per_core_s']:.1f} | {row['wall_per_grasp_ms']:.1f} | "
                     f"{row['held_ms']:.1f} | "
                     f"{row['sim_s_per_grasp']:.2f} | {row['protocol_steps_per_core_s']:.0f} | "
                     f"{row['success_rate']:.2f} | {row['directions_held']:.2f} | {outcomes} |")
    lines += ["", "| raw mj_step, default scene | steps/s/core |", "|---|---:|"]
    lines += [f"| {label} | {rate:.0f} |" for label, rate in raw.items()]
    table = "\n".join(lines)
    print(table)
    if args.append:
        cpu = cpu_name()
        stamp = datetime.date.today().isoformat()
        header = "" if README.exists() and "## Simulation" in README.read_text() else "\n## Simulation\n"
        text = (f"{header}\n### {stamp}, {cpu}, Python {platform.python_version()}, MuJoCo {mujoco.__version__}\n\n"
                f"`python benchmarks/sim.py{' --variants' if args.variants else ''} --grasps {args.grasps}`\n\n"
                f"{table}\n")
        with open(README, "a") as handle:
            handle.write(text)
        print(f"appended to {README}")


if __name__ == "__main__":
    main()
