"""A trained model whose grasps for an object are all alike is reported as collapsed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

import nicag

THREE = Path(__file__).parent / "fixtures" / "any_hand" / "three_finger.urdf"


@pytest.fixture(scope="module")
def three():
    return nicag.load_hand(THREE)


# ---- collapse --------------------------------------------------------------------------------------
def _models(hand):
    from model_helpers import TINY

    from nicag.model import GraspCVAE

    torch.manual_seed(0)
    normal = GraspCVAE(hand, TINY)
    torch.manual_seed(0)
    blind = GraspCVAE(hand, TINY)
    with torch.no_grad():  # the decoder's first layer reads [features, z]: cut z off
        blind.decoder[0].weight[:, TINY.point_features:] = 0
    return normal, blind


def test_a_model_that_ignores_its_code_is_reported_collapsed(three):
    from model_helpers import cloud

    from nicag.model import collapse_check

    normal, blind = _models(three)
    fine = collapse_check(normal, {"cylinder": cloud()}, n=16)
    assert fine.ok and fine.warning() == ""
    assert fine.spreads[0].position > 0.005 and fine.spreads[0].joints > 0.02
    collapsed = collapse_check(blind, {"cylinder": cloud()}, n=16, kl=0.05)
    assert not collapsed.ok and collapsed.spreads[0].position < 1e-6
    warning = collapsed.warning()
    assert warning.startswith("the model has collapsed: its 16 grasps for cylinder are all alike")
    assert "KL 0.05" in warning and "wrist spread 0.00 mm" in warning and "\n" not in warning


def test_nicag_train_warns_of_a_collapsed_model(three, tmp_path):
    from model_helpers import random_grasps

    from nicag.cli.model import check_collapse
    from nicag.data.importer import import_folder
    from nicag.model import save_checkpoint

    folder = tmp_path / "grasps"
    folder.mkdir()
    for name, mesh in (("can", trimesh.creation.cylinder(radius=0.03, height=0.1)),
                       ("ball", trimesh.creation.icosphere(radius=0.04))):
        mesh.export(folder / f"{name}.stl")
        g = random_grasps(three, 10, seed=len(name), dtype=torch.float64)
        np.savez(folder / f"{name}.npz", t=g.t.numpy(), q=g.q.numpy(), theta=g.theta.numpy())
    nicag.plugins.register("hands", "three_finger", lambda: three.spec)  # `nicag train` loads hands by name
    try:
        import_folder(tmp_path / "data", three, folder, points=256)
        normal, blind = _models(three)
        save_checkpoint(normal, tmp_path / "normal.pt")
        save_checkpoint(blind, tmp_path / "blind.pt", extra={"history": [{"epoch": 1, "val_kl": 0.04}]})
        assert check_collapse(tmp_path / "data", tmp_path / "normal.pt") == ""
        warning = check_collapse(tmp_path / "data", tmp_path / "blind.pt")
    finally:
        nicag.plugins.unregister("hands", "three_finger")
    assert warning.startswith("the model has collapsed: its 32 grasps for grasps/")
    assert "(and 1 more of 2 objects)" in warning and "KL 0.04" in warning
