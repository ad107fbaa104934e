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
