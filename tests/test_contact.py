"""Penetration depth and volume, distances and contacts, on real FCL and trimesh geometry:
analytic values for simple shapes, independent references for the exact queries, and the
DLR/HIT hand far from, against and inside objects."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import torch
import trimesh

import nicag
from nicag.contact import ClosedSurface, ContactEvaluator, penetration_depth, penetration_volume
from nicag.errors import InputError
from nicag.rotations import random_quaternions

# Offsets that keep faces off the voxel lattice (multiples of the pitch), so no voxel
# centre lies exactly on a face and counts are exact.
OFF = np.array([0.0011, 0.0013, 0.0017])
# The overlap depth is the maximum over fixed surface samples: at most their covering
# radius (about 1.3 mm) below the exact maximum over the surfaces.
COVERING = 0.0013
# The meshed parts (24-side prisms, 320-face spheres) lie within 0.2 mm of the exact ones.
MESHING = 0.0002


def box(extents, centre=(0, 0, 0)):
    mesh = trimesh.creation.box(extents=extents)
    mesh.apply_translation(np.asarray(centre, dtype=float))
    return mesh


def winding_numbers(mesh, points):
    """Generalized winding number (Van Oosterom and Strackee): ~1 inside, ~0 outside."""
    out = []
    for p in points:
        a, b, c = (mesh.triangles[:, k] - p for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        det = np.einsum("ij,ij->i", a, np.cross(b, c))
        dot = lambda u, v: np.einsum("ij,ij->i", u, v)  # noqa: E731
        den = la * lb * lc + dot(a, b) * lc + dot(a, c) * lb + dot(b, c) * la
        out.append(np.sum(2 * np.arctan2(det, den)) / (4 * np.pi))
    return np.array(out)


def random_grasps(hand, n, centre, spread, seed=0):
    rng = np.random.default_rng(seed)
    theta = hand.spec.couple(rng.uniform(hand.spec.lower, hand.spec.upper, (n, hand.spec.dof)))
    q = random_quaternions(n, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    t = np.asarray(centre) + rng.uniform(-spread, spread, (n, 3))
    return nicag.Grasp(torch.tensor(t), q, torch.tensor(theta))


@dataclass
class NamedObject:
    """Stands for nicag.objects.GraspObject: anything with a name and a .mesh."""

    name: str
    mesh: trimesh.Trimesh


# ---- analytic values -------------------------------------------------------------------
@pytest.mark.parametrize("push", [0.005, 0.015, 0.03])
def test_box_into_box_matches_overlap(push):
    target = box((0.1, 0.1, 0.1), OFF)
    hand = box((0.04, 0.04, 0.04), OFF + [0.05 + 0.02 - push, 0, 0])
    assert penetration_depth(hand, target) == pytest.approx(push, rel=1e-9)
    assert penetration_volume(hand, target, pitch=0.005) == pytest.approx(0.04 * 0.04 * push, rel=0.05)
    assert penetration_volume(hand, target, pitch=0.0025) == pytest.approx(0.04 * 0.04 * push, rel=0.05)


def test_sphere_into_box_matches_cap():
    radius, push, pitch = 0.02, 0.01, 0.0015
    # The face the sphere enters lies midway between lattice planes, where each voxel
    # centre stands for the slab of space around it.
    face = 20.5 * pitch
    target = box((0.06, 0.06, 0.06), [face - 0.03, OFF[1], OFF[2]])
    centre = np.array([face + radius - push, OFF[1], OFF[2]])
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    sphere.apply_translation(centre)
    cap = np.pi * push**2 * (3 * radius - push) / 3
    assert penetration_depth(sphere, target) == pytest.approx(push, abs=1e-6)  # the pole is a vertex
    assert penetration_volume(sphere, target, pitch=pitch) == pytest.approx(cap, rel=0.05)
    # exact points on the sphere, its pole among them: the depth is exact
    directions = np.random.default_rng(0).normal(size=(2000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    points = np.vstack([centre + radius * directions, centre - [radius, 0, 0]])
    assert penetration_depth(points, target) == pytest.approx(push, rel=1e-9)


def test_separated_shapes_give_zero():
    target = box((0.1, 0.1, 0.1), OFF)
    hand = box((0.04, 0.04, 0.04), OFF + [0.08, 0, 0])
    assert penetration_depth(hand, target) == 0.0
    assert penetration_volume(hand, target) == 0.0
    touching = box((0.04, 0.04, 0.04), OFF + [0.07, 0, 0])  # shares the face x = 0.05
    assert penetration_depth(touching, target) == 0.0
    assert penetration_volume(touching, target) == 0.0


def test_overlapping_parts_count_once_and_do_not_cancel():
    target = box((0.1, 0.1, 0.1), OFF)
    a = box((0.04, 0.04, 0.04), OFF)
    b = box((0.04, 0.04, 0.04), OFF + [0.02, 0, 0])  # half inside a
    union = 0.06 * 0.04 * 0.04
    for hand in (trimesh.util.concatenate([a, b]), [a, b], {"a": a, "b": b}):
        assert penetration_volume(hand, target, pitch=0.0025) == pytest.approx(union, rel=1e-9)


def test_non_convex_hand_part(ring):
    target = box((0.12, 0.12, 0.08))  # holds the whole ring
    ring = ring.copy()
    ring.apply_translation(OFF)  # off the lattice
    lattice_ring = np.pi * (0.04**2 - 0.02**2) * 0.05 * (40 / (2 * np.pi)) * np.sin(2 * np.pi / 40)
    assert penetration_volume(ring, target, pitch=0.0025) == pytest.approx(lattice_ring, rel=0.05)
    # a vertex's depth in a box is its distance to the nearest face
    depth = (np.array([0.06, 0.06, 0.04]) - np.abs(ring.vertices)).min(axis=1).max()
    assert penetration_depth(np.asarray(ring.vertices), target) == pytest.approx(depth, rel=1e-9)
    # the whole surface: the inner wall at the box's mid-plane is 4 cm from the lids
    assert 0.04 - COVERING <= penetration_depth(ring, target) <= 0.04


def test_trimesh_voxels_are_the_filled_grid():
    target = box((0.1, 0.1, 0.1), OFF)
    hand = box((0.2, 0.2, 0.2), OFF)  # holds the whole object
    filled = len(target.voxelized(0.005).fill().points)
    assert penetration_volume(hand, target, voxels="trimesh") == pytest.approx(filled * 0.005**3)
    assert penetration_volume(hand, target) == pytest.approx(20**3 * 0.005**3)  # lattice points inside


# ---- the exact queries against independent references -----------------------------------
@pytest.fixture(scope="module")
def ring():
    """Non-convex: a thick ring, with a mug-like hole."""
    return trimesh.creation.annulus(r_min=0.02, r_max=0.04, height=0.05, sections=40)


def test_closed_surface_matches_references(ring):
    surface = ClosedSurface(ring, "ring")
    rng = np.random.default_rng(1)
    points = rng.uniform(ring.bounds[0] - 0.01, ring.bounds[1] + 0.01, (600, 3))
    signed = surface.signed_distance(points)
    _, distance, _ = trimesh.proximity.closest_point(ring, points)
    assert np.abs(np.abs(signed) - distance).max() < 1e-5
    inside = winding_numbers(ring, points) > 0.5
    assert np.array_equal(signed < 0, inside)
    assert np.array_equal(surface.contains(points), inside)
    groups = rng.integers(0, 25, len(points))
    expected = np.zeros(25)
    np.maximum.at(expected, groups[signed < 0], -signed[signed < 0])
    assert np.allclose(surface.max_depth(points, groups, 25), expected, rtol=0, atol=1e-12)


def test_surface_samples_cover_every_triangle():
    from scipy.spatial import cKDTree

    from nicag.contact._triangles import lattice_samples

    rng = np.random.default_rng(3)
    triangles = rng.normal(size=(40, 3, 3))
    a, b = triangles[::2, 0], triangles[::2, 1]
    triangles[::2, 2] = a + 0.5 * (b - a) + 0.05 * rng.normal(size=(20, 3))
    samples, owner, covering = lattice_samples(triangles, 0.2, 10**6)
    u = rng.random((40, 500, 2))
    u[u.sum(axis=2) > 1] = 1 - u[u.sum(axis=2) > 1]
    for f, tri in enumerate(triangles):  # obtuse slivers among them
        points = tri[0] + u[f, :, :1] * (tri[1] - tri[0]) + u[f, :, 1:] * (tri[2] - tri[0])
        assert cKDTree(samples[owner == f]).query(points)[0].max() <= covering


def test_inverted_and_duplicated_meshes_are_repaired(ring):
    flipped = ring.copy()
    flipped.invert()
    corners = ring.triangles.reshape(-1, 3)
    soup = trimesh.Trimesh(vertices=corners, faces=np.arange(len(corners)).reshape(-1, 3), process=False)
    points = np.random.default_rng(2).uniform(ring.bounds[0], ring.bounds[1], (300, 3))
    expected = ClosedSurface(ring).signed_distance(points)
    for mesh in (flipped, soup):
        assert np.allclose(ClosedSurface(mesh).signed_distance(points), expected, atol=1e-12)


# ---- the DLR/HIT hand --------------------------------------------------------------------
@pytest.fixture(scope="module")
def cylinder():
    return trimesh.creation.cylinder(radius=0.04, height=0.15)


@pytest.fixture(scope="module")
def evaluator(dlr, cylinder):
    return ContactEvaluator(dlr, cylinder, pitch=0.005)


def test_hand_far_from_object(hand, cylinder):
    evaluator = ContactEvaluator(hand, cylinder)
    grasps = random_grasps(hand, 4, centre=(1.0, 0.5, 0.0), spread=0.05)
    assert np.array_equal(evaluator.penetration_depth(grasps), np.zeros(4))
    assert np.array_equal(evaluator.penetration_volume(grasps), np.zeros(4))
    contacts = evaluator.contacts(grasps)
    assert not contacts.touching.any() and not contacts.penetrating.any()
    assert (contacts.min_distance > 0.5).all()
    assert contacts.touching_links(0) == ()


def test_hand_inside_big_box(hand):
    half = 0.5
    evaluator = ContactEvaluator(hand, box((2 * half,) * 3, OFF), pitch=0.02)
    grasps = random_grasps(hand, 3, centre=OFF, spread=0.02)
    depth = evaluator.penetration_depth(grasps)
    kin = hand.kinematics(dtype=torch.float64)
    points = kin.surface_points(grasps).numpy() - OFF
    expected = (half - np.abs(points)).min(axis=2).max(axis=1)  # distance to the nearest face
    # 1520 random points of the same surface: none deeper than the lattice's maximum by
    # more than its covering radius (here the lattice is the deeper, by up to 3.5 mm)
    assert (depth >= expected - COVERING).all() and (depth < half).all()
    for k in range(len(grasps)):
        vertices = np.vstack([m.vertices for m in hand.link_meshes(grasps[k]).values()]) - OFF
        assert depth[k] >= (half - np.abs(vertices)).min(axis=1).max() - 1e-12  # vertices are samples
    assert (depth > 0.25).all()
    assert (evaluator.penetration_volume(grasps) > 0).all()
    contacts = evaluator.contacts(grasps)
    assert contacts.penetrating.all() and (contacts.distance < 0).all()  # FCL alone sees no triangle


def test_batch_equals_one_by_one(dlr, evaluator, cylinder):
    grasps = random_grasps(dlr, 6, centre=(0.0, -0.02, -0.05), spread=0.04, seed=3)
    depth = evaluator.penetration_depth(grasps)
    volume = evaluator.penetration_volume(grasps)
    distance = evaluator.distance(grasps)
    assert (depth > 0).sum() >= 3 and (volume > 0).sum() >= 3
    kin = dlr.kinematics(dtype=torch.float64)
    for k in range(len(grasps)):
        one = grasps[k]
        assert evaluator.penetration_depth(one) == depth[k]
        assert evaluator.penetration_volume(one) == volume[k]
        assert np.array_equal(evaluator.distance(one), distance[k])
        # the same samples on the posed meshes; only the meshing of the parts differs
        assert penetration_depth(dlr.link_meshes(one), cylinder) == pytest.approx(depth[k], abs=MESHING)
        assert penetration_volume(dlr.mesh(one), cylinder) == pytest.approx(volume[k], abs=1e-15)
        assert penetration_volume(dlr.link_meshes(one), cylinder) == pytest.approx(volume[k], abs=1e-15)
    link_depth = evaluator.link_penetration_depth(grasps)
    assert np.array_equal(link_depth.max(axis=1), depth)
    batched = nicag.Grasp(grasps.t.reshape(2, 3, 3), grasps.q.reshape(2, 3, 4), grasps.theta.reshape(2, 3, -1))
    assert np.array_equal(evaluator.penetration_depth(batched), depth.reshape(2, 3))


def reference_overlap_depth(link_meshes: dict, target, spacing: float = 0.001, seed: int = 0) -> float:
    """The deepest overlap from trimesh alone: dense even samples of each link's surface
    (dropping those inside another part of the same link) inside the object by
    `contains`, measured with `proximity.closest_point`; and dense samples of the object's
    surface inside a part, measured with `proximity.signed_distance` to that part. About
    one sample per `spacing` squared of surface."""

    def samples(mesh):
        count = int(np.ceil(mesh.area / spacing**2))
        return np.vstack([mesh.vertices, trimesh.sample.sample_surface_even(mesh, count, seed=seed)[0]])

    deepest = 0.0
    for mesh in link_meshes.values():
        parts = mesh.split(only_watertight=False)
        for k, part in enumerate(parts):
            points = samples(part)
            for j, other in enumerate(parts):
                if j != k:
                    points = points[trimesh.proximity.signed_distance(other, points) <= 1e-9]
            points = points[target.contains(points)] if len(points) else points
            if len(points):
                deepest = max(deepest, float(trimesh.proximity.closest_point(target, points)[1].max()))
    object_points = samples(target)
    for mesh in link_meshes.values():
        for part in mesh.split(only_watertight=False):
            lo, hi = part.bounds
            near = object_points[((object_points >= lo) & (object_points <= hi)).all(axis=1)]
            if len(near):
                deepest = max(deepest, float(trimesh.proximity.signed_distance(part, near).max()))
    return deepest


def test_hand_against_trimesh_reference(dlr, evaluator, cylinder):
    grasps = random_grasps(dlr, 3, centre=(0.0, -0.03, -0.05), spread=0.03, seed=4)
    depth = evaluator.penetration_depth(grasps)
    volume = evaluator.penetration_volume(grasps)
    centres = cylinder.voxelized(0.005).fill().points
    centres = centres[cylinder.contains(centres)]
    for k in range(len(grasps)):
        # both sample the same surfaces, each at most about its spacing below the truth
        reference = reference_overlap_depth(dlr.link_meshes(grasps[k]), cylinder)
        assert depth[k] == pytest.approx(reference, abs=COVERING + MESHING)
        parts = dlr.mesh(grasps[k]).split(only_watertight=False)
        hit = np.zeros(len(centres), dtype=bool)
        for part in parts:
            hit |= part.contains(centres)
        assert volume[k] == pytest.approx(hit.sum() * 0.005**3, rel=0.05, abs=1e-12)


def test_contacts_distance_and_tolerance(dlr):
    grasp = nicag.Grasp.identity(torch.tensor(dlr.spec.pregrasp))
    poses = dlr.kinematics(dtype=torch.float64).link_poses(grasp.theta)
    palm_box = dlr.urdf_info.geometry["palm"][0]
    # a slab just beyond the palm's -x face, 1 mm away
    face = (poses["palm"].numpy() @ palm_box.origin)[0, 3] - palm_box.size[0] / 2
    slab = box((0.02, 0.3, 0.3), (face - 0.001 - 0.01, 0, 0.05))
    evaluator = ContactEvaluator(dlr, slab, pitch=0.01)
    contacts = evaluator.contacts(grasp)
    palm = evaluator.links.index("palm")
    assert contacts.distance[palm] == pytest.approx(0.001, abs=1e-6)
    assert contacts.touching[palm] and not contacts.penetrating[palm]
    assert "palm" in contacts.touching_links()
    assert not evaluator.contacts(grasp, tolerance=0.0005).touching[palm]
    assert evaluator.penetration_depth(grasp) == 0.0


# ---- bad inputs ------------------------------------------------------------------------
def test_open_object_mesh_is_refused_by_name():
    open_box = box((0.1, 0.1, 0.1))
    open_box.update_faces(np.arange(len(open_box.faces)) != 0)
    hand = box((0.02, 0.02, 0.02))
    with pytest.raises(InputError, match="object mesh is not watertight"):
        penetration_depth(hand, open_box)
    with pytest.raises(InputError, match="object mesh 'cracked cup' is not watertight"):
        penetration_volume(hand, NamedObject("cracked cup", open_box))


def test_objects_with_a_mesh_attribute_are_accepted(dlr, cylinder):
    grasps = random_grasps(dlr, 2, centre=(0.0, -0.02, -0.05), spread=0.02, seed=5)
    named = ContactEvaluator(dlr, NamedObject("can", cylinder))
    plain = ContactEvaluator(dlr, cylinder)
    assert np.array_equal(named.penetration_depth(grasps), plain.penetration_depth(grasps))
    hand = box((0.04, 0.04, 0.04), [0.05, 0, 0])
    assert penetration_depth(hand, NamedObject("can", cylinder)) == penetration_depth(hand, cylinder)


def test_nan_and_bad_arguments_are_refused(dlr, evaluator, cylinder):
    hand = box((0.04, 0.04, 0.04))
    broken = cylinder.copy()
    broken.vertices[0, 0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        penetration_depth(hand, broken)
    bad_hand = hand.copy()
    bad_hand.vertices[0, 1] = np.inf
    with pytest.raises(InputError, match="hand mesh has NaN"):
        penetration_depth(bad_hand, cylinder)
    with pytest.raises(InputError, match="hand mesh has NaN"):
        penetration_volume(bad_hand, cylinder)
    with pytest.raises(InputError, match="NaN"):
        penetration_depth(np.array([[0.0, np.nan, 0.0]]), cylinder)
    with pytest.raises(InputError, match="shape"):
        penetration_depth(np.zeros((4, 2)), cylinder)
    with pytest.raises(InputError, match="trimesh.Trimesh"):
        penetration_depth(hand, "mug.stl")
    with pytest.raises(InputError, match="pitch"):
        penetration_volume(hand, cylinder, pitch=0.0)
    with pytest.raises(InputError, match="voxel method"):
        penetration_volume(hand, cylinder, voxels="surface")
    open_part = box((0.02, 0.02, 0.02))
    open_part.update_faces(np.arange(12) != 3)
    with pytest.raises(InputError, match="hand mesh is not closed"):
        penetration_volume(open_part, cylinder)
    grasps = random_grasps(dlr, 2, centre=(0, 0, 0), spread=0.01)
    grasps.theta[1, 2] = float("nan")  # in place, past the Grasp's own check
    with pytest.raises(InputError, match="NaN"):
        evaluator.penetration_depth(grasps)
    with pytest.raises(InputError, match="NaN"):
        nicag.Grasp(torch.zeros(3), torch.tensor([np.nan, 0, 0, 1.0]), torch.zeros(dlr.spec.dof))
    with pytest.raises(InputError, match="joint angles"):
        evaluator.penetration_volume(nicag.Grasp.identity(torch.zeros(3)))
    with pytest.raises(InputError, match="nicag.Grasp"):
        evaluator.contacts(torch.zeros(dlr.spec.dof))
    with pytest.raises(InputError, match="tolerance"):
        evaluator.contacts(grasps[:1], tolerance=-1.0)


# ---- the deepest overlap of two solids -----------------------------------------------------
def test_palm_box_deep_in_cube_is_found():
    cube = box((0.06, 0.06, 0.06), OFF)
    # the palm's front face 30 mm below the cube's top face; the palm is wider than the cube
    palm = box((0.112, 0.103, 0.055), OFF + [0, 0, 0.0275])
    assert not cube.contains(palm.vertices).any()
    assert penetration_depth(np.asarray(palm.vertices), cube) == 0.0  # the vertex meaning
    assert 0.030 - COVERING <= penetration_depth(palm, cube) <= 0.030 + 1e-9
    assert penetration_depth([palm], cube) == penetration_depth({"palm": palm}, cube)


def test_dlr_palm_deep_in_cube(dlr):
    grasp = nicag.Grasp.identity(torch.tensor(dlr.spec.pregrasp))
    pose = dlr.kinematics(dtype=torch.float64).link_poses(grasp.theta)["palm"].numpy()
    palm_box = dlr.urdf_info.geometry["palm"][0]
    frame = pose @ palm_box.origin
    normal = frame[:3, 0]  # the box's -x face is the palm face (as in the slab test above)
    face = frame[:3, 3] - normal * palm_box.size[0] / 2
    cube = box((0.06, 0.06, 0.06))
    cube = box((0.06, 0.06, 0.06), face - normal * 0.03 + normal * 0.03)  # cube centred on the face
    evaluator = ContactEvaluator(dlr, cube, pitch=0.005)
    depth = float(evaluator.penetration_depth(grasp))
    assert depth == pytest.approx(penetration_depth(dlr.link_meshes(grasp), cube), abs=MESHING)
    assert 0.03 - COVERING <= depth <= 0.03 + 1e-9  # the palm face is 3 cm deep


def test_pierced_plate_has_its_volume():
    plate = box((0.1, 0.1, 0.004), OFF)
    finger = box((0.016, 0.016, 0.06), OFF + [0.0003, 0.0007, 0])
    # the finger's surface is 2 mm deep in the plate; the plate's surface 8 mm in the finger
    sides = trimesh.sample.sample_surface_even(finger, 20000, seed=0)[0]
    assert penetration_depth(sides, plate) == pytest.approx(0.002, abs=2e-4)
    assert 0.008 - COVERING <= penetration_depth(finger, plate) <= 0.008 + 1e-9
    volume = penetration_volume(finger, plate, pitch=0.002)
    assert volume == pytest.approx(0.016 * 0.016 * 0.004, rel=0.15)


def test_overlap_of_fingers_through_plate(dlr):
    grasp = nicag.Grasp.identity(torch.zeros(dlr.spec.dof, dtype=torch.float64))
    points = dlr.kinematics(dtype=torch.float64).link_poses(grasp.theta)
    tip = points["middle_middle"].numpy()[:3, 3]
    plate = box((0.3, 0.3, 0.004), tip + OFF * 0.1)
    evaluator = ContactEvaluator(dlr, plate, pitch=0.005)
    depth, volume = evaluator.overlap(grasp)
    assert depth == evaluator.penetration_depth(grasp) and depth > 0.0015
    assert volume > 1e-7  # cm^3 scale: the fingers' cross-sections times 4 mm
    meshes = dlr.link_meshes(grasp)
    assert depth == pytest.approx(penetration_depth(meshes, plate), abs=MESHING)
    assert volume == pytest.approx(penetration_volume(meshes, plate, pitch=0.002), rel=0.02)
    far = nicag.Grasp(torch.tensor([1.0, 0, 0], dtype=torch.float64), grasp.q, grasp.theta)
    assert evaluator.overlap(far) == (0.0, 0.0)


def test_clear_parts_give_zero():
    cube = box((0.06, 0.06, 0.06), OFF)
    parts = [box((0.02, 0.02, 0.02), OFF + [0.05, 0, 0]), box((0.02, 0.02, 0.02), OFF + [0, 0.06, 0])]
    assert penetration_depth(parts, cube) == 0.0
    assert penetration_volume(parts, cube, pitch=0.002) == 0.0


def test_exact_primitives_match_fine_meshes():
    from nicag.contact._solids import Primitive
    from nicag.contact.surface import ClosedSurface

    rng = np.random.default_rng(6)
    origin = trimesh.transformations.random_rotation_matrix(rng.random(3))
    origin[:3, 3] = [0.01, -0.02, 0.005]
    shapes = {
        "box": ((0.03, 0.02, 0.05), trimesh.creation.box(extents=(0.03, 0.02, 0.05))),
        "cylinder": ((0.01, 0.04), trimesh.creation.cylinder(radius=0.01, height=0.04, sections=720)),
        "sphere": ((0.012,), trimesh.creation.icosphere(subdivisions=6, radius=0.012)),
    }
    for kind, (size, mesh) in shapes.items():
        mesh = mesh.copy()
        mesh.apply_transform(origin)
        part = Primitive(kind, size, origin)
        points = origin[:3, 3] + rng.uniform(-0.04, 0.04, (800, 3))
        fine = -ClosedSurface(mesh, kind).signed_distance(points)
        assert np.abs(part.depth(points) - fine).max() < 2e-6  # the fine mesh's own error
        assert np.array_equal(part.contains(points), fine > 0)
        assert (np.linalg.norm(points - part.centre, axis=1)[part.contains(points)] <= part.radius).all()
