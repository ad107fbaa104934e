"""Bad counts and empty inputs are refused where they enter, naming the option or file;
repairs are reported; usage errors exit as docs/cli.md says."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from nicag.cli.main import main

CLI_DOC = Path(__file__).resolve().parents[1] / "docs" / "cli.md"


@pytest.fixture
def box_file(tmp_path):
    path = tmp_path / "box.stl"
    trimesh.creation.box((0.05, 0.06, 0.07)).export(path)
    return path


def test_sim_eval_of_a_file_of_no_grasps_is_refused(tmp_path, box_file, capsys):
    empty = tmp_path / "none.npz"
    np.savez(empty, t=np.zeros((0, 3)), q=np.zeros((0, 4)), theta=np.zeros((0, 20)))
    assert main(["sim", "eval", "--object", str(box_file), "--grasps", str(empty)]) == 1
    err = capsys.readouterr().err
    assert f"grasp file {empty} holds no grasps" in err and "0/0" not in err


def test_a_box_with_a_face_removed_is_repaired_and_says_so(tmp_path, capsys):
    box = trimesh.creation.box((0.05, 0.06, 0.07))
    path = tmp_path / "open_box.stl"
    trimesh.Trimesh(box.vertices, box.faces[1:], process=False).export(path)
    assert main(["objects", "show", str(path)]) == 0
    assert "repaired        closed holes with 1 new face" in capsys.readouterr().out
    assert main(["objects", "list", "--path", str(tmp_path)]) == 0
    assert "yes (repaired: closed holes with 1 new face)" in capsys.readouterr().out


def test_a_sound_mesh_reports_no_repair(box_file, capsys):
    assert main(["objects", "show", str(box_file)]) == 0
    assert "repaired" not in capsys.readouterr().out


def test_usage_errors_exit_2_as_the_docs_say(capsys):
    with pytest.raises(SystemExit) as caught:
        main(["train", "--data"])
    assert caught.value.code == 2 and "usage: nicag train" in capsys.readouterr().err
    text = " ".join(CLI_DOC.read_text().lower().split())
    assert "usage errors" in text and "exit with status 2" in text and "exits with status 1" in text


def test_an_unwritable_output_folder_is_named(tmp_path, box_file, capsys):
    (tmp_path / "plain").write_text("a file where a folder should be")
    out = tmp_path / "plain" / "sub" / "grasps.png"
    assert main(["objects", "show", str(box_file), "--render", str(out)]) == 1
    err = capsys.readouterr().err
    assert f"into folder {out.parent}" in err and "Traceback" not in err and ".grasps.png." not in err


@pytest.fixture
def millimetre_folder(tmp_path):
    folder = tmp_path / "mm"
    folder.mkdir()
    trimesh.creation.box((60.0, 50.0, 80.0)).export(folder / "brick.stl")  # 6 x 5 x 8 cm, written in millimetres
    return folder


def test_data_make_refuses_meshes_in_other_units_before_writing(tmp_path, millimetre_folder, capsys):
    out = tmp_path / "data"
    args = ["data", "make", "--hand", "dlr_hit2", "--objects", "folder", "--objects-path", str(millimetre_folder),
            "--out", str(out), "--quiet"]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "mm/brick" in err and "brick.stl" in err and "8000 cm across" in err and "--units mm" in err
    assert not out.exists()
    assert main(["data", "make", "--hand", "dlr_hit2", "--units", "mm", "--out", str(out)]) == 1
    assert "--scale and --units are for a folder of meshes" in capsys.readouterr().err


def test_run_reads_mesh_units(tmp_path, millimetre_folder, capsys):
    out = tmp_path / "run"
    mesh = str(millimetre_folder / "brick.stl")
    assert main(["run", "--objects", mesh, "--unseen", "none", "--preset", "tiny", "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "--objects: brick" in err and "8000 cm across" in err and "give --scale 0.001 (--units mm)" in err
    assert not out.exists()
    from nicag.run.loop import prepare

    for given in (mesh, str(millimetre_folder)):
        setup = prepare(objects=given, unseen="none", preset="tiny", workers=1, mesh_params={"units": "mm"})
        np.testing.assert_allclose(setup.objects[0].extents, (0.06, 0.05, 0.08))


def test_python_dash_m_nicag_is_the_console_script(tmp_path):
    import subprocess
    import sys

    listed = subprocess.run([sys.executable, "-m", "nicag", "hands", "list"], capture_output=True, text=True,
                            timeout=120)
    assert listed.returncode == 0 and "dlr_hit2" in listed.stdout
    wrong = subprocess.run([sys.executable, "-m", "nicag", "hands", "show", "no_such_hand"], capture_output=True,
                           text=True, timeout=120)
    assert wrong.returncode == 1 and "no_such_hand" in wrong.stderr and "Traceback" not in wrong.stderr


def test_data_make_set_changes_one_synthesis_field_and_refuses_unknown_ones(tmp_path, capsys):
    from nicag.cli.data import parse_changes
    from nicag.data.make import synthesis_config

    assert parse_changes(["switch_contacts=0", "standoff=[0, 0.02]", "mesh_cover=box"]) == \
        {"switch_contacts": 0, "standoff": (0, 0.02), "mesh_cover": "box"}
    changed = synthesis_config("quick", "optimize", {"switch_contacts": 0, "steps": 50})
    quick = synthesis_config("quick", "optimize")
    assert (changed.switch_contacts, changed.steps) == (0.0, 50) and quick.steps == 300
    assert changed.replace(switch_contacts=quick.switch_contacts, steps=300) == quick  # nothing else moved
    out = tmp_path / "d"
    assert main(["data", "make", "--hand", "dlr_hit2", "--out", str(out), "--set", "no_such_field=1", "--quiet"]) == 1
    assert "no_such_field" in capsys.readouterr().err and not out.exists()
    assert main(["data", "make", "--hand", "dlr_hit2", "--out", str(out), "--set", "steps", "--quiet"]) == 1
    assert "FIELD=VALUE" in capsys.readouterr().err
