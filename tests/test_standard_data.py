"""The standard dataset that ships with nicag: it is whole, it says how it was made, and a
copy that differs from it by one byte, one object or one place in the order is caught."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from nicag.cli.main import main
from nicag.data.standard import (
    DEFAULT_STANDARD, STANDARD_DATASETS, compare_with_standard, resolve_data, standard_dataset, standard_path)
from nicag.data.storage import open_dataset, validate_dataset
from nicag.errors import InputError


@pytest.fixture()
def copy(tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(standard_path(), out)
    return out


def test_the_shipped_dataset_is_whole_and_records_its_recipe():
    path = standard_path()
    assert validate_dataset(path) == []  # every file's sha256 matches the manifest
    dataset = open_dataset(path)
    standard = standard_dataset(DEFAULT_STANDARD)
    recipe = dataset.manifest["recipe"]
    assert (recipe["grasps"], recipe["min_grasps"], recipe["seed"], recipe["objects"]["set"]) == \
        (standard.grasps, standard.min_grasps, standard.seed, standard.objects)
    assert dataset.manifest["hand"]["name"] == standard.hand and dataset.manifest["complete"]
    assert dataset.success_test()["preset"] == "headline"
    # the remake's synthesis config is the recorded one field for field; a field added to the
    # config since (absent from the record) is set to the value that reproduces it
    remade = standard.synthesis_config().to_dict()
    assert {k: remade[k] for k in recipe["synthesis"]} == recipe["synthesis"]
    assert set(remade) - set(recipe["synthesis"]) == {"switch_contacts"} and remade["switch_contacts"] == 0.0
    assert "--set switch_contacts=0" in standard.command()
    assert len(dataset) == 12
    for name in dataset.order:
        experience = dataset.experience(name)
        # 300 grasps, split 180 / 60 / 60, as the description says
        assert [len(experience.indices(s)) for s in ("train", "val", "test")] == [180, 60, 60]
        assert np.isfinite(experience.grasps.theta.numpy()).all()


def test_a_faithful_copy_compares_equal(copy):
    assert compare_with_standard(copy) == []


def test_one_changed_byte_names_its_object(copy):
    manifest = json.loads((copy / "manifest.json").read_text())
    entry = manifest["experiences"][3]
    path = copy / entry["file"]
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    problems = compare_with_standard(copy)
    assert len(problems) == 1 and problems[0].startswith(f"{entry['name']}: sha256")


def test_a_missing_object_and_another_order_are_reported(copy):
    manifest = json.loads((copy / "manifest.json").read_text())
    dropped = manifest["experiences"].pop(0)
    manifest["order"] = manifest["order"][::-1]
    (copy / "manifest.json").write_text(json.dumps(manifest))
    problems = compare_with_standard(copy)
    assert f"{dropped['name']}: missing" in problems
    assert any(p.startswith("stream order differs") for p in problems) and len(problems) == 2


def test_names_resolve_to_the_shipped_folder_and_paths_stay_paths(tmp_path):
    assert resolve_data(None) == standard_path() == resolve_data(DEFAULT_STANDARD)
    assert resolve_data(tmp_path) == tmp_path
    with pytest.raises(InputError, match="unknown standard dataset 'nope'; standard datasets: household-300-v1"):
        standard_path("nope")


def test_the_cli_lists_checks_and_refuses(copy, capsys):
    assert main(["data", "standard"]) == 0
    listed = capsys.readouterr().out
    assert all(name in listed for name in STANDARD_DATASETS) and "--remake DIR" in listed
    assert main(["data", "standard", "--check", str(copy)]) == 0
    assert "bit for bit (12 experience files)" in capsys.readouterr().out
    (copy / "objects" / sorted(p.name for p in (copy / "objects").iterdir())[0]).write_bytes(b"")
    assert main(["data", "standard", "--check", str(copy)]) == 1
    assert "1 difference(s)" in capsys.readouterr().err
    assert main(["data", "standard", "nope"]) != 0
    assert "unknown standard dataset 'nope'" in capsys.readouterr().err
    # the other data commands take the name where they take a folder
    assert main(["data", "info", DEFAULT_STANDARD]) == 0
    assert "experiences   12; grasps 3600 (train 2160, val 720, test 720)" in capsys.readouterr().out
    assert main(["data", "validate", DEFAULT_STANDARD]) == 0
    assert capsys.readouterr().out.strip() == f"{DEFAULT_STANDARD}: ok"


@pytest.mark.slow
def test_a_bench_without_data_runs_on_the_standard_dataset(tmp_path):
    from nicag.cl.bench import run_bench

    out = run_bench(None, tmp_path / "bench", methods=["finetune"], seeds=[0], orders=[0], epochs=1, min_steps=0,
                    workers=1, progress=False)
    job = json.loads((tmp_path / "bench" / "job.json").read_text())
    assert job["inputs"]["data"]["sha256"] == open_dataset(standard_path()).digest()
    (cell,) = out["cells"]
    plain = cell["R"]["plain"]
    assert len(plain) == 12 and all(len(row) == 12 for row in plain)  # the loss matrix of 12 experiences
