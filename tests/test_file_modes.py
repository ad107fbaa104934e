"""Files nicag writes get the permissions the umask gives, as any program's do, and a
folder that cannot be written is named as itself."""

from __future__ import annotations

import os
import stat
import tempfile

import pytest

from model_helpers import TINY
from test_data_helpers import fake_experience
from nicag.data.storage import new_manifest, write_experience, write_manifest
from nicag.io import atomic_path, current_umask, write_text_atomic
from nicag.model import GraspCVAE, save_checkpoint
from nicag.plotting import plot_training_curves


@pytest.fixture
def umask():
    old = os.umask(0o022)
    yield lambda mask: os.umask(mask)
    os.umask(old)


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_models_manifests_datasets_and_pictures_follow_the_umask(dlr, tmp_path, umask):
    assert current_umask() == 0o022
    written = [
        save_checkpoint(GraspCVAE(dlr, TINY), tmp_path / "model.pt"),
        write_manifest(tmp_path, new_manifest(dlr, "test", {}, {}, 64)),
        tmp_path / "objects" / "cube.npz",
        tmp_path / "loss.png",
        tmp_path / "summary.json",
    ]
    write_experience(written[2], fake_experience(dlr))
    plot_training_curves([{"epoch": e, "train_loss": 2.0 / e, "lr": 1e-3} for e in (1, 2)], written[3])
    write_text_atomic(written[4], "{}")
    assert {p.name: oct(mode(p)) for p in written} == {p.name: "0o644" for p in written}
    umask(0o027)
    write_text_atomic(written[4], "{}")
    assert mode(written[4]) == 0o640


def test_a_folder_that_cannot_be_written_is_named_as_itself(tmp_path, monkeypatch):
    def refuse(prefix, suffix, dir):
        raise PermissionError(13, "Permission denied", os.path.join(dir, f"{prefix}x1y2z3{suffix}"))

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    with pytest.raises(PermissionError) as caught:
        write_text_atomic(tmp_path / "summary.json", "{}")
    assert str(caught.value) == f"cannot write summary.json into folder {tmp_path}: Permission denied"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into any folder")
def test_a_read_only_folder_is_named_as_itself(tmp_path):
    folder = tmp_path / "locked"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        with pytest.raises(PermissionError, match=f"into folder {folder}: Permission denied"):
            with atomic_path(folder / "model.pt"):
                pass
    finally:
        folder.chmod(0o755)


def test_a_folder_under_a_file_is_named(tmp_path):
    (tmp_path / "plain").write_text("a file")
    with pytest.raises(OSError, match=f"into folder {tmp_path / 'plain' / 'run'}"):
        write_text_atomic(tmp_path / "plain" / "run" / "summary.json", "{}")
