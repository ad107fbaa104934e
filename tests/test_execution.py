"""The execution backends (nicag.execution): local processes and a real local Ray
instance give the same results; a task whose worker dies is run again and counted once."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest
import trimesh

import execution_tasks as tasks
from nicag.cli.main import main
from nicag.errors import InputError, WorkerLostError
from nicag.execution import ExecutionConfig, available_config, make_backend

HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def ray_instance():
    """A local Ray instance of 2 CPUs for this module; its workers import this folder's modules."""
    ray = pytest.importorskip("ray")
    before = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(HERE), before]))
    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR")
    yield ray
    ray.shutdown()
    if before is None:
        os.environ.pop("PYTHONPATH", None)
    else:
        os.environ["PYTHONPATH"] = before


@pytest.fixture(params=["local", "ray"])
def backend_name(request):
    if request.param == "ray":
        request.getfixturevalue("ray_instance")
    return request.param


def test_results_come_in_submission_order_with_progress(backend_name):
    seen = []
    with make_backend(backend_name, workers=2) as backend:
        assert backend.parallel == 2
        with backend.channel(seen.append) as progress:
            futures = [backend.submit(tasks.square_with_progress, x, progress.sender) for x in range(6)]
            assert [f.result() for f in futures] == [(x, x * x) for x in range(6)]
    assert sorted(seen) == list(range(6))


def test_a_task_that_kills_its_worker_is_run_again_and_counted_once(backend_name, tmp_path):
    with make_backend(backend_name, workers=2) as backend:
        futures = [backend.submit(tasks.dies_on_first_try, x, str(tmp_path)) for x in range(4)]
        assert [f.result() for f in futures] == [(x, x * x) for x in range(4)]
        assert sorted(p.name for p in tmp_path.iterdir()) == [f"ran_{x}" for x in range(4)]  # each died once
        error = backend.submit(tasks.raises, 3).exception()
        assert isinstance(error, ValueError) and "bad item 3" in str(error)  # its own error, not retried
        lost = backend.submit(tasks.always_dies, 5).exception()
        assert isinstance(lost, WorkerLostError) and "always_dies" in str(lost)


def test_one_local_worker_runs_tasks_here():
    with make_backend("local", workers=1) as backend:
        future = backend.submit(tasks.square_with_progress, 3)
        assert future.done() and future.result() == (3, 9)


def test_bad_execution_settings_are_named():
    for kwargs, word in (({"backend": "dask"}, "dask"), ({"cpus_per_task": 0}, "cpus_per_task"),
                         ({"address": "auto"}, "address"), ({"retries": -1}, "retries")):
        with pytest.raises(InputError, match=word):
            ExecutionConfig(**kwargs)
    with pytest.raises(InputError, match="workers"):
        make_backend("local", workers=0)


def test_without_ray_the_ray_backend_says_how_to_install_it(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if it were not installed
    with pytest.raises(InputError, match=r"pip install -e \"\.\[ray\]\""):
        make_backend("ray").__enter__()
    out = tmp_path / "data"
    code = main(["data", "make", "--hand", "dlr_hit2", "--out", str(out), "--objects-limit", "1", "--grasps", "2",
                 "--backend", "ray", "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and "Ray" in err and "pip install" in err and "Traceback" not in err
    assert not out.exists()  # refused before anything is written
    assert main(["data", "make", "--hand", "dlr_hit2", "--out", str(out), "--address", "auto"]) == 1
    assert "--backend ray" in capsys.readouterr().err


def test_a_cluster_address_that_does_not_answer_is_refused_before_anything_is_written(tmp_path, capsys):
    pytest.importorskip("ray")
    out = tmp_path / "data"
    code = main(["data", "make", "--hand", "dlr_hit2", "--out", str(out), "--objects-limit", "1", "--grasps", "2",
                 "--backend", "ray", "--address", "127.0.0.1:1", "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and "127.0.0.1:1" in err and "Traceback" not in err
    assert not out.exists()
    with pytest.raises(InputError, match="HOST:PORT"):
        available_config(ExecutionConfig(backend="ray", address="nowhere"))


# ---- the same numbers from every backend ----------------------------------------------------------
def _fingerprint(path: Path):
    from test_data_make import fingerprint

    return fingerprint(path)


@pytest.fixture(scope="module")
def two_objects():
    from nicag.objects import load_object_set

    household = load_object_set("household")
    return [household["sphere_00"], household["capsule_00"]]


# a small synthesis: a batch of 32 poses, 100 steps (the numbers need not be good, only equal)
SMALL = dict(objects_limit=2, grasps=3, min_grasps=1, workers=2, progress=False,
             synthesis={"batch_size": 32, "steps": 100, "max_attempts": 256, "give_up_after": 64})


@pytest.mark.slow
def test_the_dataset_is_the_same_on_both_backends_even_when_a_worker_dies(ray_instance, two_objects, tmp_path):
    from nicag.data.make import make_dataset

    made = {}
    for name in ("local", "ray"):
        dying = [tasks.make_dies_once(two_objects[0], tmp_path / f"died_{name}")] + two_objects[1:]
        made[name] = tmp_path / name
        make_dataset(made[name], "dlr_hit2", dying, execution=name, **SMALL)
        assert (tmp_path / f"died_{name}").is_file()  # the first object's worker was killed once
        manifest = json.loads((made[name] / "manifest.json").read_text())
        assert sorted(e["name"] for e in manifest["experiences"]) == sorted(o.name for o in two_objects)
    assert _fingerprint(made["local"]) == _fingerprint(made["ray"])  # complete, each object once, the same bytes


def test_chunks_of_grasps_are_judged_as_one_simulator_judges_them(backend_name, dlr):
    from nicag.evaluate import random_wrist_grasps
    from nicag.objects import as_object
    from nicag.sim import SimConfig
    from nicag.sim.simulator import GraspSimulator

    obj = as_object(trimesh.creation.box(extents=(0.05, 0.06, 0.08)), name="box")
    grasps = random_wrist_grasps(dlr, obj, 5, seed=3)
    simulator = GraspSimulator(dlr, obj, SimConfig.preset("paper"))

    def plain(results):
        return [{k: v for k, v in r.to_dict().items() if k != "wall_time"} for r in results]

    alone = plain(simulator.evaluate(grasps))
    assert plain(simulator.evaluate(grasps, workers=2, execution=backend_name, chunk_size=2)) == alone


@pytest.fixture(scope="module")
def stream_data(tmp_path_factory, dlr):
    from nicag.data.importer import import_grasps
    from nicag.evaluate import random_wrist_grasps
    from nicag.objects import as_object

    path = tmp_path_factory.mktemp("bench") / "data"
    shapes = (trimesh.creation.cylinder(radius=0.035, height=0.12), trimesh.creation.icosphere(radius=0.04))
    for k, mesh in enumerate(shapes):
        obj = as_object(mesh, name=f"shape_{k}", center=True)
        g = random_wrist_grasps(dlr, obj, 20, seed=k)
        import_grasps(path, dlr, obj, g.t.numpy(), g.q.numpy(), g.theta.numpy(), points=64)
    return path


@pytest.fixture(scope="module")
def serial_bench(stream_data, tmp_path_factory):
    from nicag.cl.bench import run_bench

    out = tmp_path_factory.mktemp("bench_serial") / "bench"
    return run_bench(stream_data, out, methods=["finetune", "er"], buffers=[8], epochs=2, workers=1, progress=False)


def test_bench_numbers_are_the_same_on_every_backend(backend_name, stream_data, serial_bench, tmp_path):
    from nicag.cl.bench import run_bench

    got = run_bench(stream_data, tmp_path / "bench", methods=["finetune", "er"], buffers=[8], epochs=2, workers=2,
                    execution=backend_name, progress=False)
    assert [(r["key"], r["R"]) for r in got["cells"]] == [(r["key"], r["R"]) for r in serial_bench["cells"]]
    assert json.loads((tmp_path / "bench" / "cells" / "er_m8_s0_o0" / "result.json").read_text())["R"] == \
        serial_bench["cells"][1]["R"]


def test_sim_eval_judges_chunks_on_workers_with_the_same_verdicts(backend_name, dlr, tmp_path, capsys):
    import numpy as np

    from nicag.evaluate import random_wrist_grasps
    from nicag.objects import as_object

    mesh = trimesh.creation.box(extents=(0.05, 0.06, 0.08))
    mesh.export(tmp_path / "box.stl")
    g = random_wrist_grasps(dlr, as_object(mesh, name="box"), 4, seed=1)
    np.savez(tmp_path / "grasps.npz", t=g.t.numpy(), q=g.q.numpy(), theta=g.theta.numpy())
    common = ["sim", "eval", "--object", str(tmp_path / "box.stl"), "--grasps", str(tmp_path / "grasps.npz"),
              "--preset", "paper"]
    outputs = []
    for extra in ([], ["--workers", "2", "--chunk-size", "1", "--backend", backend_name]):
        assert main(common + extra + ["--out", str(tmp_path / f"{len(extra)}.json")]) == 0
        outputs.append(json.loads((tmp_path / f"{len(extra)}.json").read_text()))
    capsys.readouterr()
    serial, parallel = ([(r["success"], r["reason"]) for r in o["results"]] for o in outputs)
    assert serial == parallel and outputs[0]["success_rate"] == outputs[1]["success_rate"]


def test_ray_runs_at_most_workers_tasks_at_once(ray_instance):
    with make_backend("ray", workers=1) as backend:  # on an instance of 2 CPUs
        spans = sorted(f.result() for f in [backend.submit(tasks.sleep_span, 0.5) for _ in range(3)])
    assert all(later[0] >= earlier[1] for earlier, later in zip(spans, spans[1:])), spans
