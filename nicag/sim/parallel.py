"""The success test of many grasps in chunks, on worker processes or Ray (nicag.execution).

Each grasp is simulated from the same compiled, reset scene, so a grasp's verdict does not
depend on which worker judged it or on what it judged before: the results equal
GraspSimulator.evaluate's, in the same order.
"""

from __future__ import annotations

import numpy as np

DEFAULT_CHUNK = 16

# in a worker: the simulator of the last (hand, object, config) it judged, built once
_cached: dict = {}


def _simulator(simulator_class, hand_spec, obj, config):
    """The worker's simulator; its class comes with the task (the caller's, so that this
    module does not import nicag.sim.simulator, which calls it)."""
    key = (simulator_class, hand_spec.name, _object_key(obj), config)
    if _cached.get("key") != key:
        _cached.clear()
        _cached.update(key=key, simulator=simulator_class(hand_spec, obj, config))
    return _cached["simulator"]


def _object_key(obj) -> tuple:
    from nicag.sim.object_body import object_mesh

    mesh = object_mesh(obj)
    return (getattr(obj, "name", None), mesh.vertices.tobytes(), mesh.faces.tobytes())


def _evaluate_chunk(simulator_class, hand_spec, obj, config, t, q, theta, stop_at_failure: bool):
    return _simulator(simulator_class, hand_spec, obj, config).evaluate_arrays(t, q, theta,
                                                                             stop_at_failure=stop_at_failure)


def evaluate_chunks(simulator, t: np.ndarray, q: np.ndarray, theta: np.ndarray, workers: int | None, execution=None,
                    chunk_size: int = DEFAULT_CHUNK, progress: bool = False, stop_at_failure: bool = False) -> list:
    """GraspResults of the grasps (t, q, theta arrays) on simulator's hand, object and test,
    `chunk_size` grasps per task on the backend."""
    from concurrent.futures import FIRST_COMPLETED, wait

    from nicag.errors import InputError
    from nicag.execution import make_backend, set_single_thread

    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise InputError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    starts = list(range(0, len(t), chunk_size))
    from tqdm.auto import tqdm

    bar = tqdm(total=len(t), unit="grasp", desc="simulating", disable=not progress, dynamic_ncols=True)
    chunks: dict = {}
    try:
        with make_backend(execution, workers, set_single_thread) as backend:
            spec, obj, config = simulator.hand.spec, simulator.object, simulator.config
            todo = list(starts)
            running = {}
            while todo or running:
                while todo and len(running) < backend.parallel:
                    s = todo.pop(0)
                    running[backend.submit(_evaluate_chunk, type(simulator), spec, obj, config, t[s:s + chunk_size],
                                           q[s:s + chunk_size], theta[s:s + chunk_size], stop_at_failure)] = s
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in done:
                    s = running.pop(future)
                    chunks[s] = future.result()
                    bar.update(len(chunks[s]))
    finally:
        bar.close()
    return [result for s in starts for result in chunks[s]]
