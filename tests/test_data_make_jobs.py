"""`nicag data make` follows the one-job-per-folder rule: what made the dataset is
recorded, other objects or settings are refused by name, bad counts at the boundary."""

from __future__ import annotations

import json

import pytest
import trimesh

from nicag.cli.main import main
from nicag.data.make import make_dataset
from nicag.errors import InputError, JobError

QUICK = dict(objects_limit=2, grasps=5, min_grasps=1, workers=1, progress=False, synthesizer="sample_and_close")


@pytest.fixture
def meshes(tmp_path):
    folder = tmp_path / "meshes"
    folder.mkdir()
    trimesh.creation.icosphere(2, radius=0.025).export(folder / "ball.stl")
    trimesh.creation.box((0.05, 0.06, 0.07)).export(folder / "box.stl")
    return folder


def started(out, meshes, **changes):
    """A dataset run that records its job and stops before its first object."""
    return make_dataset(out, "dlr_hit2", "folder", object_params={"path": str(meshes)}, stop_after=0,
                        **{**QUICK, **changes})


def test_the_dataset_records_its_job_and_refuses_changed_meshes(tmp_path, meshes):
    out = tmp_path / "data"
    started(out, meshes)
    job = json.loads((out / "job.json").read_text())
    assert job["command"] == "nicag data make" and job["inputs"]["objects"]["path"] == str(meshes.resolve())
    assert job["options"]["grasps"] == 5 and job["options"]["hand"]["name"] == "dlr_hit2"
    started(out, meshes)  # the same job continues
    trimesh.creation.icosphere(2, radius=0.03).export(meshes / "ball.stl")
    with pytest.raises(JobError, match=r"input objects: .*meshes \(sha256 .*--restart"):
        started(out, meshes)
    started(out, meshes, restart=True)
    assert json.loads((out / "job.json").read_text())["inputs"]["objects"]["sha256"] != job["inputs"]["objects"]["sha256"]


def test_a_dataset_is_never_made_in_a_run_folder(tmp_path, meshes):
    run = tmp_path / "run"
    run.mkdir()
    (run / "job.json").write_text(json.dumps({"format": "nicag-job", "command": "nicag train"}))
    with pytest.raises(JobError, match="holds the output of `nicag train`"):
        started(run, meshes)
    with pytest.raises(JobError, match="holds the output of `nicag train`"):
        started(run, meshes, restart=True)  # --restart deletes only its own command's output


@pytest.mark.parametrize("value", ["0", "-1"])
def test_bad_min_grasps_is_a_usage_error_naming_the_option(tmp_path, capsys, value):
    with pytest.raises(SystemExit) as caught:
        main(["data", "make", "--hand", "dlr_hit2", "--out", str(tmp_path / "d"), "--min-grasps", value])
    assert caught.value.code == 2 and "argument --min-grasps: must be a positive integer" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_the_python_api_refuses_bad_min_grasps(tmp_path, meshes):
    with pytest.raises(InputError, match="min_grasps must be a positive integer, got -1"):
        started(tmp_path / "d", meshes, min_grasps=-1)
    assert not (tmp_path / "d").exists()


def test_the_folder_set_without_a_path_says_what_is_missing(tmp_path, capsys):
    code = main(["data", "make", "--hand", "dlr_hit2", "--objects", "folder", "--out", str(tmp_path / "d")])
    err = capsys.readouterr().err
    assert code == 1 and "--objects folder needs --objects-path DIR" in err and "path:" not in err
