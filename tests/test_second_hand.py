"""The second hand, tri_hand (plugins/nicag-hand-tri), installed the way a user installs a
hand: pip builds its distribution and installs it (here into a folder put on sys.path and
PYTHONPATH, offline, so the environment stays as it was); then nicag finds it through its
entry point, and its kinematics, simulation and limits are checked like any hand's.

When the distribution is also installed into the environment (`pip install -e
plugins/nicag-hand-tri`), every test parametrized over the registered hands (`hand_name`
in conftest.py) runs on tri_hand as well."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import nicag
from nicag import plugins

ROOT = Path(__file__).resolve().parents[1]
DIST = ROOT / "plugins" / "nicag-hand-tri"
GRASPS = Path(__file__).parent / "fixtures" / "tri_hand" / "box_00_grasps.json"
NAME = "tri_hand"


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The distribution installed by pip into a fresh folder, on sys.path while the tests run."""
    work = tmp_path_factory.mktemp("tri-hand")
    source = work / "nicag-hand-tri"  # a copy, so the build leaves nothing in the checkout
    shutil.copytree(DIST, source, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    target = work / "site"
    done = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-index", "--no-deps", "--no-build-isolation",
         "--target", str(target), str(source)],
        capture_output=True, text=True, env={**os.environ, "PIP_DISABLE_PIP_VERSION_CHECK": "1"},
    )
    assert done.returncode == 0, done.stdout + done.stderr
    sys.path.insert(0, str(target))
    plugins.refresh()
    yield target
    sys.path.remove(str(target))
    plugins.refresh()


@pytest.fixture(scope="module")
def tri(site):
    return nicag.load_hand(NAME)


def _nicag(*args, site):
    executable = Path(sys.executable).with_name("nicag")
    command = [str(executable)] if executable.exists() else [sys.executable, "-m", "nicag.cli.main"]
    path = os.pathsep.join(p for p in (str(site), os.environ.get("PYTHONPATH", "")) if p)
    env = {**os.environ, "PYTHONPATH": path}
    return subprocess.run([*command, *args], capture_output=True, text=True, env=env)


def test_pip_installs_the_urdf_and_the_entry_point(site):
    assert (site / "nicag_hand_tri" / "tri_hand.urdf").is_file()
    entry_points = (next(site.glob("nicag_hand_tri-*.dist-info")) / "entry_points.txt").read_text()
    assert "[nicag.hands]" in entry_points and "tri_hand = nicag_hand_tri.hand:tri_hand" in entry_points
    (info,) = [p for p in plugins.available("hands") if p.name == NAME]
    assert info.distribution == "nicag-hand-tri"


def test_the_command_line_lists_and_validates_it(site):
    listed = _nicag("hands", "list", site=site)
    assert listed.returncode == 0, listed.stderr
    assert {"dlr_hit2", NAME} <= set(listed.stdout.split())
    validated = _nicag("plugins", "validate", "hands", site=site)
    assert validated.returncode == 0, validated.stdout + validated.stderr
    assert any(line.split()[:3] == ["ok", "nicag.hands", NAME] for line in validated.stdout.splitlines())


def test_the_urdf_is_what_the_generator_writes(tri):
    from nicag_hand_tri import generate_urdf

    assert tri.spec.urdf.read_text() == generate_urdf.build_urdf()
    assert (DIST / "nicag_hand_tri" / "tri_hand.urdf").read_text() == generate_urdf.build_urdf()


def test_spec_has_nine_free_joints_unlike_the_dlr_hand(tri, dlr):
    spec = tri.spec
    assert spec.joint_names == tuple(f"{f}_{j}" for f in ("thumb", "index", "middle") for j in ("mcp", "pip", "dip"))
    assert spec.dof == 9 and len(spec.free_joints) == 9 and spec.couplings == ()
    assert spec.dof != dlr.spec.dof and len(spec.free_joints) != len(dlr.spec.free_joints)
    assert spec.fingertip_links == ("thumb_tip", "index_tip", "middle_tip")
    fingers = {tri.link_fingers[link] for link in spec.fingertip_links}
    assert None not in fingers and len(fingers) == 3 and len(set(tri.link_fingers.values()) - {None}) == 3
    deg = np.pi / 180
    assert spec.lower == pytest.approx([-40 * deg, 0, 0] * 3)
    assert spec.upper == pytest.approx([40 * deg, 90 * deg, 80 * deg] * 3)
    assert ((spec.pregrasp >= spec.lower) & (spec.pregrasp <= spec.upper)).all()
    assert ((spec.closed >= spec.lower) & (spec.closed <= spec.upper)).all()


def test_the_palm_faces_the_fingers_and_closing_brings_them_together(tri):
    assert tuple(tri.spec.metadata["palm_normal"]) == (0.0, 0.0, 1.0)
    kin = tri.kinematics(dtype=torch.float64)
    with torch.no_grad():
        open_, closed = (kin.fingertips(torch.tensor(p)).numpy() for p in (tri.spec.pregrasp, tri.spec.closed))
        palm_face = kin.link_poses(torch.tensor(tri.spec.closed))[tri.spec.metadata["grasp_frame"]][:3, 3].numpy()
    assert palm_face == pytest.approx([0.0, 0.0, 0.03])
    assert (closed[:, 2] > palm_face[2] + 0.05).all()  # the closed fingers stand out in front of the palm
    across = lambda tips: abs(tips[0, 1] - tips[1:, 1].mean())  # noqa: E731  thumb to fingers, along y
    assert across(open_) > 0.13 and across(closed) < 0.5 * across(open_)


@pytest.mark.parametrize("pose", ["closed", "upper"])
def test_the_closed_hand_touches_neither_itself_nor_its_palm(tri, pose):
    """Neither in the closed configuration nor with every joint at its upper limit does a
    link touch any link but those jointed to it."""
    import trimesh

    theta = tri.spec.closed if pose == "closed" else tri.spec.upper
    manager = trimesh.collision.CollisionManager()
    for name, mesh in tri.link_meshes(theta).items():
        manager.add_object(name, mesh)
    _, pairs = manager.in_collision_internal(return_names=True)
    jointed = {frozenset((j.parent, j.child)) for j in tri.urdf_info.joints}
    assert not [pair for pair in pairs if frozenset(pair) not in jointed]


def test_link_poses_match_pinocchio(tri):
    import pinocchio as pin

    from nicag.rotations import rotation_angle_between

    spec, model = tri.spec, tri.pinocchio_model
    data = model.createData()
    rng = np.random.default_rng(0)
    theta = torch.tensor(rng.uniform(spec.lower, spec.upper, size=(20, spec.dof)))
    poses = tri.kinematics(dtype=torch.float64).link_poses(theta)
    assert set(poses) == set(tri.urdf_info.links)
    for b in range(len(theta)):
        q = np.zeros(model.nq)
        for k, joint in enumerate(spec.joint_names):
            q[model.idx_qs[model.getJointId(joint)]] = theta[b, k]
        pin.framesForwardKinematics(model, data, q)
        for link, pose in poses.items():
            ref = data.oMf[model.getFrameId(link, pin.FrameType.BODY)]
            assert np.abs(pose[b, :3, 3].numpy() - ref.translation).max() < 1e-9, link
            assert float(rotation_angle_between(pose[b, :3, :3], torch.tensor(ref.rotation))) < 1e-7, link


def test_mujoco_compiles_it_and_steps_without_warnings_inside_the_limits(tri):
    import mujoco
    import trimesh

    from nicag.sim import build_scene

    spec = tri.spec
    scene = build_scene(tri, trimesh.creation.box((0.03, 0.03, 0.03)))
    model, data = scene.model, scene.data
    assert model.nu == 9
    kin = tri.kinematics(dtype=torch.float64)
    scene.place([0.0, 0.0, 1.0], [1.0, 0, 0, 0], spec.closed)  # the box at the origin is out of reach
    with torch.no_grad():
        poses = kin.link_poses(torch.tensor(spec.closed))
    for link in spec.fingertip_links:
        expected = poses[link][:3, 3].numpy() + [0.0, 0.0, 1.0]
        assert np.abs(data.xpos[model.body(link).id] - expected).max() < 1e-6, link
    span = spec.upper - spec.lower
    for goal in (spec.upper + 0.3 * span, spec.lower - 0.3 * span):
        scene.reset()
        scene.place([0.0, 0.0, 1.0], [1.0, 0, 0, 0], spec.pregrasp)
        data.ctrl[:] = goal[scene.actuated]
        mujoco.mj_step(model, data, nstep=1000)  # 2 s: the DIP servos are the slowest
        assert all(data.warning[k].number == 0 for k in range(len(data.warning))), "MuJoCo warned"
        qpos = data.qpos[scene.joint_qpos]
        assert np.isfinite(qpos).all()
        assert (qpos <= spec.upper + 5e-3).all() and (qpos >= spec.lower - 5e-3).all(), qpos
        limit = spec.upper if goal[0] > spec.upper[0] else spec.lower
        assert np.abs(qpos - limit).max() < 5e-3, qpos  # every servo pushed its joint to the limit
        assert data.ncon == 0  # closing all the way, the fingers touch neither each other nor the palm


def test_grasps_it_was_made_with_still_hold(tri):
    """Three grasps that `nicag data make` found for tri_hand on a household box hold
    under the headline success test: the hand really grasps in simulation."""
    from nicag.objects import load_object
    from nicag.sim import GraspSimulator

    recorded = json.loads(GRASPS.read_text())
    assert recorded["hand"] == NAME
    grasps = nicag.Grasp(*(torch.tensor(recorded[k], dtype=torch.float64) for k in ("t", "q", "theta")))
    results = GraspSimulator(tri, load_object(recorded["object"])).evaluate(grasps)
    assert sum(r.success for r in results) >= 2, [r.reason for r in results]
