"""`data make` is resumable: a stopped or killed run continues to the same dataset, and a
finished one is left alone."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import trimesh

from nicag.cli.main import main
from nicag.errors import JobError
from nicag.data.make import make_dataset
from nicag.data.storage import open_dataset, validate_dataset
from nicag.objects import load_object_set

SMALL = dict(objects_limit=2, grasps=5, min_grasps=1, workers=1, progress=False)


@pytest.fixture(scope="module")
def objects():
    household = load_object_set("household")
    return [household["sphere_00"], household["capsule_00"]]


def fingerprint(path):
    """What must agree between two runs: experiences, their files, the order (not timings)."""
    manifest = json.loads((path / "manifest.json").read_text())
    entries = [(e["name"], e["file"], e["sha256"], e["grasps"], e["seed"], e["attempts"]) for e in manifest["experiences"]]
    files = {p.name: p.read_bytes() for p in sorted((path / "objects").glob("*.npz"))}
    return entries, manifest["order"], manifest["skipped"], manifest["complete"], files


@pytest.fixture(scope="module")
def uninterrupted(objects, tmp_path_factory):
    out = tmp_path_factory.mktemp("make") / "whole"
    make_dataset(out, "dlr_hit2", objects, **SMALL)
    return out


def test_a_stopped_run_resumes_to_the_same_dataset(objects, uninterrupted, tmp_path):
    out = tmp_path / "stopped"
    first = make_dataset(out, "dlr_hit2", objects, stop_after=1, **SMALL)
    assert len(first) == 1 and not first.complete and validate_dataset(out) == []
    kept = (out / "objects" / "household__sphere_00.npz").read_bytes()
    finished = make_dataset(out, "dlr_hit2", objects, **SMALL)
    assert finished.complete and len(finished) == 2
    assert (out / "objects" / "household__sphere_00.npz").read_bytes() == kept  # nothing written twice
    assert fingerprint(out) == fingerprint(uninterrupted)


def test_a_finished_dataset_is_left_alone(objects, uninterrupted):
    manifest = uninterrupted / "manifest.json"
    before = (manifest.read_bytes(), manifest.stat().st_mtime_ns)
    start = time.perf_counter()
    dataset = make_dataset(uninterrupted, "dlr_hit2", objects, **SMALL)
    assert time.perf_counter() - start < 5 and dataset.complete
    assert (manifest.read_bytes(), manifest.stat().st_mtime_ns) == before


def test_other_settings_are_refused(objects, uninterrupted, tmp_path):
    with pytest.raises(JobError, match="another `nicag data make` job .*grasps: 5, now 6.*--restart"):
        make_dataset(uninterrupted, "dlr_hit2", objects, **{**SMALL, "grasps": 6})
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(JobError, match="not the output of `nicag data make`"):
        make_dataset(tmp_path, "dlr_hit2", objects, **SMALL)


def test_datasets_record_the_success_test_and_refuse_another(objects, uninterrupted):
    from nicag.data.make import PRESETS
    from nicag.data.storage import open_dataset
    from nicag.sim import PROTOCOL_FIELDS, SIM_PRESETS, SimConfig

    assert open_dataset(uninterrupted).success_test() == SimConfig().success_test()
    # continuing the folder with grasps judged by the paper's protocol is another job
    paper, headline = SIM_PRESETS["paper"], SIM_PRESETS["headline"]
    rules = {name: getattr(paper, name) for name in PROTOCOL_FIELDS if getattr(paper, name) != getattr(headline, name)}
    lenient = PRESETS["quick"].optimize.replace(sim=rules)
    assert lenient.sim_config().success_test()["preset"] == "paper"
    with pytest.raises(JobError, match="success_test"):
        make_dataset(uninterrupted, "dlr_hit2", objects, synthesis=lenient, **SMALL)


def test_objects_with_too_few_grasps_are_skipped_and_recorded(objects, tmp_path):
    dataset = make_dataset(tmp_path / "d", "dlr_hit2", objects[:1], objects_limit=1, grasps=5, min_grasps=5, workers=1,
                           progress=False, synthesis={"max_attempts": 3})
    assert len(dataset) == 0 and dataset.complete
    skipped = dataset.manifest["skipped"]
    assert skipped[0]["name"] == "household/sphere_00" and skipped[0]["attempts"] == 3 and "fewer than 5" in skipped[0]["reason"]


def _recorded(folder) -> int:
    """Experiences the manifest in `folder` lists so far (0 before it exists)."""
    try:
        return len(json.loads((folder / "manifest.json").read_text()).get("experiences", []))
    except (OSError, ValueError):
        return 0


@pytest.mark.slow
def test_a_killed_cli_run_resumes_to_the_same_dataset(tmp_path):
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.icosphere(3, radius=0.025).export(meshes / "ball.stl")
    trimesh.creation.capsule(height=0.06, radius=0.022).export(meshes / "pill.stl")
    trimesh.creation.cylinder(radius=0.025, height=0.09).export(meshes / "rod.stl")
    args = ["data", "make", "--hand", "dlr_hit2", "--objects", "folder", "--objects-path", str(meshes),
            "--objects-limit", "3", "--grasps", "5", "--min-grasps", "1", "--workers", "1", "--quiet"]
    killed = tmp_path / "killed"
    process = subprocess.Popen([sys.executable, "-m", "nicag.cli.main", *args, "--out", str(killed)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.time() + 120
        # kill once the manifest records a finished object (its file is written just before)
        while not _recorded(killed) and time.time() < deadline and process.poll() is None:
            time.sleep(0.05)
        assert process.poll() is None, "the run ended before it could be killed"
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    partial = open_dataset(killed)
    assert not partial.complete and 1 <= len(partial) < 3
    assert main([*args, "--out", str(killed)]) == 0
    assert main([*args, "--out", str(tmp_path / "whole")]) == 0
    assert fingerprint(killed) == fingerprint(tmp_path / "whole")
    assert validate_dataset(killed) == []
