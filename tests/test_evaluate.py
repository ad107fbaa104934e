from __future__ import annotations

import numpy as np
import torch
import trimesh

from nicag.evaluate import evaluate_grasps, random_wrist_grasps, summarize
from nicag.objects import as_object
from nicag.rotations import quat_to_matrix


def test_random_wrist_grasps_face_the_object_from_outside(dlr):
    obj = as_object(trimesh.creation.cylinder(radius=0.04, height=0.12), center=True)
    grasps = random_wrist_grasps(dlr, obj, 30, seed=1)
    again = random_wrist_grasps(dlr, obj, 30, seed=1)
    assert torch.equal(grasps.t, again.t)
    kin = dlr.kinematics(dtype=torch.float64)
    palm = kin.link_poses(grasps.theta, wrist=grasps)["grasp_frame"][:, :3, 3].numpy()
    assert not obj.mesh.contains(palm).any()
    approach = (quat_to_matrix(grasps.q).numpy() @ np.array([1.0, 0, 0]))
    to_centre = -palm / np.linalg.norm(palm, axis=1, keepdims=True)
    assert (np.einsum("ni,ni->n", approach, to_centre) > 0.999).all()
    assert dlr.within_limits(grasps.theta).all()


def test_evaluate_grasps_reports_rates_and_penetration(dlr):
    obj = as_object(trimesh.creation.box(extents=(0.06, 0.06, 0.1)), center=True)
    quality = evaluate_grasps(dlr, obj, random_wrist_grasps(dlr, obj, 6, seed=2))
    assert quality.n == 6 and 0 <= quality.success_rate <= 1
    assert quality.penetration_depth_cm >= 0 and quality.penetration_volume_cm3 >= 0
    assert sum(quality.reasons.values()) == round(6 * (1 - quality.success_rate))
    assert 0 <= quality.paper_success_rate <= 1 and 0 <= quality.directions_held <= quality.directions == 6
    assert quality.success_test["preset"] == "headline"
    total = summarize([quality, quality])
    assert total["objects"] == 2 and total["grasps"] == 12 and total["success_rate"] == quality.success_rate
    assert total["paper_success_rate"] == quality.paper_success_rate


def test_summaries_refuse_figures_of_different_success_tests(dlr):
    import dataclasses

    import pytest

    from nicag.errors import InputError
    from nicag.sim import SimConfig

    obj = as_object(trimesh.creation.box(extents=(0.06, 0.06, 0.1)), center=True)
    headline = evaluate_grasps(dlr, obj, random_wrist_grasps(dlr, obj, 2, seed=2))
    paper = dataclasses.replace(headline, success_test=SimConfig.preset("paper").success_test())
    with pytest.raises(InputError, match="cannot be compared"):
        summarize([headline, paper])
