"""`nicag train --out` an existing run: the same job continues and says so; any other
(other data, other options, a missing dataset) is refused naming the difference, and
nothing is claimed that was not written."""

from __future__ import annotations

import json

import pytest

from nicag.cli.main import main
from nicag.data.storage import new_manifest, validate_dataset, write_manifest
from nicag.errors import InputError, JobError
from nicag_plugins.offline import train_offline
from test_offline import small_dataset


@pytest.fixture(scope="module")
def datasets(dlr, tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    first = small_dataset(dlr, root / "first")
    second = root / "second"
    from nicag.data.importer import import_grasps
    from nicag.evaluate import random_wrist_grasps
    from nicag.objects import as_object
    import trimesh

    obj = as_object(trimesh.creation.icosphere(radius=0.04), name="ball", center=True)
    g = random_wrist_grasps(dlr, obj, 30, seed=7)
    import_grasps(second, dlr, obj, g.t.numpy(), g.q.numpy(), g.theta.numpy(), points=256)
    return first, second


@pytest.fixture(scope="module")
def finished(datasets, tmp_path_factory):
    run = tmp_path_factory.mktemp("runs") / "run"
    assert main(["train", "--data", str(datasets[0]), "--out", str(run), "--epochs", "1"]) == 0
    return run


def train(capsys, *args):
    code = main(["train", *args])
    out = capsys.readouterr()
    return code, out.out, out.err


def snapshot(run):
    return {p.name: p.read_bytes() for p in sorted(run.iterdir())}


def test_the_run_records_what_made_it(finished, datasets):
    job = json.loads((finished / "job.json").read_text())
    assert job["command"] == "nicag train" and job["inputs"]["data"]["path"] == str(datasets[0].resolve())
    assert len(job["inputs"]["data"]["sha256"]) == 64
    assert job["options"] == {"strategy": "iid_offline", "preset": "quick", "epochs": 1, "seed": 0}
    assert job["code"]["nicag"] and "argv" in job


def test_the_same_finished_job_is_not_trained_again_nor_claimed_written(finished, datasets, capsys):
    before = snapshot(finished)
    code, out, err = train(capsys, "--data", str(datasets[0]), "--out", str(finished), "--epochs", "1")
    assert code == 0 and "wrote" not in out and "finished before, nothing to do" in err
    assert snapshot(finished) == before


@pytest.mark.parametrize("change, named", [
    (("--epochs", "2"), "epochs: 1, now 2"),
    (("--epochs", "1", "--seed", "3"), "seed: 0, now 3"),
    (("--epochs", "1", "--preset", "paper"), 'preset: "quick", now "paper"'),
])
def test_other_options_are_refused_naming_the_difference_and_the_flag(finished, datasets, capsys, change, named):
    before = snapshot(finished)
    code, out, err = train(capsys, "--data", str(datasets[0]), "--out", str(finished), *change)
    assert code == 1 and named in err and "--restart" in err and "wrote" not in out
    assert snapshot(finished) == before


def test_another_or_a_missing_dataset_is_refused(finished, datasets, capsys, tmp_path):
    before = snapshot(finished)
    code, out, err = train(capsys, "--data", str(datasets[1]), "--out", str(finished), "--epochs", "1")
    assert code == 1 and "input data:" in err and str(datasets[1].resolve()) in err and "--restart" in err
    code, out, err = train(capsys, "--data", str(tmp_path / "nothing"), "--out", str(finished), "--epochs", "1")
    assert code == 1 and "nothing" in err and "wrote" not in out
    assert snapshot(finished) == before


def test_restart_starts_over(finished, datasets, capsys, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(finished, run)
    code, out, err = train(capsys, "--data", str(datasets[1]), "--out", str(run), "--epochs", "2", "--restart")
    assert code == 0 and "wrote" in out
    summary = json.loads((run / "summary.json").read_text())
    assert summary["dataset"] == str(datasets[1].resolve()) and summary["epochs_run"] == 2
    assert json.loads((run / "job.json").read_text())["options"]["epochs"] == 2


def test_a_killed_run_resumes_only_as_the_same_job(datasets, tmp_path, monkeypatch):
    import nicag.train

    saved = nicag.train._save_state

    def killed_after_two_epochs(path, **state):
        saved(path, **state)
        if len(state["history"]) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(nicag.train, "_save_state", killed_after_two_epochs)
    run = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        train_offline(datasets[0], run, epochs=3, progress=False)
    monkeypatch.setattr(nicag.train, "_save_state", saved)
    assert (run / "state.pt").is_file() and not (run / "summary.json").exists()
    with pytest.raises(JobError, match="epochs: 3, now 8"):
        train_offline(datasets[1], run, epochs=8, progress=False)
    messages = []
    summary = train_offline(datasets[0], run, epochs=3, progress=False, log=messages.append)
    assert any("resuming at epoch 3 of 3" in m for m in messages)
    assert summary["epochs_run"] == 3 and summary["dataset"] == str(datasets[0].resolve())
    assert [json.loads(line)["epoch"] for line in (run / "log.jsonl").read_text().splitlines()] == [1, 2, 3]


def test_a_run_is_never_written_into_a_dataset_folder(datasets, capsys):
    before = sorted(p.name for p in datasets[0].rglob("*"))
    code, out, err = train(capsys, "--data", str(datasets[0]), "--out", str(datasets[0]), "--epochs", "1")
    assert code == 1 and "it is a nicag dataset" in err
    code, out, err = train(capsys, "--data", str(datasets[0]), "--out", str(datasets[0] / "run"), "--epochs", "1")
    assert code == 1 and "inside" in err
    assert sorted(p.name for p in datasets[0].rglob("*")) == before


@pytest.mark.parametrize("epochs", ["0", "-3", "two"])
def test_bad_epoch_counts_are_usage_errors_naming_the_option(datasets, capsys, tmp_path, epochs):
    with pytest.raises(SystemExit) as caught:
        main(["train", "--data", str(datasets[0]), "--out", str(tmp_path / "run"), "--epochs", epochs])
    assert caught.value.code == 2 and "argument --epochs: must be a positive integer" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_the_python_api_refuses_bad_epoch_counts_too(datasets, tmp_path):
    for epochs in (0, -3, 2.5):
        with pytest.raises(InputError, match="epochs must be a positive integer"):
            train_offline(datasets[0], tmp_path / "run", epochs=epochs, progress=False)
    assert not (tmp_path / "run").exists()


def test_an_empty_dataset_is_refused_by_validate_and_train(dlr, tmp_path, capsys):
    empty = tmp_path / "empty"
    write_manifest(empty, new_manifest(dlr, "nicag data make", {}, {}, 256))
    assert any("no experiences" in p for p in validate_dataset(empty))
    assert main(["data", "validate", str(empty)]) == 1
    code, out, err = train(capsys, "--data", str(empty), "--out", str(tmp_path / "run"), "--epochs", "1")
    assert code == 1 and "has no experiences" in err and "Traceback" not in err
    assert not (tmp_path / "run").exists()  # a failed start leaves no folder behind
