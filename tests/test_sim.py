"""nicag.sim: the MuJoCo scene built from each hand's URDF and the success protocol, run
for real (no mocks)."""

from __future__ import annotations

import json
import math
import types

import mujoco
import numpy as np
import pytest
import torch
import trimesh

import nicag
from nicag.errors import InputError
from nicag.sim import (DROPPED, INITIAL_PENETRATION, NO_CONTACT, SLIPPED, UNSTABLE, GraspResult, GraspSimulator,
                       SimConfig, build_scene, success_rate)

RADIUS, HEIGHT, MASS = 0.035, 0.15, 0.3


@pytest.fixture(scope="module")
def cylinder():
    return trimesh.creation.cylinder(radius=RADIUS, height=HEIGHT, sections=32)


@pytest.fixture(scope="module")
def simulator(dlr, cylinder):
    return GraspSimulator(dlr, cylinder, SimConfig(object_mass=MASS))


def wrap_grasp() -> nicag.Grasp:
    """Five fingers and the thumb around the cylinder, designed by hand.

    In the hand base frame the cylinder's axis runs along y (across the fingers) with its
    centre 6 cm in front of the palm's back plane and 16.5 cm up, above the palm and the
    thumb's mounting: the slightly flexed fingers touch it from behind and curl over its
    top, the thumb (abducted away from the fingers, straight) from the front. Each finger
    angle is where that finger first touches the cylinder. Object frame: the cylinder is
    trimesh's (axis z), so the hand is turned +90 degrees about x and gravity (-z) pulls
    the cylinder along its axis: only friction holds it.
    """
    theta = [-0.26, 0.09, 0.09, 0.09,  # thumb j0..j3
             0.0, 0.24, 0.18, 0.18,  # index
             0.0, 0.30, 0.21, 0.21,  # middle
             0.0, 0.23, 0.17, 0.17,  # ring
             0.0, 0.16, 0.13, 0.13]  # little
    half = math.sqrt(0.5)
    # hand base in the object frame: R = Rx(90 deg), t = -R @ (0.06, 0, 0.165)
    return nicag.Grasp(torch.tensor([-0.06, 0.165, 0.0]), torch.tensor([half, half, 0.0, 0.0]), torch.tensor(theta))


def far_object():
    return trimesh.creation.box((0.03, 0.03, 0.03))


# ---- the protocol ---------------------------------------------------------------------
def test_wrap_grasp_holds_the_cylinder(simulator):
    (result,) = simulator.evaluate(wrap_grasp())
    assert isinstance(result, GraspResult)
    assert result.success, result
    assert result.reason == "" and result.phase == "done"
    assert result.object_displacement < 0.02
    assert result.contacts >= 4
    touching = set(result.touching_links)
    assert any(link.startswith("thumb") for link in touching)
    assert len({link.split("_")[0] for link in touching} - {"thumb"}) >= 3
    assert result.initial_penetration < 0.005
    assert result.sim_time > 0.8 and result.wall_time > 0
    # and it keeps holding: soft contacts let the object creep only slowly
    assert creep_in_one_second(simulator) < 5e-3


def creep_in_one_second(simulator) -> float:
    """Metres the object moves in the hand during one more second of holding."""
    scene = simulator.scene
    before, _ = scene.object_pose_in_hand()
    mujoco.mj_step(scene.model, scene.data, nstep=round(1.0 / scene.model.opt.timestep))
    after, _ = scene.object_pose_in_hand()
    return float(np.linalg.norm(after - before))


def test_no_slip_passes_stop_the_creep(dlr, cylinder):
    firm = GraspSimulator(dlr, cylinder, SimConfig(object_mass=MASS, noslip_iterations=5))
    assert firm.evaluate(wrap_grasp())[0].success
    assert creep_in_one_second(firm) < 1e-3


def test_the_same_grasp_fails_without_friction(dlr, cylinder):
    slippery = GraspSimulator(dlr, cylinder, SimConfig(object_mass=MASS, friction=0.01))
    (result,) = slippery.evaluate(wrap_grasp())
    assert not result.success
    assert result.reason in (SLIPPED, DROPPED)
    config = slippery.config
    assert result.object_displacement > config.max_displacement or result.object_rotation > config.max_rotation


def test_couplings_hold_in_simulation(simulator):
    simulator.evaluate(wrap_grasp())
    spec = simulator.hand.spec
    qpos = simulator.scene.data.qpos[simulator.scene.joint_qpos]
    for c in spec.couplings:
        follower, source = qpos[spec.index(c.follower)], qpos[spec.index(c.source)]
        assert abs(follower - (c.multiplier * source + c.offset)) < 3e-3, c


def test_a_hand_far_from_the_object_has_no_contact(simulator):
    spec = simulator.hand.spec
    far = nicag.Grasp(torch.tensor([0.5, 0.0, 0.0]), torch.tensor([1.0, 0, 0, 0]), torch.tensor(spec.closed))
    (result,) = simulator.evaluate(far)
    assert not result.success
    assert result.reason == NO_CONTACT
    assert result.contacts == 0 and result.touching_links == ()
    assert result.backoff > 0  # a clear approach was found, so the full pre-grasp was used


def test_a_hand_inside_the_object_is_rejected(simulator):
    spec = simulator.hand.spec
    inside = nicag.Grasp(torch.tensor([-0.01, 0.0, -0.04]), torch.tensor([1.0, 0, 0, 0]), torch.tensor(spec.pregrasp))
    (result,) = simulator.evaluate(inside)
    assert not result.success
    assert result.reason == INITIAL_PENETRATION
    assert result.initial_penetration > 0.01
    assert result.sim_time == 0.0


def test_without_an_initial_penetration_limit_the_physics_resolves_the_overlap(dlr, cylinder):
    # the paper's protocol: an overlapping grasp pose is simulated like any other
    lenient = GraspSimulator(dlr, cylinder, SimConfig.preset("paper").replace(object_mass=MASS))
    inside = nicag.Grasp(torch.tensor([-0.01, 0.0, -0.04]), torch.tensor([1.0, 0, 0, 0]), torch.tensor(dlr.spec.pregrasp))
    (result,) = lenient.evaluate(inside)
    assert result.reason != INITIAL_PENETRATION
    assert result.initial_penetration > 0.01 and result.sim_time > 0


def test_the_paper_reading_holds_a_grasp_that_starts_deep_in_the_object(dlr, cylinder):
    from nicag.evaluate import evaluate_grasps

    g = wrap_grasp()
    deep = nicag.Grasp(g.t + torch.tensor([0.015, 0.0, 0.0]), g.q, g.theta)  # palm 1.5 cm into the cylinder
    quality = evaluate_grasps(dlr, cylinder, deep[None], sim_config=SimConfig(object_mass=MASS))
    assert quality.paper_success_rate == 1.0  # the paper's reading: the physics pushes the hand out and it holds
    assert quality.success_rate == 0.0  # the headline: it started 1.5 cm deep
    assert quality.reasons == {INITIAL_PENETRATION: 1}
    shallow = evaluate_grasps(dlr, cylinder, g[None], sim_config=SimConfig(object_mass=MASS))
    assert shallow.success_rate == shallow.paper_success_rate == 1.0
    assert shallow.directions_held == shallow.directions == 6


def test_an_unstable_simulation_is_a_failed_result(dlr, cylinder, capfd):
    # servos ringing at up to 1 kHz, integrated in 50 ms steps: the state blows up
    coarse = GraspSimulator(dlr, cylinder, SimConfig(object_mass=MASS, timestep=0.05, servo_bandwidth=1000.0))
    (result,) = coarse.evaluate(wrap_grasp())
    assert not result.success
    assert result.reason == UNSTABLE
    assert "WARNING" not in capfd.readouterr().err  # reported in the result, not on stderr
    # the scene is reset for the next grasp: a clean one after a blow-up still runs
    (again,) = coarse.evaluate(wrap_grasp())
    assert again.reason == UNSTABLE
    assert mujoco.get_mju_user_warning() is None  # the warning handler is restored


def test_batches_single_grasps_and_objects_with_a_mesh(dlr, cylinder, simulator):
    far = nicag.Grasp(torch.tensor([0.5, 0.0, 0.0]), torch.tensor([1.0, 0, 0, 0]), torch.tensor(dlr.spec.pregrasp))
    inside = nicag.Grasp(torch.zeros(3), torch.tensor([1.0, 0, 0, 0]), torch.tensor(dlr.spec.pregrasp))
    results = simulator.evaluate(nicag.Grasp.cat([far[None], inside[None]]))
    assert [r.reason for r in results] == [NO_CONTACT, INITIAL_PENETRATION]
    assert success_rate(results) == 0.0 and success_rate([]) == 0.0
    json.dumps([r.to_dict() for r in results])
    wrapped = types.SimpleNamespace(mesh=cylinder, mass=0.25, name="cylinder")
    holder = GraspSimulator("dlr_hit2", wrapped)
    body = holder.scene.object_body
    assert holder.scene.model.body_mass[body] == pytest.approx(0.25)
    with pytest.raises(InputError):
        simulator.evaluate(nicag.Grasp(torch.zeros(3), torch.tensor([1.0, 0, 0, 0]), torch.zeros(5)))
    with pytest.raises(InputError):
        GraspSimulator(dlr, object())


def test_a_grasp_object_brings_its_mass_and_parts(dlr, cylinder):
    from nicag.objects import as_object

    obj = as_object(cylinder, name="cylinder", center=False)
    simulator = GraspSimulator(dlr, obj)
    body = simulator.scene.object_body
    assert simulator.scene.model.body_mass[body] == pytest.approx(obj.mass)
    assert len(simulator.scene.object_geoms) == len(obj.convex_parts())
    assert simulator.evaluate(wrap_grasp())[0].success


def test_object_mass_and_inertia(dlr, cylinder):
    scene = build_scene(dlr, cylinder, SimConfig(collision="hull"))
    body = scene.object_body
    assert scene.model.body_mass[body] == pytest.approx(500.0 * cylinder.volume, rel=1e-6)
    expected = np.sort(np.linalg.eigvalsh(cylinder.moment_inertia * 500.0))
    assert np.allclose(np.sort(scene.model.body_inertia[body]), expected, rtol=1e-4)
    assert scene.model.geom_friction[scene.object_geoms[0], 0] == pytest.approx(0.9)


def test_config_is_checked():
    with pytest.raises(InputError):
        SimConfig(timestep=0.0)
    with pytest.raises(InputError):
        SimConfig(condim=5)
    with pytest.raises(InputError):
        SimConfig(pregrasp_candidates=((0.05, 2.0),))
    with pytest.raises(InputError):
        SimConfig().replace(no_such_field=1)
    assert SimConfig().replace(friction=0.5).friction == 0.5


# ---- the scene of every registered hand -------------------------------------------------
def test_every_hand_steps_cleanly_within_its_limits(hand):
    scene = build_scene(hand, far_object())
    spec = hand.spec
    model, data = scene.model, scene.data
    assert model.nu == len(spec.free_joints)
    span = spec.upper - spec.lower
    away = np.array([0.0, 0.0, 1.0])  # the box sits at the origin, out of reach
    for goal in (spec.upper + 0.3 * span, spec.lower - 0.3 * span):
        scene.reset()
        scene.place(away, [1.0, 0, 0, 0], spec.couple(spec.pregrasp))
        data.ctrl[:] = goal[scene.actuated]
        mujoco.mj_step(model, data, nstep=200)
        assert all(data.warning[k].number == 0 for k in range(len(data.warning))), "MuJoCo warned"
        qpos = data.qpos[scene.joint_qpos]
        assert np.isfinite(qpos).all()
        assert (qpos <= spec.upper + 5e-3).all() and (qpos >= spec.lower - 5e-3).all(), qpos
        # the servos do push: some joint reached the limit it was sent past
        limit = spec.upper if goal[0] > spec.upper[0] else spec.lower
        assert (np.abs(qpos - limit)[scene.actuated] < 5e-3).any()


def test_the_protocol_runs_for_every_hand(hand):
    from nicag.sim.protocol import approach_direction

    direction = approach_direction(hand)
    assert direction.shape == (3,) and abs(np.linalg.norm(direction) - 1) < 1e-9
    simulator = GraspSimulator(hand, far_object())
    far = nicag.Grasp(torch.tensor([0.0, 0.0, 1.0]), torch.tensor([1.0, 0, 0, 0]), torch.tensor(hand.spec.closed))
    (result,) = simulator.evaluate(far)
    assert result.reason == NO_CONTACT


def test_mujoco_and_torch_kinematics_agree(hand):
    scene = build_scene(hand, far_object())
    kin = hand.kinematics(dtype=torch.float64)
    spec = hand.spec
    rng = np.random.default_rng(0)
    model, data = scene.model, scene.data
    for _ in range(5):
        theta = spec.couple(rng.uniform(spec.lower, spec.upper))
        scene.place([0.0, 0.0, 0.0], [1.0, 0, 0, 0], theta)
        with torch.no_grad():
            poses = kin.link_poses(torch.tensor(theta))
        assert set(spec.fingertip_links) <= set(poses)
        for link, pose in poses.items():
            body = model.body(link).id
            assert np.abs(data.xpos[body] - pose[:3, 3].numpy()).max() < 1e-6, link
            assert np.abs(data.xmat[body].reshape(3, 3) - pose[:3, :3].numpy()).max() < 1e-6, link


def test_contact_exclusions_cover_joints_and_the_root(hand):
    scene = build_scene(hand, far_object())
    model = scene.model
    excluded = {frozenset((model.body(int(a)).name, model.body(int(b)).name))
                for a, b in zip(model.exclude_signature >> 16, model.exclude_signature & 0xFFFF)}
    info = hand.urdf_info
    for joint in info.joints:
        assert frozenset((joint.parent, joint.child)) in excluded, joint.name
        if joint.parent == info.root_link:
            assert frozenset((info.root_link, joint.child)) in excluded


# ---- the command line -----------------------------------------------------------------
def test_cli_eval_prints_results_and_writes_json(tmp_path, cylinder, capsys):
    from nicag.cli.main import main

    mesh_path = tmp_path / "cylinder.stl"
    cylinder.export(mesh_path)
    grasp = wrap_grasp()
    grasps = tmp_path / "grasps.npz"
    np.savez(grasps, t=grasp.t[None].numpy(), q=grasp.q[None].numpy(), theta=grasp.theta[None].numpy())
    out = tmp_path / "results.json"
    code = main(["sim", "eval", "--hand", "dlr_hit2", "--object", str(mesh_path), "--mesh-frame",
                 "--grasps", str(grasps), "--mass", str(MASS), "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "held" in printed and "6/6" in printed and "success rate 1.000 (1/1)" in printed
    assert "success test headline" in printed
    payload = json.loads(out.read_text())
    assert payload["success_rate"] == 1.0 and payload["results"][0]["success"] is True
    assert payload["success_test"]["preset"] == "headline" and payload["results"][0]["directions_held"] == 6
    assert main(["sim", "eval", "--object", str(mesh_path), "--grasps", str(grasps), "--mass", str(MASS),
                 "--preset", "paper", "--quiet"]) == 0
    assert "success test paper" in capsys.readouterr().out

    table = tmp_path / "table.npy"
    np.save(table, grasp.as_array()[None].numpy())
    assert main(["sim", "eval", "--object", str(mesh_path), "--mesh-frame", "--grasps", str(table),
                 "--mass", str(MASS), "--quiet"]) == 0
    assert "success rate 1.000" in capsys.readouterr().out


@pytest.mark.parametrize("content", [b"not numpy", None, "wrong keys", "wrong dof"])
def test_cli_bad_grasp_files_are_named(tmp_path, cylinder, capsys, content):
    from nicag.cli.main import main

    mesh_path = tmp_path / "cylinder.stl"
    cylinder.export(mesh_path)
    path = tmp_path / "grasps.npz"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content == "wrong keys":
        np.savez(path, a=np.zeros(3))
    elif content == "wrong dof":
        np.savez(path, t=np.zeros((2, 3)), q=np.tile([1.0, 0, 0, 0], (2, 1)), theta=np.zeros((2, 7)))
    code = main(["sim", "eval", "--object", str(mesh_path), "--mesh-frame", "--grasps", str(path)])
    assert code == 1
    err = capsys.readouterr().err
    assert str(path) in err and "Traceback" not in err
