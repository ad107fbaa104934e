"""Hands that are not the DLR/HIT hand: a three-fingered hand without palm_normal, a
parallel-jaw gripper on prismatic joints, URDFs with visual geometry only or none; and
what `data make` and `nicag train` say when a hand or a model gives nothing useful."""

from __future__ import annotations

import logging
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch
import trimesh

import nicag
import test_kinematics
from nicag.errors import InputError
from nicag.hand import ApproachError
from nicag.urdf import MissingGeometryError

FIXTURES = Path(__file__).parent / "fixtures" / "any_hand"
THREE = FIXTURES / "three_finger.urdf"
JAW = FIXTURES / "parallel_jaw.urdf"


@pytest.fixture(scope="module")
def three():
    return nicag.load_hand(THREE)


@pytest.fixture(scope="module")
def jaw():
    return nicag.load_hand(JAW)


# ---- the approach direction ---------------------------------------------------------------------
def test_three_fingers_approach_from_the_palm_toward_the_fingers(three):
    # the fingers stand on the palm along +z and curl toward its axis: the object sits above
    # the palm, while the mean motion of the fingertips on closing points down into it
    assert "palm_normal" not in three.spec.metadata
    np.testing.assert_allclose(three.approach, [0, 0, 1], atol=1e-6)  # placements to 6 digits
    kin = three.kinematics(dtype=torch.float64)
    motion = (kin.fingertips(torch.tensor(three.spec.closed)) - kin.fingertips(torch.tensor(three.spec.pregrasp)))
    assert float(motion.mean(0)[2]) < 0
    from nicag.data.hand_frames import hand_frames
    from nicag.sim.protocol import approach_direction

    np.testing.assert_allclose(approach_direction(three), three.approach)
    np.testing.assert_allclose(hand_frames(three).approach, three.approach)


def test_other_hands_approach_along_their_palms(jaw, dlr):
    np.testing.assert_allclose(jaw.approach, [0, 0, 1], atol=1e-9)
    np.testing.assert_allclose(dlr.approach, dlr.spec.metadata["palm_normal"])  # given, and checked


def test_a_given_palm_normal_is_checked(tmp_path):
    spec = nicag.HandSpec.from_urdf(THREE, metadata={"palm_normal": (0.0, 0.0, 1.0)})
    np.testing.assert_allclose(nicag.load_hand(spec).approach, [0, 0, 1])
    into = nicag.HandSpec.from_urdf(THREE, metadata={"palm_normal": (0.0, 0.0, -1.0)})
    with pytest.raises(ApproachError, match=r"hand 'three_finger': metadata palm_normal .* points into the palm"):
        nicag.load_hand(into).approach
    for bad, message in (((0.0, 0.0, 2.0), "must be a unit vector"), ((0.0, 1.0), "3 finite numbers"),
                         ("up", "3 numbers")):
        with pytest.raises(ApproachError, match=f"hand 'three_finger': metadata palm_normal.*{message}"):
            nicag.HandSpec.from_urdf(THREE, metadata={"palm_normal": bad})
    assert issubclass(ApproachError, InputError)


SYMMETRIC = """<robot name="symmetric">
  <link name="palm"><collision><geometry><box size="0.04 0.04 0.02"/></geometry></collision></link>
  <link name="up"><collision><origin xyz="0 0 0.02"/><geometry><box size="0.01 0.01 0.04"/></geometry></collision></link>
  <link name="down"><collision><origin xyz="0 0 0.02"/><geometry><box size="0.01 0.01 0.04"/></geometry></collision></link>
  <joint name="j_up" type="revolute"><parent link="palm"/><child link="up"/><origin xyz="0 0 0.01"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j_down" type="revolute"><parent link="palm"/><child link="down"/><origin xyz="0 0 -0.01" rpy="0 3.141592653589793 0"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="1" effort="1" velocity="1"/></joint>
</robot>"""


def test_a_hand_without_a_direction_must_be_given_one(tmp_path):
    # fingers on opposite faces of the palm, point-symmetric about its centre: the closed
    # fingertips' centroid is the palm's centre, so the geometry gives no direction
    (tmp_path / "symmetric.urdf").write_text(SYMMETRIC)
    hand = nicag.load_hand(tmp_path / "symmetric.urdf")
    with pytest.raises(ApproachError, match="hand 'symmetric': .*cannot be found from its geometry.*add metadata "
                                            "palm_normal=.*in the frame of link 'palm'"):
        hand.approach
    spec = nicag.HandSpec.from_urdf(tmp_path / "symmetric.urdf", metadata={"palm_normal": (1.0, 0.0, 0.0)})
    np.testing.assert_allclose(nicag.load_hand(spec).approach, [1, 0, 0])


def test_three_fingers_find_grasps(three):
    from nicag.data.synthesis import SampleAndClose
    from nicag.objects import load_object_set

    sphere = load_object_set("household")["household/sphere_00"]
    result = SampleAndClose(three, {"max_attempts": 150, "give_up_after": 150}).synthesize(sphere, 2, progress=False)
    assert len(result) == 2, result.rejections


# ---- URDF geometry ---------------------------------------------------------------------------------
def test_visual_geometry_stands_in_for_missing_collision_geometry(three, caplog):
    import nicag.urdf

    nicag.urdf._told_visual.clear()
    with caplog.at_level(logging.WARNING, logger="nicag.urdf"):
        visual = nicag.load_hand(FIXTURES / "three_finger_visual.urdf")
    assert any("using the <visual> geometry" in r.getMessage() for r in caplog.records)
    assert visual.urdf_info.geometry_source == "visual" and three.urdf_info.geometry_source == "collision"
    assert visual.spec.geometry_links == three.spec.geometry_links
    closed = three.spec.closed
    np.testing.assert_allclose(visual.mesh(closed).bounds, three.mesh(closed).bounds, atol=1e-9)
    np.testing.assert_allclose(visual.approach, three.approach, atol=1e-9)
    from nicag.sim import SimConfig
    from nicag.sim.hand_model import hand_spec

    models = [hand_spec(h, SimConfig()).compile() for h in (visual, three)]
    assert models[0].ngeom == models[1].ngeom == 7
    np.testing.assert_allclose(models[0].geom_size, models[1].geom_size)
    np.testing.assert_allclose(models[0].geom_pos, models[1].geom_pos)


def test_a_urdf_without_geometry_is_refused_by_name():
    bare = FIXTURES / "three_finger_bare.urdf"
    for load in (nicag.HandSpec.from_urdf, nicag.load_hand):
        with pytest.raises(MissingGeometryError) as error:
            load(bare)
        message = str(error.value)
        assert str(bare) in message and "no <collision> or <visual> shape" in message
        assert "palm, f0_proximal, f0_distal" in message and "\n" not in message
    assert issubclass(MissingGeometryError, InputError)


# ---- prismatic joints --------------------------------------------------------------------------------
def test_a_parallel_jaw_gripper_loads(jaw):
    spec = jaw.spec
    assert spec.joint_names == ("left_slide", "right_slide") and spec.free_joints == ("left_slide",)
    assert [j.type for j in jaw.urdf_info.movable_joints] == ["prismatic", "prismatic"]
    np.testing.assert_allclose(spec.upper, [0.035, 0.035])
    assert jaw.link_fingers["left_tip"] == "left_slide" and jaw.link_fingers["palm"] is None
    kin = jaw.kinematics(dtype=torch.float64)

    def gap(theta):
        tips = kin.fingertips(torch.tensor(theta, dtype=torch.float64))
        return float((tips[0] - tips[1]).norm())

    assert gap(spec.pregrasp) == pytest.approx(0.08) and gap(spec.closed) == pytest.approx(0.08 - 2 * 0.0245)


def test_prismatic_kinematics_match_pinocchio(jaw):
    test_kinematics.test_link_poses_match_pinocchio(jaw)
    test_kinematics.test_jacobians_match_pinocchio(jaw)


def test_a_parallel_jaw_gripper_compiles_steps_and_holds_a_cube(jaw):
    from nicag.sim import GraspSimulator, SimConfig
    from nicag.sim.hand_model import hand_spec

    model = hand_spec(jaw, SimConfig()).compile()
    slides = [model.joint(name) for name in jaw.spec.joint_names]
    assert all(model.jnt_type[j.id] == mujoco.mjtJoint.mjJNT_SLIDE for j in slides)
    data = mujoco.MjData(model)
    data.ctrl[:] = jaw.spec.closed[0]
    mujoco.mj_step(model, data, 2000)
    np.testing.assert_allclose([data.qpos[model.jnt_qposadr[j.id]] for j in slides], jaw.spec.closed, atol=1e-3)
    cube = trimesh.creation.box(extents=(0.03, 0.03, 0.03))
    simulator = GraspSimulator(jaw, cube)
    held = simulator.evaluate_one(np.array([0.0, 0.0, -0.06]), np.array([1.0, 0, 0, 0]), np.array([0.023, 0.023]))
    assert held.success and held.touching_fingers == 2, held.reason
    missed = simulator.evaluate_one(np.array([0.0, 0.0, -0.06]), np.array([1.0, 0, 0, 0]), np.zeros(2))
    assert not missed.success


def test_the_optimizer_grasps_with_a_parallel_jaw_gripper(jaw):
    from nicag.data.optimize import GraspOptimizer
    from nicag.objects import GraspObject

    cube = GraspObject("cube", trimesh.creation.box(extents=(0.04, 0.04, 0.04)))
    optimizer = GraspOptimizer(jaw, {"batch_size": 32, "steps": 100, "max_attempts": 32, "give_up_after": 32})
    assert optimizer._contacts == 2  # one pad per jaw: both pulled onto the object
    result = optimizer.synthesize(cube, 2, progress=False)
    assert len(result) == 2, result.rejections
    assert (result.grasps.theta[:, 0] > 0.005).all()  # the jaws closed on the cube
