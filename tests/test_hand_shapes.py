"""Hand descriptions in the shapes published hands come in, written here by hand: a
four-fingered hand with virtual frames fixed to its base, a hand whose collision geometry
is mesh files only, and a three-fingered gripper driven through <mimic> joints. Each
check compares what the toolkit finds (fingers, palm, approach, aperture) with values
worked out from the geometry written (planar trigonometry), not from the code."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import dataclass

import numpy as np
import pytest
import torch
import trimesh

import nicag
from nicag.data.hand_frames import hand_frames
from nicag.hand_aperture import open_aperture

WIDTH = 0.016  # finger cross-section (m)
PALM_TOP = 0.02  # the palm box (PALM_SIDE square) spans z in [0, PALM_TOP]
PALM_SIDE = 0.12
SPREAD = 0.045  # fingers stand this far from the palm's centre line


@dataclass
class Finger:
    name: str
    base: tuple  # (x, y) on the palm's top face
    toward: tuple  # unit (x, y): the way the finger curls on closing
    lengths: tuple = (0.04, 0.03, 0.02)
    abduction: bool = False  # a sideways joint at the base, before the flexion joints
    tip_frame: bool = True  # a link on a fixed joint at the end, as published hands have
    mimic_of: str | None = None  # the first flexion joint follows this joint
    distal_mimic: bool = False  # flexion joints after the first follow the one before


def _geometry(kind: str, size, origin, folder, name) -> str:
    """A collision element: a box primitive, or the same box as an STL/OBJ file."""
    xyz = " ".join(f"{v:.6g}" for v in origin)
    if kind == "box":
        shape = f'<box size="{" ".join(f"{v:.6g}" for v in size)}"/>'
    else:
        path = folder / f"{name}.{kind}"
        trimesh.creation.box(extents=size).export(path)
        shape = f'<mesh filename="package://meshes/{path.name}"/>'
    return f'<collision><origin xyz="{xyz}"/><geometry>{shape}</geometry></collision>'


def hand_urdf(folder, name: str, fingers, *, virtual_frames=(), palm_link=False, kind="box",
              flex_upper=1.0) -> "Path":  # noqa: F821
    """A URDF of a box palm with `fingers` standing along +z on its top face.

    Every flexion joint bends about z x toward (a positive angle curls the finger toward
    `toward`) with limits [0, flex_upper]; the default closed configuration, 0.7 of each
    range, is then 0.7 * flex_upper per flexion joint and 0 for an abduction joint
    (limits [-0.35, 0.15]). `kind` "stl"/"obj" writes each box as a mesh file instead."""
    meshes = folder / "meshes"
    meshes.mkdir(exist_ok=True)
    links, joints = [], []
    palm = _geometry(kind, (PALM_SIDE, PALM_SIDE, PALM_TOP), (0, 0, PALM_TOP / 2), meshes, "palm")
    if palm_link:  # published hands often put the palm's shape on a link fixed to an empty base
        links += ['<link name="base_link"/>', f'<link name="palm_link">{palm}</link>']
        joints.append('<joint name="base_to_palm" type="fixed"><parent link="base_link"/><child link="palm_link"/>'
                      '</joint>')
        root = "base_link"
    else:
        links.append(f'<link name="palm">{palm}</link>')
        root = "palm"
    for frame, xyz in virtual_frames:
        links.append(f'<link name="{frame}"/>')
        joints.append(f'<joint name="{frame}_joint" type="fixed"><parent link="{root}"/><child link="{frame}"/>'
                      f'<origin xyz="{" ".join(map(str, xyz))}"/></joint>')
    for f in fingers:
        axis = (-f.toward[1], f.toward[0], 0.0)  # z x toward
        parent, origin = root, (f.base[0], f.base[1], PALM_TOP)
        if f.abduction:
            knuckle = f"{f.name}_knuckle"
            links.append(f'<link name="{knuckle}">'
                         + _geometry(kind, (WIDTH, WIDTH, 0.004), (0, 0, 0.002), meshes, knuckle) + "</link>")
            joints.append(f'<joint name="{f.name}_j0" type="revolute"><parent link="{parent}"/>'
                          f'<child link="{knuckle}"/><origin xyz="{" ".join(map(str, origin))}"/>'
                          f'<axis xyz="{f.toward[0]} {f.toward[1]} 0"/>'
                          f'<limit lower="-0.35" upper="0.15" effort="1" velocity="1"/></joint>')
            parent, origin = knuckle, (0, 0, 0)
        for k, length in enumerate(f.lengths, start=1):
            link = f"{f.name}_link{k}"
            links.append(f'<link name="{link}">'
                         + _geometry(kind, (WIDTH, WIDTH, length), (0, 0, length / 2), meshes, link) + "</link>")
            mimic = ""
            if k == 1 and f.mimic_of:
                mimic = f'<mimic joint="{f.mimic_of}" multiplier="1" offset="0"/>'
            elif k > 1 and f.distal_mimic:
                mimic = f'<mimic joint="{f.name}_j{k - 1}" multiplier="1" offset="0"/>'
            joints.append(f'<joint name="{f.name}_j{k}" type="revolute"><parent link="{parent}"/>'
                          f'<child link="{link}"/><origin xyz="{" ".join(map(str, origin))}"/>'
                          f'<axis xyz="{" ".join(map(str, axis))}"/>'
                          f'<limit lower="0" upper="{flex_upper}" effort="1" velocity="1"/>{mimic}</joint>')
            parent, origin = link, (0, 0, length)
        if f.tip_frame:
            links.append(f'<link name="{f.name}_tip"/>')
            joints.append(f'<joint name="{f.name}_tip_joint" type="fixed"><parent link="{parent}"/>'
                          f'<child link="{f.name}_tip"/><origin xyz="0 0 {f.lengths[-1]}"/></joint>')
    path = folder / f"{name}.urdf"
    path.write_text(f'<robot name="{name}">\n' + "\n".join(links + joints) + "\n</robot>\n")
    return path


def tip_position(f: Finger, flex: float) -> np.ndarray:
    """Where the finger's end is with every flexion joint at `flex` and no abduction:
    planar forward kinematics in the plane of z and `toward`."""
    along = up = angle = 0.0
    for length in f.lengths:
        angle += flex
        along += length * math.sin(angle)
        up += length * math.cos(angle)
    return np.array([f.base[0] + along * f.toward[0], f.base[1] + along * f.toward[1], PALM_TOP + up])


def expected_approach(fingers, flex: float) -> np.ndarray:
    """From the palm box's centre (0, 0, PALM_TOP / 2) to the closed fingertips' centroid."""
    vector = np.mean([tip_position(f, flex) for f in fingers], axis=0) - np.array([0, 0, PALM_TOP / 2])
    return vector / np.linalg.norm(vector)


# (a) three fingers in a row at x = -SPREAD curling toward +x, a thumb at x = +SPREAD curling
# toward -x; four joints each (abduction and three flexions): 16 joints
FOUR = [Finger("index", (-SPREAD, 0.03), (1, 0), abduction=True),
        Finger("middle", (-SPREAD, 0.0), (1, 0), abduction=True),
        Finger("ring", (-SPREAD, -0.03), (1, 0), abduction=True),
        Finger("thumb", (SPREAD, 0.0), (-1, 0), abduction=True)]
VIRTUAL = (("palm_center", (0, 0, 0.01)), ("grasp_site", (0, 0, 0.08)))


@pytest.fixture(scope="module")
def four(tmp_path_factory):
    path = hand_urdf(tmp_path_factory.mktemp("four"), "four_finger", FOUR, virtual_frames=VIRTUAL, palm_link=True)
    return nicag.load_hand(path)


def test_a_four_fingered_hand_with_virtual_frames(four):
    spec = four.spec
    assert spec.dof == 16
    assert spec.fingertip_links == ("index_tip", "middle_tip", "ring_tip", "thumb_tip")
    fingers = four.link_fingers
    for frame in ("base_link", "palm_link", "palm_center", "grasp_site"):
        assert fingers[frame] is None, frame
    assert {fingers[f"{f.name}_tip"] for f in FOUR} == {f"{f.name}_j0" for f in FOUR}
    assert fingers["thumb_link2"] == fingers["thumb_knuckle"] == "thumb_j0"
    frames = hand_frames(four)
    assert set(frames.fingers) == {"index_j0", "middle_j0", "ring_j0", "thumb_j0"}  # no palm chain
    assert frames.fingers["ring_j0"] == [8, 9, 10, 11]
    np.testing.assert_allclose(four.approach, expected_approach(FOUR, 0.7), atol=1e-9)


def test_the_aperture_of_the_open_four_fingered_hand(four):
    # open: fingers straight up; the thumb's tip is farthest from the others' centroid, and the
    # sphere halfway between the thumb and the middle finger touches both inner faces:
    # diameter = 2 * SPREAD between the finger axes less a finger width (7.4 cm); the index and
    # ring fingers' edges are sqrt((SPREAD - WIDTH / 2)^2 + (0.03 - WIDTH / 2)^2) = 4.3 cm from
    # its centre, beyond its 3.7 cm radius
    aperture = open_aperture(four)
    assert aperture.opposing == "thumb_tip" and aperture.others == ("index_tip", "middle_tip", "ring_tip")
    assert aperture.diameter == pytest.approx(2 * SPREAD - WIDTH, abs=1e-9)
    np.testing.assert_allclose(aperture.centre, [0, 0, PALM_TOP + 0.09], atol=1e-9)
    spec = nicag.HandSpec.from_urdf(four.spec.urdf, metadata={"opposing_finger": "index_tip"})
    assert open_aperture(nicag.load_hand(spec)).opposing == "index_tip"
    with pytest.raises(nicag.errors.HandSpecError, match="opposing_finger 'palm_center' is not one of its fingertip"):
        open_aperture(nicag.load_hand(nicag.HandSpec.from_urdf(four.spec.urdf,
                                                               metadata={"opposing_finger": "palm_center"})))


# (b) collision geometry as mesh files only, no tip frames: the distal links end the fingers
THREE = [Finger("f1", (-SPREAD, 0.025), (1, 0), tip_frame=False),
         Finger("f2", (-SPREAD, -0.025), (1, 0), tip_frame=False),
         Finger("thumb", (SPREAD, 0.0), (-1, 0), tip_frame=False)]


@pytest.mark.parametrize("kind", ["stl", "obj"])
def test_a_hand_of_mesh_files(tmp_path, kind):
    path = hand_urdf(tmp_path, "mesh_hand", THREE, kind=kind, virtual_frames=(("imu", (0.01, 0, 0.005)),))
    hand = nicag.load_hand(path)
    assert all(g.kind == "mesh" for link in hand.spec.geometry_links for g in hand.urdf_info.geometry[link])
    assert hand.spec.fingertip_links == ("f1_link3", "f2_link3", "thumb_link3")
    assert hand.link_fingers["palm"] is None and hand.link_fingers["imu"] is None
    assert {hand.link_fingers[tip] for tip in hand.spec.fingertip_links} == {"f1_j1", "f2_j1", "thumb_j1"}
    # the distal links' frames sit at their bases; a fingertip link that carries geometry
    # ends at the middle of its far face, the finger's whole length out
    np.testing.assert_allclose(hand.approach, expected_approach(THREE, 0.7), atol=1e-9)


def test_an_open_link_mesh_is_taken_as_its_convex_hull(tmp_path):
    # published hands ship open shells (a missing face); the contact checks need an inside
    path = hand_urdf(tmp_path, "open_palm", THREE, kind="stl")
    palm_file = tmp_path / "meshes" / "palm.stl"
    box = trimesh.load(palm_file, force="mesh")
    open_box = trimesh.Trimesh(box.vertices, box.faces[2:], process=False)  # two triangles gone
    assert not open_box.is_watertight
    open_box.export(palm_file)
    hand = nicag.load_hand(path)
    from nicag.contact import ContactEvaluator
    from nicag.geometry import geometry_mesh, is_closed_by_hull

    (palm,) = [geometry_mesh(g) for g in hand.urdf_info.geometry["palm"]]
    assert palm.is_watertight and is_closed_by_hull(palm)
    assert palm.volume == pytest.approx(PALM_SIDE * PALM_SIDE * PALM_TOP, rel=1e-6)  # the box (STL: float32)
    finger = geometry_mesh(hand.urdf_info.geometry["f1_link1"][0])
    assert not is_closed_by_hull(finger)  # closed files are read as they are
    ContactEvaluator(hand, trimesh.creation.icosphere(radius=0.03), pitch=0.005)  # refused before
    out = subprocess.run([sys.executable, "-m", "nicag.cli.main", "hands", "show", str(path)], check=True,
                         capture_output=True, text=True).stdout
    assert "open meshes, taken as their convex hulls (as MuJoCo collides them): palm\n" in out


# (c) a three-fingered gripper: one motor, every other joint a <mimic> of it; fingers at
# 120 degrees around the palm centre, each curling toward it: approach +z by symmetry
GRIPPER = [Finger(f"finger{k}", (SPREAD * math.cos(a), SPREAD * math.sin(a)), (-math.cos(a), -math.sin(a)),
                  lengths=(0.05, 0.035), mimic_of=None if k == 1 else "finger1_j1", distal_mimic=True)
           for k, a in enumerate((0.0, 2 * math.pi / 3, 4 * math.pi / 3), start=1)]


def test_a_gripper_with_mimic_joints(tmp_path):
    hand = nicag.load_hand(hand_urdf(tmp_path, "mimic_gripper", GRIPPER, virtual_frames=(("tcp", (0, 0, 0.1)),)))
    spec = hand.spec
    assert spec.dof == 6 and spec.free_joints == ("finger1_j1",)
    assert {(c.follower, c.source) for c in spec.couplings} == {
        ("finger1_j2", "finger1_j1"), ("finger2_j1", "finger1_j1"), ("finger2_j2", "finger1_j1"),
        ("finger3_j1", "finger1_j1"), ("finger3_j2", "finger1_j1")}  # mimics of mimics: to the motor
    assert spec.fingertip_links == ("finger1_tip", "finger2_tip", "finger3_tip")
    assert hand.link_fingers["palm"] is None and hand.link_fingers["tcp"] is None
    assert {hand.link_fingers[t] for t in spec.fingertip_links} == {"finger1_j1", "finger2_j1", "finger3_j1"}
    np.testing.assert_allclose(spec.closed, 0.7)  # every joint at 0.7 of [0, 1]: the couplings hold
    np.testing.assert_allclose(hand.approach, [0, 0, 1], atol=1e-9)
    np.testing.assert_allclose(hand.approach, expected_approach(GRIPPER, 0.7), atol=1e-9)
    # a coupled theta sets the followers from the motor
    theta = spec.couple(np.r_[0.4, np.zeros(5)])
    np.testing.assert_allclose(theta, 0.4)


def test_fingers_that_curl_with_negative_angles_close_as_far(tmp_path):
    # the FOUR hand with every flexion axis reversed and its limits [-1, 0]: the same
    # finger shapes at theta' = -theta, so closing 0.7 of the way from zero is theta' = -0.7
    # and the approach is the original's at 0.7 (the plain default, -1 + 0.7, would give
    # the original's at 0.3)
    path = hand_urdf(tmp_path, "negative", FOUR)
    text = path.read_text()
    for f in FOUR:
        axis = " ".join(map(str, (-f.toward[1], f.toward[0], 0.0)))
        flipped = " ".join(map(str, (f.toward[1], -f.toward[0], 0.0)))
        text = text.replace(f'<axis xyz="{axis}"/><limit lower="0" upper="1.0"',
                            f'<axis xyz="{flipped}"/><limit lower="-1.0" upper="0"')
    path.write_text(text)
    hand = nicag.load_hand(path)
    spec = hand.spec
    flexion = [spec.index(f"{f.name}_j{k}") for f in FOUR for k in (1, 2, 3)]
    np.testing.assert_allclose(spec.lower[flexion], -1.0)  # the edit took
    np.testing.assert_allclose(spec.pregrasp[flexion], 0.0)
    np.testing.assert_allclose(spec.closed[flexion], -0.7)
    np.testing.assert_allclose(hand.approach, expected_approach(FOUR, 0.7), atol=1e-9)
    abduction = [spec.index(f"{f.name}_j0") for f in FOUR]
    np.testing.assert_allclose(spec.closed[abduction], -0.35 + 0.7 * 0.5)  # zero inside: the plain default


def jaw_gripper_urdf(folder, travel=0.04, jaw=(0.02, 0.01, 0.05)) -> "Path":  # noqa: F821
    """Two box jaws on prismatic joints along -y and +y from the palm's top; at zero their
    inner faces meet at y = 0, at `travel` they stand 2 * travel apart."""
    depth, width, length = jaw
    links, joints = [f'<link name="palm">{_geometry("box", (PALM_SIDE, PALM_SIDE, PALM_TOP), (0, 0, PALM_TOP / 2), folder, "p")}</link>'], []
    for side, sign in (("left", 1), ("right", -1)):
        links.append(f'<link name="{side}_jaw">'
                     + _geometry("box", jaw, (0, sign * width / 2, length / 2), folder, side) + "</link>")
        joints.append(f'<joint name="{side}_slide" type="prismatic"><parent link="palm"/><child link="{side}_jaw"/>'
                      f'<origin xyz="0 0 {PALM_TOP}"/><axis xyz="0 {sign} 0"/>'
                      f'<limit lower="0" upper="{travel}" effort="20" velocity="0.1"/></joint>')
    path = folder / "jaws.urdf"
    path.write_text('<robot name="jaws">\n' + "\n".join(links + joints) + "\n</robot>\n")
    return path


def test_a_gripper_whose_jaws_meet_at_zero_opens_at_its_far_limit(tmp_path):
    hand = nicag.load_hand(jaw_gripper_urdf(tmp_path))
    spec = hand.spec
    assert spec.fingertip_links == ("left_jaw", "right_jaw")
    np.testing.assert_allclose(spec.pregrasp, 0.04)  # open: the far limit
    np.testing.assert_allclose(spec.closed, 0.04 - 0.7 * 0.04)
    # the jaws carry their geometry: each tip is the middle of its far face
    tips = hand.kinematics(dtype=torch.float64).fingertips(torch.tensor(spec.pregrasp)).numpy()
    np.testing.assert_allclose(tips, [[0, 0.045, PALM_TOP + 0.05], [0, -0.045, PALM_TOP + 0.05]], atol=1e-12)
    # the largest sphere between them: 4 cm to either inner face, 5 cm to the palm
    assert open_aperture(hand).diameter == pytest.approx(0.08, abs=0.002)
    np.testing.assert_allclose(hand.approach, [0, 0, 1], atol=1e-9)


def test_mimic_tags_that_form_a_cycle_are_refused(tmp_path):
    path = hand_urdf(tmp_path, "cycle", GRIPPER)
    motor = '<limit lower="0" upper="1.0" effort="1" velocity="1"/></joint>'
    text = path.read_text().replace(motor, motor.replace("/></joint>", '/><mimic joint="finger2_j1"/></joint>'), 1)
    path.write_text(text)
    with pytest.raises(nicag.errors.HandSpecError, match="mimic> tags of joints finger1_j1, finger2_j1 form a cycle"):
        nicag.HandSpec.from_urdf(path)


def test_fingertip_rules_for_side_frames(tmp_path):
    # a sensor frame on a finger's inner link and one beside its tip frame are not fingertips
    path = hand_urdf(tmp_path, "frames", [Finger("f1", (-0.03, 0.0), (1, 0)), Finger("f2", (0.03, 0.0), (-1, 0))])
    text = path.read_text().replace("</robot>", (
        '<link name="f1_sensor"/><joint name="f1_sensor_joint" type="fixed"><parent link="f1_link1"/>'
        '<child link="f1_sensor"/><origin xyz="0 0 0.01"/></joint>'
        '<link name="f2_pad"/><joint name="f2_pad_joint" type="fixed"><parent link="f2_link3"/>'
        '<child link="f2_pad"/><origin xyz="0 0 0.005"/></joint></robot>'))
    path.write_text(text)
    hand = nicag.load_hand(path)
    assert hand.spec.fingertip_links == ("f1_tip", "f2_tip")
    assert hand.link_fingers["f1_sensor"] == "f1_j1" and hand.link_fingers["f2_pad"] == "f2_j1"  # with their fingers


def test_hands_show_prints_what_was_understood(four):
    shown = subprocess.run([sys.executable, "-m", "nicag.cli.main", "hands", "show", str(four.spec.urdf)],
                           capture_output=True, text=True)
    assert shown.returncode == 0, shown.stderr
    out = shown.stdout
    assert "fingers: 4 (override: HandSpec fingertip_links)" in out
    assert "  thumb_j0        fingertip thumb_tip       joints thumb_j0, thumb_j1, thumb_j2, thumb_j3" in out
    assert "palm frame: base_link" in out and "palm links: base_link, palm_link, palm_center, grasp_site" in out
    approach = expected_approach(FOUR, 0.7)
    assert f"approach: ({' '.join(f'{v + 0.0:.3f}' for v in np.round(approach, 3))}) from the palm" in out
    assert "override: metadata palm_normal" in out
    assert "open aperture: 7.4 cm, the largest sphere between thumb_tip and index_tip, middle_tip, ring_tip" in out
    assert "metadata opposing_finger" in out


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["meshes", "mimic"])
def test_optimization_finds_grasps_of_a_6cm_cylinder(tmp_path, shape):
    # a small budget (64 poses); both grasps kept passed the success test, with two fingers or more on it
    from nicag.data.optimize import GraspOptimizer
    from nicag.objects import as_object

    path = (hand_urdf(tmp_path, "mesh_hand", THREE, kind="stl") if shape == "meshes"
            else hand_urdf(tmp_path, "mimic_gripper", GRIPPER))
    cylinder = as_object(trimesh.creation.cylinder(radius=0.03, height=0.1, sections=32), name="test/cylinder")
    optimizer = GraspOptimizer(nicag.load_hand(path), {"batch_size": 16, "steps": 150, "max_attempts": 64,
                                                       "give_up_after": 64})
    result = optimizer.synthesize(cylinder, 2, seed=0, progress=False)
    assert len(result) == 2, result.rejections


def test_a_thin_plate_is_covered_by_few_spheres_inside_it():
    # a 10 x 8 cm palm plate 2 mm thick: spheres of 1 mm radius spaced half a radius would
    # be 160 x 200 of them; the cover keeps at most MAX_SPHERES_PER_SHAPE, inside the
    # plate and spread over all of it
    from nicag.energy.hand_spheres import MAX_SPHERES_PER_SHAPE, _cover
    from nicag.urdf import Geometry

    origin = np.eye(4)
    origin[:3, 3] = (0.01, -0.02, 0.03)
    spheres = _cover(Geometry("box", origin, (0.1, 0.08, 0.002)))
    centres = np.array([c for c, _ in spheres]) - origin[:3, 3]
    radius = {r for _, r in spheres}
    assert 50 <= len(spheres) <= MAX_SPHERES_PER_SHAPE and radius == {0.001}
    assert (np.abs(centres) + 0.001 <= np.array([0.05, 0.04, 0.001]) + 1e-12).all()  # inside the plate
    assert np.allclose(centres.min(0)[:2], (-0.049, -0.039)) and np.allclose(centres.max(0)[:2], (0.049, 0.039))
    # a small box keeps its dense cover: 2 x 2 x 4 cm, radius 1 cm, spaced 5 mm along its length
    assert len(_cover(Geometry("box", np.eye(4), (0.02, 0.02, 0.04)))) == 5


def test_a_hand_of_many_shapes_gets_fewer_spheres_per_shape(four, monkeypatch):
    from nicag.data.hand_frames import hand_frames
    from nicag.energy import hand_spheres as module

    full = module.hand_spheres(four, hand_frames(four))
    shapes = sum(len(four.urdf_info.geometry[link]) for link in four.spec.geometry_links)
    limit = len(full.sphere_radius) // 2
    monkeypatch.setattr(module, "MAX_SPHERES_PER_HAND", limit)
    fewer = module.hand_spheres(four, hand_frames(four))
    assert len(fewer.sphere_radius) <= max(4, limit // shapes) * shapes < len(full.sphere_radius)
    # every shape keeps a sphere, and the pads do not change
    assert set(fewer.sphere_link) == set(full.sphere_link)
    assert np.array_equal(fewer.pad_point, full.pad_point)


def _slanted_bar(tmp_path):
    """A 6 x 1.2 x 1 cm bar turned 35 degrees about z, as an STL mesh, and a function that
    says, in the bar's own frame, whether points lie inside it (exact, by its half extents)."""
    half = np.array([0.03, 0.006, 0.005])
    turn = trimesh.transformations.rotation_matrix(math.radians(35), (0, 0, 1))
    bar = trimesh.creation.box(extents=2 * half)
    bar.apply_transform(turn)
    path = tmp_path / "slanted_bar.stl"
    bar.export(path)

    def depth_inside(points):  # distance from each point to the nearest face, negative outside
        local = (points - turn[:3, 3]) @ turn[:3, :3]
        return (half - np.abs(local)).min(-1)

    return path, half, depth_inside


def test_a_slanted_mesh_link_is_covered_by_spheres_inside_it(tmp_path):
    # its bounding box in the link frame is 5.6 x 2.7 x 1 cm: a box-grid cover takes spheres
    # of half the box's thinnest extent spread over the whole box, far outside the bar
    from nicag.energy.hand_spheres import _cover
    from nicag.urdf import Geometry

    path, half, depth_inside = _slanted_bar(tmp_path)
    origin = np.eye(4)
    origin[:3, 3] = (0.01, 0.0, 0.02)
    geometry = Geometry("mesh", origin, mesh_path=path)
    inside = _cover(geometry)
    centres = np.array([c for c, _ in inside]) - origin[:3, 3]
    radius = np.array([r for _, r in inside])
    # every sphere lies within the bar: its centre at least its radius from every face
    assert (depth_inside(centres) >= radius - 1e-4).all()
    # and the spheres cover the bar's surface: half its points within 1 mm of a sphere (a
    # fifth of the half-thickness, the cover's tolerance), 90% within 2 mm
    rng = np.random.default_rng(3)
    local = rng.uniform(-half, half, (4000, 3))
    axis = rng.integers(0, 3, 4000)
    local[np.arange(4000), axis] = np.sign(rng.uniform(-1, 1, 4000)) * half[axis]  # onto a face
    turn = trimesh.transformations.rotation_matrix(math.radians(35), (0, 0, 1))[:3, :3]
    surface = local @ turn.T
    gap = (np.linalg.norm(surface[:, None] - centres[None], axis=-1) - radius[None]).min(1)
    assert np.quantile(gap, 0.5) <= 0.001 and np.quantile(gap, 0.9) <= 0.002
    # the box grid, kept as the "box" cover, reaches 5 mm and more beyond the bar
    boxed = _cover(geometry, mesh_cover="box")
    box_centres = np.array([c for c, _ in boxed]) - origin[:3, 3]
    box_radius = np.array([r for _, r in boxed])
    assert (box_radius - depth_inside(box_centres)).max() > 0.005
    # an axis-aligned block fits its box grid: a mesh of it keeps the box's own cover
    block = tmp_path / "block.stl"
    trimesh.creation.box(extents=(0.02, 0.012, 0.01)).export(block)
    as_mesh = _cover(Geometry("mesh", np.eye(4), mesh_path=block))
    as_box = _cover(Geometry("box", np.eye(4), (0.02, 0.012, 0.01)))
    assert len(as_mesh) == len(as_box) and np.allclose([c for c, _ in as_mesh], [c for c, _ in as_box], atol=1e-9)


def test_an_unknown_mesh_cover_is_refused(four):
    from nicag.data.hand_frames import hand_frames
    from nicag.data.optimize import OptimizeConfig
    from nicag.energy.hand_spheres import hand_spheres
    from nicag.errors import InputError

    with pytest.raises(InputError, match="'hull'"):
        hand_spheres(four, hand_frames(four), mesh_cover="hull")
    with pytest.raises(InputError, match="mesh_cover"):
        OptimizeConfig(mesh_cover="hull")
