"""IID-Offline through `nicag train` on a small imported dataset."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import torch
import trimesh

from nicag.data.importer import import_grasps
from nicag.evaluate import random_wrist_grasps
from nicag.model import load_checkpoint
from nicag.objects import as_object


def small_dataset(hand, path):
    for k, mesh in enumerate((trimesh.creation.cylinder(radius=0.035, height=0.12),
                              trimesh.creation.box(extents=(0.05, 0.07, 0.1)))):
        obj = as_object(mesh, name=f"shape_{k}", center=True)
        g = random_wrist_grasps(hand, obj, 30, seed=k)
        import_grasps(path, hand, obj, g.t.numpy(), g.q.numpy(), g.theta.numpy(), points=256)
    return path


def run(*args):
    return subprocess.run([sys.executable, "-m", "nicag.cli.main", *args], capture_output=True, text=True)


def test_train_cli_writes_a_run_and_is_idempotent(dlr, tmp_path):
    data = small_dataset(dlr, tmp_path / "data")
    out = tmp_path / "run"
    done = run("train", "--data", str(data), "--out", str(out), "--epochs", "3")
    assert done.returncode == 0, done.stderr
    for name in ("model.pt", "log.jsonl", "loss.png", "summary.json"):
        assert (out / name).exists(), name
    assert not (out / "state.pt").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["epochs_run"] == 3 and set(summary["test_loss_per_experience"]) == {"shape_0", "shape_1"}
    assert len((out / "log.jsonl").read_text().splitlines()) == 3
    model = load_checkpoint(out)
    assert model.config.num_points == 256 and len(model.checkpoint_extra["history"]) == 3
    from nicag.train import stalled

    # three epochs may or may not leave the mean grasp; the warning says which, on stderr
    assert ("warning" in summary) == stalled(model.checkpoint_extra["history"])
    assert ("warning:" in done.stderr) == ("warning" in summary)
    again = run("train", "--data", str(data), "--out", str(out), "--epochs", "3")
    assert again.returncode == 0 and len((out / "log.jsonl").read_text().splitlines()) == 3


def test_train_cli_refuses_a_missing_dataset(tmp_path):
    bad = run("train", "--data", str(tmp_path / "nothing"), "--out", str(tmp_path / "run"))
    assert bad.returncode == 1 and "nothing" in bad.stderr and "Traceback" not in bad.stderr


def test_train_offline_is_the_offline_strategy_and_trains_what_train_model_trains(dlr, tmp_path):
    """`nicag train` runs the `offline` strategy through the template's loop; with the same
    seed it gives, bit for bit, the model of `train_model` on the dataset's union."""
    import dataclasses

    from nicag.data.storage import open_dataset
    from nicag.model import GraspCVAE, make_model_config
    from nicag_plugins.offline import train_offline, union_samples
    from nicag.train import TRAIN_PRESETS, train_model

    data = small_dataset(dlr, tmp_path / "data")
    summary = train_offline(data, tmp_path / "run", epochs=3, seed=4, progress=False)
    dataset = open_dataset(data)
    config = dataclasses.replace(TRAIN_PRESETS["quick"], epochs=3, seed=4)
    torch.manual_seed(4)
    model = GraspCVAE(dlr, make_model_config("quick", num_points=256))
    history = train_model(model, union_samples(dataset, "train"), union_samples(dataset, "val"), config,
                          progress=False)
    trained = load_checkpoint(tmp_path / "run")
    assert all(torch.equal(v, model.state_dict()[k]) for k, v in trained.state_dict().items())
    logged = [json.loads(line) for line in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert [r["val_total"] for r in logged] == [r["val_total"] for r in history]
    assert [r["train_loss"] for r in logged] == [r["train_loss"] for r in history]
    assert summary["epochs_run"] == 3
