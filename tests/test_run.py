"""`nicag run`: the closed loop end to end on the tiny preset (real synthesis, training,
simulation), its run folder, a kill and resume, the report in a real browser, the
application API on a user's mesh, and bad input refused before anything is written."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from nicag.cli.main import main

# one object whose grasps come quickly, one unseen; threshold 1: any failure re-queues it
TINY = ["--preset", "tiny", "--objects", "household/sphere_00", "--unseen", "adversarial", "--threshold", "1",
        "--workers", "1", "--quiet"]


def _cli(args, cwd=None):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa")}
    return subprocess.Popen([sys.executable, "-m", "nicag.cli.main", "run", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "tiny"
    process = _cli([*TINY, "--out", str(out)])
    stdout, stderr = process.communicate(timeout=900)
    assert process.returncode == 0, stderr
    return out, stdout


def _numbers(out: Path) -> dict:
    summary = json.loads((out / "summary.json").read_text())
    return {k: summary[k] for k in ("experiences", "R", "metrics", "tables45", "final", "random_wrists", "requeues")}


@pytest.mark.slow
def test_the_run_folder_holds_checkpoints_metrics_report_and_pictures_that_agree(finished_run):
    out, stdout = finished_run
    summary = json.loads((out / "summary.json").read_text())
    experiences = summary["experiences"]
    # the object failed (threshold 1), so it came back once with fresh data, and only once
    assert experiences == ["household/sphere_00", "household/sphere_00@2"]
    assert [e["object"] for e in summary["requeues"]] == ["household/sphere_00"]
    assert "after experience 1" in summary["requeues"][0]["reason"]
    checkpoints = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert checkpoints == ["experience_000.pt", "experience_001.pt"]
    records = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["key"] for r in records] == experiences
    for r in records:  # the collapse check ran after every experience; its warning is in the report
        assert isinstance(r["collapse"], str)
        assert not r["collapse"] or r["collapse"] in (out / "report.md").read_text()
    # the loss matrix is the records' test losses, and the tables are the last record's judging
    assert summary["R"][1] == records[1]["test_losses"] and summary["R"][0][0] == records[0]["test_losses"][0]
    assert summary["final"]["seen"] == records[-1]["seen"] and list(summary["final"]["unseen"]) == ["adversarial/c0_d0"]
    rates = [q["success_rate"] for q in records[-1]["seen"].values()]
    assert summary["tables45"][0]["success_rate"] == pytest.approx(np.mean(rates))
    assert all("refined" in q for q in records[-1]["seen"].values())  # the tiny preset refines too
    assert "model + refinement" in (out / "report.md").read_text()
    # the tiny preset refines 5 and 20 steps; the record keeps the number at which the seen
    # object's refined grasps held most above random wrists refined the same way
    for r in records:
        name, seen_q = next(iter(r["seen"].items()))
        floor = summary["random_wrists"][name]["refined_by_steps"]
        margin = {int(s): q["success_rate"] - floor[s]["success_rate"] for s, q in seen_q["refined_by_steps"].items()}
        assert set(margin) == {5, 20}
        assert r["refine_steps"] == (20 if margin[20] >= margin[5] else 5)
        for q in [*r["seen"].values(), *r["unseen"].values()]:
            assert q["refined"] == q["refined_by_steps"][str(r["refine_steps"])]
    assert summary["refine_steps"] == records[-1]["refine_steps"] and set(summary["refine_budgets"]) == {"5", "20"}
    assert "Refinement budget" in (out / "report.md").read_text()
    for q in records[-1]["seen"].values():
        assert q["n"] == 4 and 0 <= q["success_rate"] <= q["paper_success_rate"] + 1e-9 or q["success_rate"] <= 1
    # the data files are the ones the index names, with their checksums
    from nicag.checksum import sha256_file

    index = json.loads((out / "data" / "index.json").read_text())
    for key in experiences:
        assert sha256_file(out / index[key]["file"]) == index[key]["sha256"]
    assert index["household/sphere_00"]["seed"] != index["household/sphere_00@2"]["seed"]  # fresh data
    report = (out / "report.md").read_text()
    assert "re-queue" in report.lower() and "household/sphere_00@2" in report and "Tables 4 and 5" in report
    pictures = {p.name for p in (out / "pictures").iterdir()}
    assert {"loss_matrix.png", "average_loss.png", "forgetting.png", "success_rate.png", "penetration.png"} <= pictures
    assert any(name.startswith("grasps_") for name in pictures)
    for name in pictures:
        assert f"pictures/{name}" in report
    assert "2 experiences (1 re-queued)" in stdout


@pytest.mark.slow
def test_a_run_killed_at_a_random_point_resumes_to_the_same_numbers(finished_run, tmp_path):
    reference, _ = finished_run
    out = tmp_path / "killed"
    process = _cli([*TINY, "--out", str(out)])
    time.sleep(random.Random().uniform(6, 30))
    process.send_signal(signal.SIGKILL)
    process.communicate()
    if not (out / "job.json").exists():  # killed before it started: nothing to resume
        pytest.skip("killed before the run folder was made")
    again = _cli([*TINY, "--out", str(out), "--resume"])
    _, stderr = again.communicate(timeout=900)
    assert again.returncode == 0, stderr
    assert _numbers(out) == _numbers(reference)


@pytest.mark.slow
def test_the_html_report_shows_every_picture_and_table_in_a_browser(finished_run, tmp_path):
    out, _ = finished_run
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed (.ci/run installs Debian's package)")
        pytest.skip("no chromium on this machine")
    page = (out / "report.html").resolve().as_uri()
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", f"--user-data-dir={tmp_path / 'profile'}"]
    shot = tmp_path / "report.png"
    subprocess.run([browser, *flags, "--window-size=1200,2400", f"--screenshot={shot}", page], timeout=120,
                   capture_output=True, check=True)
    from PIL import Image

    image = np.asarray(Image.open(shot).convert("L"))
    assert image.shape == (2400, 1200) and image.std() > 10  # a page, not a blank
    dom = subprocess.run([browser, *flags, "--dump-dom", page], timeout=120, capture_output=True, text=True,
                         check=True).stdout
    images = dom.count("<img ")
    assert images >= 6 and f'data-images-loaded="{images} of {images}"' in dom  # every picture decoded
    assert dom.count("<table>") >= 4 and "success rate (headline)" in dom and "random wrists" in dom


@pytest.mark.slow
def test_load_run_generates_and_judges_grasps_in_the_frame_of_a_users_mesh(finished_run):
    import nicag
    from nicag.evaluate import GraspQuality

    out, _ = finished_run
    run = nicag.load_run(out)
    assert run.finished and run.hand.spec.name == "dlr_hit2"
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    moved = sphere.copy()
    moved.apply_translation([0.5, -0.3, 0.2])
    here, there = run.generate(sphere, 3, seed=2), run.generate(moved, 3, seed=2)
    assert torch.allclose(there.t - here.t, torch.tensor([0.5, -0.3, 0.2], dtype=here.t.dtype), atol=1e-6)
    assert torch.allclose(there.theta, here.theta)
    quality = run.evaluate(moved, there)
    assert isinstance(quality, GraspQuality) and quality.n == 3
    assert quality.success_rate == run.evaluate(sphere, here).success_rate
    refined = run.generate(moved, 3, seed=2, refine=5)
    assert refined.t.shape == (3, 3) and not torch.allclose(refined.t, there.t.double())
    assert np.linalg.norm(refined.t.numpy().mean(0) - [0.5, -0.3, 0.2]) < 0.3  # still around the moved mesh
    cloud = run.generate(np.asarray(moved.sample(500)), 2)
    assert cloud.t.shape == (2, 3) and np.linalg.norm(cloud.t.numpy().mean(0) - [0.5, -0.3, 0.2]) < 0.3
    with pytest.raises(nicag.errors.InputError, match="NaN"):
        run.generate(np.full((100, 3), np.nan), 2)
    with pytest.raises(nicag.errors.InputError, match="mesh"):
        run.generate(np.asarray(moved.sample(500)), 2, refine=True)


def test_load_run_takes_its_unseen_objects_by_name_as_the_run_judged_them(finished_run):
    import nicag
    from nicag.model.generate import generate_grasps
    from nicag.objects import load_object, load_object_set

    out, _ = finished_run
    run = nicag.load_run(out)
    name = "adversarial/c0_d0"  # the run's unseen object, made from the adversarial set of seed 1
    judged = load_object_set("adversarial", n=1, seed=1)[name]
    other = load_object(name)  # seed 0: another shape of the same name
    assert abs(judged.mesh.volume - other.mesh.volume) > 1e-6
    by_name, by_object = run.generate(name, 3, seed=4), generate_grasps(run.model, judged, n=3, seed=4)
    assert torch.equal(by_name.t, by_object.t) and torch.equal(by_name.theta, by_object.theta)
    named, given = run.evaluate(name, by_name), run.evaluate(judged, by_name)
    assert named.penetration_depth_cm == given.penetration_depth_cm
    assert named.penetration_volume_cm3 == given.penetration_volume_cm3
    assert named.object_name == given.object_name == name


# ---- bad input: one line naming the problem, exit 1, nothing written --------------------------------------
def _refused(args, capsys, *expected):
    assert main(["run", "--quiet", *args]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("nicag: error:") and "Traceback" not in err and len(err.splitlines()) == 1, err
    for text in expected:
        assert text in err, err
    return err


def test_unknown_hand_strategy_and_missing_objects_are_refused(tmp_path, capsys):
    out = tmp_path / "run"
    _refused(["--hand", "no_such_hand", "--out", str(out)], capsys, "no_such_hand", "dlr_hit2")
    _refused(["--strategy", "no-such-strategy", "--out", str(out)], capsys, "no-such-strategy", "ni-wl-rm-kd")
    _refused(["--objects", str(tmp_path / "missing.stl"), "--out", str(out)], capsys, "missing.stl", "--objects")
    _refused(["--objects", "household/no_such_thing", "--out", str(out)], capsys, "no_such_thing")
    assert not out.exists()


def test_a_mesh_that_is_not_watertight_is_refused(tmp_path, capsys):
    box = trimesh.creation.box((0.05, 0.06, 0.07))
    path = tmp_path / "half_box.stl"
    trimesh.Trimesh(box.vertices, box.faces[:6], process=False).export(path)
    _refused(["--objects", str(path), "--out", str(tmp_path / "run")], capsys, "half_box.stl")
    assert not (tmp_path / "run").exists()


def test_an_existing_run_folder_is_not_overwritten_without_resume(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    _refused(["--out", str(out)], capsys, str(out), "--resume")
    assert [p.name for p in out.iterdir()] == ["notes.txt"] and (out / "notes.txt").read_text() == "mine"
    _refused(["--out", str(tmp_path / "nothing"), "--resume"], capsys, "no run to resume")


def test_an_unwritable_output_folder_is_named(tmp_path, capsys):
    if os.geteuid() == 0:
        locked = Path("/proc/nicag-run")  # root writes anywhere but there
    else:
        parent = tmp_path / "locked"
        parent.mkdir()
        parent.chmod(0o500)
        locked = parent / "run"
    _refused(["--objects", "household/sphere_00", "--out", str(locked)], capsys, str(locked))


def test_a_dataset_of_another_hand_is_refused(tmp_path, capsys, test_gripper_hand):
    from test_data_helpers import fake_experience
    from test_data_storage import make_dataset_dir

    data = make_dataset_dir(tmp_path / "data", test_gripper_hand, [fake_experience(test_gripper_hand)])
    _refused(["--data", str(data), "--out", str(tmp_path / "run")], capsys, "test_gripper", "dlr_hit2")
    assert not (tmp_path / "run").exists()


@pytest.fixture
def test_gripper_hand():
    import nicag

    return nicag.load_hand("test_gripper")


def test_resume_with_other_options_names_the_difference(tmp_path, capsys):
    from nicag.jobs import Job
    from nicag.run.loop import prepare
    from nicag.io import write_text_atomic

    # a run folder's record, as `nicag run` writes it before its first experience
    out = tmp_path / "run"
    setup = prepare(objects="household/sphere_00", unseen="none", preset="tiny", workers=1)
    from nicag.run.inputs import objects_digest

    job = Job("nicag run", {"objects": {"path": None, "sha256": objects_digest(setup.objects)},
                            "unseen": {"path": None, "sha256": objects_digest(setup.unseen)}}, setup.options())
    write_text_atomic(out / "job.json", json.dumps(job.record()))
    _refused(["--objects", "household/sphere_00", "--unseen", "none", "--preset", "tiny", "--workers", "1",
              "--seed", "3", "--out", str(out), "--resume"], capsys, "seed: 0, now 3", "new --out folder")
    assert sorted(p.name for p in out.iterdir()) == ["job.json"]


def test_a_nested_option_is_named_down_to_the_field_that_differs():
    from nicag.jobs import Job

    old = Job("nicag bench", {}, {"train": {"epochs": 150, "lr": 0.002, "weights": {"kl": 1.0}}, "points": 256})
    new = Job("nicag bench", {}, {"train": {"epochs": 150, "lr": 0.002, "weights": {"kl": 0.5}, "min_steps": 600},
                                  "points": 256})
    assert new.differences(old.record()) == ["train.min_steps: none, now 600", "train.weights.kl: 1.0, now 0.5"]
    assert new.differences(new.record()) == []


def test_refinement_moves_penetrating_grasps_out_and_repeats_with_its_seed(dlr):
    """nicag.refine on real grasps pushed 1.5 cm into a sphere: after refinement the hand
    is less deep in it, and the same seed gives the same grasps."""
    from nicag.contact import ContactEvaluator
    from nicag.evaluate import random_wrist_grasps
    from nicag.grasp import Grasp
    from nicag.objects import load_object
    from nicag.refine import refine_grasps

    obj = load_object("household/sphere_00")
    grasps = random_wrist_grasps(dlr, obj, 4, seed=3)
    inward = -grasps.t / grasps.t.norm(dim=-1, keepdim=True) * 0.015  # the wrists, 1.5 cm toward the centre
    deep = Grasp(grasps.t + inward, grasps.q, grasps.theta)
    refined = refine_grasps(dlr, obj, deep, steps=60, seed=1)
    again = refine_grasps(dlr, obj, deep, steps=60, seed=1)
    assert torch.equal(refined.t, again.t) and torch.equal(refined.theta, again.theta)
    contact = ContactEvaluator(dlr, obj)
    before, after = contact.penetration_depth(deep), contact.penetration_depth(refined)
    assert after.mean() < 0.8 * before.mean(), (before, after)
    lower, upper = torch.tensor(dlr.spec.lower), torch.tensor(dlr.spec.upper)
    assert ((refined.theta >= lower - 1e-9) & (refined.theta <= upper + 1e-9)).all()
    from nicag.errors import InputError

    with pytest.raises(InputError, match="joint angles"):
        refine_grasps(dlr, obj, Grasp(deep.t, deep.q, deep.theta[:, :5]), steps=5)


def test_a_run_whose_first_objects_give_no_grasp_stops_with_the_reasons(tmp_path):
    import dataclasses

    from nicag.data.optimize import OptimizeConfig
    from nicag.errors import InputError
    from nicag.objects import GraspObject
    from nicag.run.loop import run
    from nicag.run.presets import RUN_PRESETS

    # boxes far wider than the hand: no candidate closes two fingers on them
    wide = [GraspObject(f"wide_{k}", trimesh.creation.box(extents=(0.4 + 0.01 * k, 0.4, 0.4))) for k in range(4)]
    # a coarse distance field: the boxes' fields are otherwise the slow part
    synthesis = OptimizeConfig(batch_size=8, steps=10, max_attempts=8, give_up_after=8, field_pitch=0.02,
                               field_samples=2000)
    preset = dataclasses.replace(RUN_PRESETS["tiny"], optimize=synthesis)
    with pytest.raises(InputError) as error:
        run(tmp_path / "run", objects=wide, unseen="none", preset=preset, workers=1, progress=False)
    message = str(error.value)
    assert "the first 3 objects gave no grasp at all" in message and "wide_2" in message and "wide_3" not in message
    assert "rejected:" in message and "approach direction" in message


@pytest.mark.slow
def test_a_run_learns_from_a_dataset_given_with_data(tmp_path, dlr, capsys):
    """--data: the stream's first data come from the dataset (in its order), not from synthesis."""
    from test_data_helpers import fake_experience
    from test_data_storage import make_dataset_dir

    experiences = [fake_experience(dlr, name="test/cube", m=20, seed=1), fake_experience(dlr, name="test/cube2", m=20, seed=2)]
    data = make_dataset_dir(tmp_path / "data", dlr, experiences)
    out = tmp_path / "run"
    assert main(["run", "--data", str(data), "--unseen", "none", "--preset", "tiny", "--max-requeues", "0",
                 "--workers", "1", "--quiet", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["experiences"] == ["test/cube2", "test/cube"]  # the dataset's recorded order
    assert len(summary["R"]) == 2 and summary["R"][1][0] is not None and summary["requeues"] == []
    index = json.loads((out / "data" / "index.json").read_text())
    assert {k: v["source"] for k, v in index.items()} == {"test/cube": "dataset", "test/cube2": "dataset"}
    assert not list((out / "data").glob("*.npz"))  # nothing synthesized, nothing copied
    assert "2 experiences (0 re-queued)" in capsys.readouterr().out


def _dlr_urdf_copy(folder: Path) -> Path:
    """The built-in hand's URDF, copied under another robot name: a hand nicag has not registered."""
    from nicag.hand import load_hand

    text = Path(load_hand("dlr_hit2").spec.urdf).read_text()
    copy = folder / "my_hand.urdf"
    copy.write_text(text.replace('<robot name="dlr_hit2"', '<robot name="my_hand"', 1))
    return copy


def test_a_run_records_the_urdf_file_of_a_hand_given_as_one_and_not_of_a_registered_hand(tmp_path):
    from nicag.run.loop import prepare

    urdf = _dlr_urdf_copy(tmp_path)
    given = prepare(hand=str(urdf), objects="household/sphere_00", unseen="none", preset="tiny", workers=1)
    assert given.options()["hand"]["name"] == "my_hand"
    assert given.options()["hand"]["urdf"] == str(urdf.resolve())
    registered = prepare(objects="household/sphere_00", unseen="none", preset="tiny", workers=1)
    assert "urdf" not in registered.options()["hand"]
    # an edited copy that keeps the registered hand's name is still a file of its own
    same_name = tmp_path / "dlr_copy.urdf"
    same_name.write_text(urdf.read_text().replace('<robot name="my_hand"', '<robot name="dlr_hit2"', 1))
    copied = prepare(hand=str(same_name), objects="household/sphere_00", unseen="none", preset="tiny", workers=1)
    assert copied.options()["hand"]["name"] == "dlr_hit2"
    assert copied.options()["hand"]["urdf"] == str(same_name.resolve())


@pytest.mark.slow
def test_load_run_finds_a_hand_given_as_a_urdf_file_and_refuses_another(finished_run, tmp_path):
    """A run folder whose record names the URDF file its hand was read from (the tiny run's
    record given a copy of the built-in hand's URDF: the same name and joints, so its
    model loads) is reloaded from that file; another hand is refused by name."""
    import shutil

    import nicag
    from nicag.hand import load_hand

    out, _ = finished_run
    copy = tmp_path / "run"
    shutil.copytree(out, copy)
    urdf = tmp_path / "copied.urdf"
    urdf.write_text(Path(load_hand("dlr_hit2").spec.urdf).read_text())
    config = json.loads((copy / "config.json").read_text())
    config["hand"] = {**config["hand"], "urdf": str(urdf)}
    (copy / "config.json").write_text(json.dumps(config))
    run = nicag.load_run(copy)
    assert Path(run.hand.spec.urdf) == urdf
    assert len(run.generate(trimesh.creation.icosphere(subdivisions=2, radius=0.04), 2)) == 2
    other = Path(__file__).parent / "fixtures" / "any_hand" / "three_finger.urdf"
    with pytest.raises(nicag.errors.InputError, match="not the run's hand: it is"):
        nicag.load_run(copy, hand=str(other))
    urdf.rename(tmp_path / "moved.urdf")
    with pytest.raises(nicag.errors.InputError, match=r"copied\.urdf, which is not there any more"):
        nicag.load_run(copy).hand
    assert Path(nicag.load_run(copy, hand=str(tmp_path / "moved.urdf")).hand.spec.urdf).name == "moved.urdf"
    config["hand"] = {**config["hand"], "name": "my_hand"}
    del config["hand"]["urdf"]
    (copy / "config.json").write_text(json.dumps(config))
    with pytest.raises(nicag.errors.InputError, match="'my_hand' is not a registered hand"):
        nicag.load_run(copy).hand
