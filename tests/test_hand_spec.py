"""HandSpec defaults from a URDF, its checks, and errors that name the bad item."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

import nicag
from nicag.errors import HandSpecError, InputError, UnknownPluginError, URDFError
from conftest import GRIPPER_URDF


def test_defaults_come_from_the_urdf():
    spec = nicag.HandSpec.from_urdf(GRIPPER_URDF)
    assert spec.name == "test_gripper"  # the robot name
    assert spec.joint_names == ("wrist_roll", "slide", "left_j1", "left_j2", "right_j1", "right_j2")
    assert spec.lower.tolist() == [-1.5, 0, -0.4, 0, -0.4, -0.5]
    assert spec.upper.tolist() == [1.5, 0.02, 1.2, 1.0, 1.2, 0.5]
    assert spec.couplings == (nicag.Coupling("left_j2", "left_j1", 0.5, 0.1),)
    assert spec.fingertip_links == ("left_tip", "right_tip")
    assert "left_tip" not in spec.geometry_links and "base" in spec.geometry_links
    assert spec.damping[spec.index("left_j1")] == 0.1
    assert spec.effort[spec.index("slide")] == 20
    assert spec.free_joints == ("wrist_roll", "slide", "left_j1", "right_j1", "right_j2")
    # the default open configuration is zero clipped into the limits, couplings applied
    assert spec.pregrasp[spec.index("left_j2")] == pytest.approx(0.1)


def test_overrides_and_unknown_fields():
    spec = nicag.HandSpec.from_urdf(GRIPPER_URDF, name="mine", surface_points=256, fingertip_links=("left_tip",))
    assert spec.name == "mine" and spec.surface_points == 256 and spec.fingertip_links == ("left_tip",)
    with pytest.raises(HandSpecError, match="unknown HandSpec field.*colour"):
        nicag.HandSpec.from_urdf(GRIPPER_URDF, colour="red")


def test_joint_order_can_be_chosen_but_must_cover_the_urdf():
    order = ("right_j2", "right_j1", "left_j2", "left_j1", "slide", "wrist_roll")
    spec = nicag.HandSpec.from_urdf(GRIPPER_URDF, joint_names=order)
    assert spec.joint_names == order and spec.upper[0] == 0.5
    with pytest.raises(HandSpecError, match="missing from joint_names"):
        nicag.HandSpec.from_urdf(GRIPPER_URDF, joint_names=order[:-1])
    with pytest.raises(HandSpecError, match="no movable joint named 'nope'"):
        nicag.HandSpec.from_urdf(GRIPPER_URDF, joint_names=order + ("nope",))


def test_joint_order_does_not_change_kinematics():
    default = nicag.load_hand(nicag.HandSpec.from_urdf(GRIPPER_URDF))
    order = ("right_j2", "right_j1", "left_j2", "left_j1", "slide", "wrist_roll")
    reordered = nicag.load_hand(nicag.HandSpec.from_urdf(GRIPPER_URDF, joint_names=order))
    theta = torch.tensor(default.spec.closed)
    perm = [default.spec.index(j) for j in order]
    a = default.kinematics(dtype=torch.float64).link_poses_tensor(theta)
    b = reordered.kinematics(dtype=torch.float64).link_poses_tensor(theta[perm])
    assert torch.allclose(a, b, atol=1e-12)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("lower", [0.0] * 5, "6 entries"),
        ("pregrasp", [5.0] * 6, "pregrasp is outside the joint limits at wrist_roll"),
        ("closed", [0.0] * 6, "closed breaks the coupling left_j2 <- left_j1"),
        ("couplings", [("left_j2", "ghost")], "coupling source 'ghost'"),
        ("couplings", [("left_j2", "left_j2")], "driven by a free joint"),
        ("geometry_links", ("left_tip",), "without collision geometry: left_tip"),
        ("fingertip_links", ("finger",), "not in the URDF: finger"),
        ("surface_points", 3, "surface_points"),
    ],
)
def test_inconsistent_specs_are_refused(field, value, message):
    with pytest.raises(HandSpecError, match=message):
        nicag.HandSpec.from_urdf(GRIPPER_URDF, **{field: value})


def _write(tmp_path: Path, body: str, name="bad.urdf") -> Path:
    path = tmp_path / name
    path.write_text(body)
    return path


LINK = '<link name="{0}"><collision><geometry><box size="0.01 0.01 0.01"/></geometry></collision></link>'
JOINT = ('<joint name="{0}" type="{1}"><parent link="{2}"/><child link="{3}"/><axis xyz="0 0 1"/>'
         '<limit lower="{4}" upper="{5}" effort="1" velocity="1"/></joint>')


@pytest.mark.parametrize(
    "body, message",
    [
        ("<robot name='x'><link name='a'>", "not valid XML"),
        ("<robut/>", "expected <robot>"),
        ("<robot name='x'>" + LINK.format("a") + LINK.format("b") + JOINT.format("j", "fixed", "a", "b", 0, 0)
         + "</robot>", "no revolute joints"),
        ("<robot name='x'>" + LINK.format("a") + JOINT.format("j", "revolute", "a", "zz", 0, 1) + "</robot>",
         "undefined link 'zz'"),
        ("<robot name='x'>" + LINK.format("a") + LINK.format("b") + JOINT.format("j", "revolute", "a", "b", 1, 0)
         + "</robot>", "lower limit 1.0 above upper limit 0.0"),
        ("<robot name='x'>" + LINK.format("a") + LINK.format("b") + JOINT.format("j", "floating", "a", "b", 0, 1)
         + "</robot>", "joint 'j' has type 'floating'"),
        ("<robot name='x'>" + LINK.format("a") + LINK.format("b") + JOINT.format("j", "revolute", "a", "b", "x", 1)
         + "</robot>", "lower limit has a value that is not a number"),
        ("<robot name='x'><link name='a'><collision><geometry><mesh filename='package://x/meshes/gone.stl'/>"
         "</geometry></collision></link></robot>", "mesh file 'package://x/meshes/gone.stl' does not exist"),
    ],
)
def test_bad_urdfs_are_refused_by_name(tmp_path, body, message):
    with pytest.raises(URDFError, match=message):
        nicag.HandSpec.from_urdf(_write(tmp_path, body))


def test_missing_urdf_file(tmp_path):
    with pytest.raises(URDFError, match="does not exist"):
        nicag.HandSpec.from_urdf(tmp_path / "nowhere.urdf")


def test_mesh_geometry_is_found_beside_the_urdf(tmp_path):
    import trimesh

    (tmp_path / "meshes").mkdir()
    trimesh.creation.box(extents=(0.02, 0.02, 0.02)).export(tmp_path / "meshes" / "cube.stl")
    body = ("<robot name='meshy'>"
            "<link name='a'><inertial><mass value='0.1'/><inertia ixx='1e-5' ixy='0' ixz='0' iyy='1e-5' iyz='0' izz='1e-5'/></inertial>"
            "<collision><geometry><mesh filename='package://meshy/meshes/cube.stl' scale='2 1 1'/></geometry></collision></link>"
            + LINK.format("b") + JOINT.format("j", "revolute", "a", "b", -1, 1) + "</robot>")
    hand = nicag.load_hand(_write(tmp_path, body, "meshy.urdf"))
    extents = hand.mesh().extents
    assert extents[0] == pytest.approx(0.04) and extents[1] == pytest.approx(0.02)


def test_load_hand_accepts_names_specs_hands_and_paths(dlr):
    assert nicag.load_hand(dlr) is dlr
    assert nicag.load_hand(dlr.spec).spec is dlr.spec
    assert nicag.load_hand(str(GRIPPER_URDF)).spec.dof == 6
    with pytest.raises(UnknownPluginError, match="no plugin 'dlr_hit3'.*available: .*dlr_hit2.*did you mean dlr_hit2"):
        nicag.load_hand("dlr_hit3")
    with pytest.raises(HandSpecError, match="got int"):
        nicag.load_hand(3)


def test_hand_mesh_follows_the_kinematics(dlr):
    open_mesh, closed_mesh = dlr.mesh(dlr.spec.pregrasp), dlr.mesh(dlr.spec.closed)
    assert open_mesh.bounds[1, 2] > 0.2  # straight fingers reach above 20 cm
    assert closed_mesh.bounds[1, 2] < open_mesh.bounds[1, 2] - 0.05
    moved = dlr.mesh(nicag.Grasp(t=[1.0, 2.0, 3.0], q=[1.0, 0, 0, 0], theta=dlr.spec.pregrasp))
    assert np.allclose(moved.vertices - open_mesh.vertices, [1.0, 2.0, 3.0])
    assert all(m.is_watertight for m in dlr.link_meshes().values())


def test_hand_mesh_refuses_bad_input(dlr):
    with pytest.raises(InputError, match="20 entries"):
        dlr.mesh(np.zeros(19))
    with pytest.raises(InputError, match="NaN"):
        dlr.mesh(np.full(20, np.nan))
    batch = nicag.Grasp(t=np.zeros((2, 3)), q=np.tile([1.0, 0, 0, 0], (2, 1)), theta=np.zeros((2, 20)))
    with pytest.raises(InputError, match="one grasp"):
        dlr.mesh(batch)


def test_grasp_checks_its_shapes():
    with pytest.raises(InputError, match=r"t must have shape \(\.\.\., 3\)"):
        nicag.Grasp(t=[0, 0], q=[1, 0, 0, 0], theta=[0.0])
    with pytest.raises(InputError, match="share a batch shape"):
        nicag.Grasp(t=np.zeros((2, 3)), q=np.zeros((3, 4)) + [1, 0, 0, 0], theta=np.zeros((2, 5)))
    with pytest.raises(InputError, match="zero quaternion"):
        nicag.Grasp(t=[0, 0, 0], q=[0, 0, 0, 0], theta=[0.0])
    with pytest.raises(InputError, match="NaN"):
        nicag.Grasp(t=[0, 0, math.nan], q=[1, 0, 0, 0], theta=[0.0])
    g = nicag.Grasp.from_array(np.arange(12.0).reshape(1, 12) + [0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0], dof=5)
    assert g.dof == 5 and len(g) == 1
    assert torch.equal(nicag.Grasp.from_array(g.as_array(), dof=5).theta, g.theta)
    with pytest.raises(InputError, match="7 \\+ 6"):
        nicag.Grasp.from_array(np.zeros((1, 12)), dof=6)


def test_couplings_and_limits_helpers(dlr):
    theta = np.array(dlr.spec.closed)
    theta[dlr.spec.index("index_j3")] = 0.0
    fixed = dlr.apply_couplings(theta)
    assert fixed[dlr.spec.index("index_j3")] == fixed[dlr.spec.index("index_j2")]
    assert torch.equal(dlr.apply_couplings(torch.tensor(theta)), torch.tensor(fixed))
    assert dlr.within_limits(dlr.spec.closed) and not dlr.within_limits(np.full(20, 2.0))
