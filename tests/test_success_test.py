"""The headline success test cannot be fooled: hand-built poses that support or pierce
the object fail with the right reason, real grasps hold in all six gravity directions,
and the paper's lenient reading is kept as its own labelled preset."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import trimesh

import sim_poses as poses
from nicag import Grasp
from nicag.errors import InputError
from nicag.sim import (DROPPED, INITIAL_PENETRATION, SIM_PRESETS, SLIPPED, TOO_FEW_FINGERS, GraspSimulator,
                       SimConfig, check_same_success_test, paper_reading, with_rules)

HEADLINE = SimConfig(object_mass=poses.CUBE_MASS)
PAPER = paper_reading(HEADLINE)


def judge(hand, obj, grasp, config=HEADLINE):
    (result,) = GraspSimulator(hand, obj, config).evaluate(grasp)
    return result


@pytest.fixture(scope="module")
def cube():
    return poses.cube()


@pytest.mark.parametrize("closed", [False, True], ids=["open", "closed"])
def test_an_object_lying_on_the_palm_is_not_a_grasp(dlr, cube, closed):
    grasp = poses.palm_support(dlr, closed=closed)
    assert judge(dlr, cube, grasp, PAPER).success  # the paper's reading calls it held
    result = judge(dlr, cube, grasp)
    # thrown off by the shake, or still lying there with no two fingers on it
    assert not result.success and result.reason in (TOO_FEW_FINGERS, DROPPED, SLIPPED)
    assert result.directions_held == 0 and len(result.direction_reasons) == 6


def test_an_object_lying_on_the_back_of_the_hand_is_not_a_grasp(dlr, cube):
    grasp = poses.back_support(dlr, closed=True)
    assert judge(dlr, cube, grasp, PAPER).success
    result = judge(dlr, cube, grasp)
    assert not result.success and result.reason in (TOO_FEW_FINGERS, DROPPED, SLIPPED)
    assert result.directions_held == 0 and result.touching_fingers == 0


@pytest.mark.parametrize("sink", [0.009, 0.02])
def test_a_palm_deep_in_the_object_is_rejected_on_the_real_meshes(dlr, cube, sink):
    grasp = poses.palm_support(dlr, sink=sink)
    assert judge(dlr, cube, grasp, PAPER).success
    result = judge(dlr, cube, grasp)
    assert result.reason == INITIAL_PENETRATION and result.sim_time == 0
    assert result.initial_depth == pytest.approx(sink, abs=1e-3)
    assert result.initial_volume > HEADLINE.max_initial_volume


def test_fingers_through_a_thin_plate_are_caught_by_the_overlap_volume(dlr):
    plate = poses.plate(0.004)
    grasp = poses.pierced_plate(dlr)
    assert judge(dlr, plate, grasp, PAPER).success
    result = judge(dlr, plate, grasp)
    assert result.reason == INITIAL_PENETRATION
    # the plate's surface lies up to half a finger's width inside each finger, and the
    # intersection is a finger's cross-section times 4 mm, four times over
    assert result.initial_depth > HEADLINE.max_initial_depth
    assert result.initial_volume > 2 * HEADLINE.max_initial_volume


def test_the_shake_alone_throws_off_an_object_resting_on_the_palm(dlr, cube):
    # gravity along -z only and any contact allowed: only the shake is left to judge
    resting = HEADLINE.replace(gravity_directions=((0.0, 0.0, -1.0),), min_fingers=0)
    grasp = poses.palm_support(dlr)
    result = judge(dlr, cube, grasp, resting)
    assert not result.success and result.phase == "shake"
    peak = resting.shake_amplitude * (2 * math.pi * resting.shake_frequency) ** 2
    assert peak > 2.5 * resting.gravity
    gentle = resting.replace(shake_amplitude=0.008, shake_frequency=5.0, shake_rotation=0.0)  # the paper's 0.8 g
    assert judge(dlr, cube, grasp, gentle).success
    quick = resting.replace(shake_amplitude=0.005, shake_frequency=10.0)  # 2 g, but too brief to throw it
    assert judge(dlr, cube, grasp, quick).success


def test_a_wrap_grasp_holds_in_every_direction(dlr):
    from test_sim import MASS, wrap_grasp

    cylinder = trimesh.creation.cylinder(radius=0.035, height=0.15, sections=32)
    result = judge(dlr, cylinder, wrap_grasp(), SimConfig(object_mass=MASS))
    assert result.success and result.directions_held == 6
    assert result.direction_reasons == ("",) * 6
    assert result.touching_fingers >= 4
    assert result.object_displacement < HEADLINE.max_displacement and result.object_rotation < HEADLINE.max_rotation


def test_stopping_at_the_first_failure_gives_the_same_verdict(dlr, cube):
    simulator = GraspSimulator(dlr, cube, HEADLINE)
    grasp = poses.palm_support(dlr, closed=True)
    (full,) = simulator.evaluate(grasp)
    (short,) = simulator.evaluate(grasp, stop_at_failure=True)
    assert full.success == short.success and full.reason == short.reason
    assert len(short.direction_reasons) == 1 < len(full.direction_reasons)


def test_random_wrist_poses_almost_never_succeed(dlr):
    from nicag.evaluate import random_wrist_grasps
    from nicag.objects import load_object

    held = 0
    for name in ("household/sphere_00", "household/box_00", "adversarial/c0_d1"):
        obj = load_object(name)
        results = GraspSimulator(dlr, obj).evaluate(random_wrist_grasps(dlr, obj, 12, seed=3), stop_at_failure=True)
        held += sum(r.success for r in results)
    assert held <= 1  # of 36


def test_presets_and_their_labels():
    assert SimConfig() == SIM_PRESETS["headline"] == SimConfig.preset("headline")
    assert SimConfig().success_test() == {"preset": "headline", "version": 2, "changes": {}}
    paper = SimConfig.preset("paper")
    assert paper.success_test()["preset"] == "paper" and paper.label() == "paper"
    assert len(paper.gravity_directions) == 1 and not paper.needs_overlap and paper.min_fingers == 0
    assert SimConfig(friction=0.3).label() == "headline, friction=0.3"
    # the paper reading keeps the scene and swaps the rules
    assert paper_reading(SimConfig(friction=0.3)) == paper.replace(friction=0.3)
    with pytest.raises(InputError, match="unknown success-test preset 'lenient'"):
        SimConfig.preset("lenient")
    # and back: the headline's rules put into a paper config with its own scene
    assert with_rules(paper.replace(friction=0.3), "headline") == SimConfig(friction=0.3)


def test_figures_from_different_success_tests_are_refused():
    check_same_success_test(SimConfig().success_test(), SimConfig().success_test(), "a", "b")
    with pytest.raises(InputError, match="dataset.*'paper' v2.*'headline' v2.*cannot be compared"):
        check_same_success_test(SimConfig.preset("paper").success_test(), SimConfig().success_test(),
                                "the dataset", "this evaluation")


@pytest.mark.parametrize("bad", [
    {"gravity_directions": ()}, {"gravity_directions": ((0.0, 0.0, 0.0),)}, {"gravity_directions": ((1.0, 2.0),)},
    {"max_rotation": 0.0}, {"max_initial_volume": -1.0}, {"min_fingers": 1.5}, {"overlap_pitch": 0.0},
])
def test_bad_protocol_numbers_are_refused_by_name(bad):
    (name,) = bad
    with pytest.raises(InputError, match=f"SimConfig.{name}"):
        SimConfig(**bad)


def test_gravity_directions_are_normalized():
    config = SimConfig(gravity_directions=((0.0, 0.0, -2.0), (3.0, 4.0, 0.0)))
    assert config.gravity_directions == ((0.0, 0.0, -1.0), (0.6, 0.8, 0.0))
    assert np.allclose(np.linalg.norm(SimConfig().gravity_directions, axis=1), 1.0)


def test_results_carry_every_direction(dlr, cube):
    result = judge(dlr, cube, poses.palm_support(dlr, closed=True))
    data = result.to_dict()
    assert data["direction_reasons"] == list(result.direction_reasons)
    assert set(data) >= {"directions_held", "object_rotation", "touching_fingers", "initial_depth", "initial_volume"}
    assert torch.is_tensor(poses.palm_support(dlr).t)


# Found by synthesis, `GraspOptimizer(dlr).synthesize(mesh, 4, seed=0)` (the `optimize`
# synthesizer, validated under the headline test), kept here to five decimals.
SYNTHESIZED = {
    "power grasp of a cylinder": (
        lambda: trimesh.creation.cylinder(radius=0.03, height=0.12, sections=32),
        [0.09524, 0.15246, -0.03774], [0.61, 0.65744, -0.22243, -0.38236],
        [-0.1373, 0.1679, 0.1669, 0.1669, 0.0309, 0.1695, 0.1684, 0.1684, 0.0132, 0.194, 0.1707, 0.1707,
         -0.0328, 0.2062, 0.1301, 0.1301, 0.1069, 0.1983, 0.1705, 0.1705]),
    "pinch of a small box": (
        lambda: trimesh.creation.box((0.04, 0.04, 0.04)),
        [0.04181, 0.15764, -0.06751], [0.44883, 0.31204, 0.27679, -0.79029],
        [-0.0337, 0.1788, 0.2441, 0.2441, 0.0621, 0.216, 0.1197, 0.1197, 0.0505, 0.1221, 0.1505, 0.1505,
         0.0038, 0.3766, 0.2716, 0.2716, 0.0932, 0.4369, 0.3006, 0.3006]),
}


@pytest.mark.parametrize("name", list(SYNTHESIZED))
def test_synthesized_grasps_hold_in_every_direction(dlr, name):
    make, t, q, theta = SYNTHESIZED[name]
    grasp = Grasp(torch.tensor(t, dtype=torch.float64), torch.tensor(q, dtype=torch.float64),
                        torch.tensor(theta, dtype=torch.float64))
    result = judge(dlr, make(), grasp, SimConfig())
    assert result.success and result.directions_held == 6, result.direction_reasons
    assert result.touching_fingers >= 3 and result.initial_depth <= SimConfig().max_initial_depth


def test_fingers_are_the_chains_below_the_branch_on_any_hand(dlr):
    import nicag

    fingers = dlr.link_fingers
    assert {fingers[f"{name}_tip"] for name in ("thumb", "index", "middle", "ring", "little")} == \
        {"thumb_j0", "index_j0", "middle_j0", "ring_j0", "little_j0"}
    assert fingers["palm"] is None and fingers["grasp_frame"] is None and fingers["thumb_base"] == "thumb_j0"
    # a gripper whose two fingers hang from a wrist roll and a slider: those are not fingers
    from pathlib import Path

    gripper = nicag.load_hand(str(Path(__file__).parent / "fixtures" / "gripper" / "gripper.urdf"))
    fingers = gripper.link_fingers
    assert fingers["wrist"] is None and fingers["slider"] is None
    assert fingers["left_tip"] == fingers["left_proximal"] != fingers["right_tip"]
    assert len(set(fingers.values()) - {None}) == 2
