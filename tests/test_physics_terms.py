"""The grasp model's training terms beyond reconstruction (nicag.model.physics), each on a
case built by hand: a hand clear of an object and a palm inside a cube, fingertips on a
surface and 2 cm off it, prior draws reaching the decoder, the mean-grasp detector."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import trimesh

import nicag
from model_helpers import TINY, mean_grasp_model, random_grasps
from nicag.data.experience import object_field
from nicag.data.samples import SampleSet
from nicag.energy import terms
from nicag.energy.object_field import FieldStack
from nicag.model import GraspCVAE
from nicag.model.physics import TERMS, PhysicsWeights, grasp_terms, hand_body, physics_losses


@pytest.fixture(scope="module")
def dlr():
    return nicag.load_hand("dlr_hit2")


def _cube(side=0.04):
    return trimesh.creation.box(extents=(side, side, side))


def test_a_field_gives_the_depth_of_points_in_a_box():
    """A 6 cm cube: the centre 3 cm deep, a point 1 cm inside a face 1 cm deep, a point
    2 cm out of a face 2 cm out (worked by hand), within the grid's pitch."""
    field = FieldStack.from_mesh(_cube(0.06), resolution=40)
    points = torch.tensor([[[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.0, 0.05], [0.0, -0.05, 0.0]]])
    got = field.distance(points)[0]
    want = torch.tensor([-0.03, -0.01, 0.02, 0.02])
    assert torch.allclose(got, want, atol=0.0032), got  # one grid pitch: the centre is a kink of the field
    # turned by 90 degrees about z, the point (0.05, 0, 0) of the turned cube is (0, -0.05, 0) of the original
    turn = torch.tensor([[[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]])
    turned = field.rotated(turn)
    assert torch.allclose(turned.distance(torch.tensor([[[0.05, 0.0, 0.0]]])), torch.tensor([[0.02]]), atol=0.0015)


def _palm_centre(hand):
    """The mean of the palm's sphere centres in the hand base frame, at the pregrasp."""
    body = hand_body(hand)
    kin = hand.kinematics(dtype=torch.float64)
    poses = kin.link_poses_tensor(torch.tensor(hand.spec.pregrasp)[None])
    centres = body.sphere_centres(poses)[0]
    return centres[body.sphere_finger < 0].mean(0)


def _pose(hand, t):
    """The pregrasp with the wrist at t (identity orientation), as a (1,) Grasp."""
    theta = torch.tensor(hand.spec.pregrasp, dtype=torch.float64)[None]
    return nicag.Grasp(torch.as_tensor(t, dtype=torch.float64)[None], torch.tensor([[1.0, 0, 0, 0]], dtype=torch.float64),
                       theta)


_SCENES: dict = {}


def _scene(mesh):
    """(cloud (1, N, 3), field) of a mesh, float64, made once per mesh."""
    key = id(mesh)
    if key not in _SCENES:
        cloud = torch.tensor(trimesh.sample.sample_surface_even(mesh, 800, seed=0)[0], dtype=torch.float64)[None]
        _SCENES[key] = (mesh, cloud, FieldStack.from_mesh(mesh, resolution=40, dtype=torch.float64))
    return _SCENES[key][1:]


CUBE = _cube()


def _terms(hand, grasp, mesh, which=TERMS):
    body = hand_body(hand)
    kin = hand.kinematics(dtype=torch.float64)
    cloud, field = _scene(mesh)
    spec = hand.spec
    free = [spec.index(j) for j in spec.free_joints]
    lower, upper = torch.tensor(spec.lower[free]), torch.tensor(spec.upper[free])
    return grasp_terms(kin, body, grasp, grasp.theta[:, free], lower, upper, cloud, torch.zeros(len(grasp), dtype=torch.long),
                       field, which)


def test_penetration_is_zero_for_a_hand_clear_of_the_object_and_positive_with_the_palm_in_a_cube(dlr):
    palm = _palm_centre(dlr)
    clear = _terms(dlr, _pose(dlr, torch.tensor([0.0, 0.0, 0.5])), CUBE)
    assert float(clear["hand_in_object"]) == 0.0 and float(clear["object_in_hand"]) == 0.0
    inside = _terms(dlr, _pose(dlr, -palm), CUBE)  # the palm's centre at the cube's
    assert float(inside["hand_in_object"]) > 0.01 and float(inside["object_in_hand"]) > 0.0


def test_the_penetration_gradient_moves_the_palm_out_of_the_cube(dlr):
    """With the palm's centre at the cube's, up to 20 steps of 5 mm down the term's gradient in the
    wrist position take the hand out of the cube: the term falls to a tenth of its start."""
    t = -_palm_centre(dlr)
    start = None
    for _ in range(20):
        t = t.detach().requires_grad_(True)
        value = _terms(dlr, _pose(dlr, t), CUBE, which=("hand_in_object",))["hand_in_object"].sum()
        start = float(value.detach()) if start is None else start
        if float(value) == 0.0:
            break
        (grad,) = torch.autograd.grad(value, t)
        t = t - 0.005 * grad / grad.norm()
    assert start > 0.01
    assert float(value.detach()) < 0.1 * start, (start, float(value))


def test_finger_contact_sums_each_fingers_nearest_pad():
    """Two fingers, two pads each, a cloud on the plane z = 0: finger 0's pads at heights
    0 and 0.03, finger 1's at 0.02 and 0.05: 0 + 0.02 (worked by hand)."""
    xs, ys = np.meshgrid(np.linspace(-0.1, 0.1, 81), np.linspace(-0.1, 0.1, 81))
    cloud = torch.tensor(np.c_[xs.ravel(), ys.ravel(), np.zeros(xs.size)])[None]
    pads = torch.tensor([[[0.0, 0.0, 0.0], [0.01, 0.0, 0.03], [0.05, 0.0, 0.02], [0.05, 0.05, 0.05]]], dtype=torch.float64)
    distance = terms.cloud_distance(pads, cloud)
    assert torch.allclose(distance, torch.tensor([[0.0, 0.03, 0.02, 0.05]], dtype=torch.float64), atol=1e-9)
    assert math.isclose(float(terms.finger_contact(distance, torch.tensor([0, 0, 1, 1]), 2)[0]), 0.02, abs_tol=1e-9)


def test_points_inside_spheres_by_hand_with_its_gradient():
    """Spheres of radius 0.02 at the origin and 0.01 at (0.03, 0, 0); points at (0.005, 0, 0)
    (in the first, 0.015 deep), (0.028, 0, 0) (outside the first, 0.008 deep in the second)
    and (0.1, 0, 0) (in none): 0.015 + 0.008 = 0.023. The gradient of the sum with respect
    to a point is minus the unit vector from the centre of the sphere that holds it:
    (-1, 0, 0) for the first point, (+1, 0, 0) for the second."""
    points = torch.tensor([[[0.005, 0.0, 0.0], [0.028, 0.0, 0.0], [0.1, 0.0, 0.0]]], dtype=torch.float64,
                          requires_grad=True)
    centres = torch.tensor([[[0.0, 0.0, 0.0], [0.03, 0.0, 0.0]]], dtype=torch.float64, requires_grad=True)
    radius = torch.tensor([0.02, 0.01], dtype=torch.float64)
    value = terms.points_inside_spheres(points, centres, radius)
    assert math.isclose(float(value.detach()[0]), 0.023, abs_tol=1e-12)
    value.sum().backward()
    assert torch.allclose(points.grad[0], torch.tensor([[-1.0, 0, 0], [1.0, 0, 0], [0, 0, 0]], dtype=torch.float64))
    # the spheres feel the opposite pull: the first from point 0, the second from point 1
    assert torch.allclose(centres.grad[0], torch.tensor([[1.0, 0, 0], [-1.0, 0, 0]], dtype=torch.float64))
    with torch.no_grad():
        assert math.isclose(float(terms.points_inside_spheres(points, centres, radius)[0]), 0.023, abs_tol=1e-12)


def test_the_point_terms_match_every_distance_in_the_graph_in_value_and_gradient():
    """The object-in-hand and contact terms keep only the pairs that count in their graph;
    the same terms written over every distance (torch.cdist) give the same values and
    gradients in float64, on random clouds, spheres and pads, cloud picked per pose."""
    gen = torch.Generator().manual_seed(3)
    clouds = (0.05 * torch.randn(3, 200, 3, generator=gen, dtype=torch.float64)).requires_grad_(True)
    centres = (0.04 * torch.randn(6, 15, 3, generator=gen, dtype=torch.float64)).requires_grad_(True)
    radius = 0.03 * torch.rand(15, generator=gen, dtype=torch.float64)
    pads = (0.05 * torch.randn(6, 12, 3, generator=gen, dtype=torch.float64)).requires_grad_(True)
    index = torch.tensor([0, 1, 2, 2, 1, 0])
    picked = clouds.index_select(0, index)
    dense_inside = torch.relu((radius - torch.cdist(picked, centres)).amax(-1)).sum(-1)
    dense_near = torch.cdist(pads, picked).amin(-1)
    sparse_inside = terms.points_inside_spheres(clouds, centres, radius, index)
    sparse_near = terms.cloud_distance(pads, clouds, index)
    assert float(dense_inside.min()) > 0  # every pose has points inside its spheres
    for sparse, dense in ((sparse_inside, dense_inside), (sparse_near, dense_near)):
        assert torch.allclose(sparse, dense, atol=1e-15)
        outer = (dense.detach() * 7 + 1)  # a loss that weighs poses unequally
        want = torch.autograd.grad((dense * outer).sum(), (clouds, centres, pads), allow_unused=True,
                                   retain_graph=True)
        got = torch.autograd.grad((sparse * outer).sum(), (clouds, centres, pads), allow_unused=True,
                                  retain_graph=True)
        for a, b in zip(got, want):
            assert (a is None) == (b is None)
            if a is not None:
                assert torch.allclose(a, b, atol=1e-12)


def test_the_contact_term_is_lower_with_fingertips_on_the_surface_than_2_cm_off_it(dlr):
    """An object made of small balls at the hand's pads: touching them, then the same
    object 2 cm further along the approach axis."""
    body = hand_body(dlr)
    kin = dlr.kinematics(dtype=torch.float64)
    pose = _pose(dlr, torch.zeros(3))
    pads = body.pads(kin.link_poses_tensor(pose.theta, wrist=pose))[0].numpy()
    approach = np.asarray(dlr.approach, dtype=np.float64)

    def contact(offset):
        balls = [trimesh.creation.icosphere(subdivisions=2, radius=0.004).apply_translation(p + offset) for p in pads]
        mesh = trimesh.util.concatenate(balls)
        return float(_terms(dlr, pose, mesh, which=("contact",))["contact"][0])

    touching, off = contact(np.zeros(3)), contact(0.02 * approach)
    fingers = len(set(body.pad_finger.tolist()))
    assert touching < 0.005 * fingers  # each pad is within a ball's radius of its ball's surface
    assert off > touching + 0.01 * fingers


def test_prior_draws_reach_the_decoders_gradient_not_the_grasp_encoders(dlr):
    torch.manual_seed(0)
    model = GraspCVAE(dlr, TINY)
    cloud = torch.tensor(trimesh.sample.sample_surface_even(_cube(0.06), 300, seed=0)[0], dtype=torch.float32)
    grasps = random_grasps(dlr, 6)
    _, prior = model.reconstruct_and_draw(cloud[None], grasps, torch.zeros(6, dtype=torch.long), draws=2)
    assert prior is not None and prior.batch_shape == (12,)
    kin = dlr.kinematics(dtype=torch.float32)
    body = hand_body(dlr)
    free = prior.theta.index_select(-1, model.free_index)
    values = grasp_terms(kin, body, prior, free, model.lower[model.free_index], model.upper[model.free_index],
                         cloud[None], torch.zeros(12, dtype=torch.long), None, ("object_in_hand", "contact"))
    sum(v.mean() for v in values.values()).backward()
    assert model.decoder[-1].weight.grad.abs().sum() > 0
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in model.grasp_encoder.parameters())


def test_the_training_terms_are_named_weighted_and_turn_off_at_zero(dlr):
    torch.manual_seed(0)
    model = GraspCVAE(dlr, TINY)
    mesh = _cube(0.06)
    cloud = torch.tensor(trimesh.sample.sample_surface_even(mesh, 300, seed=0)[0], dtype=torch.float32)
    batch = SampleSet(cloud[None], torch.zeros(8, dtype=torch.long), random_grasps(dlr, 8),
                      object_field(mesh.vertices, mesh.faces))
    kin = dlr.kinematics(dtype=torch.float32)
    torch.manual_seed(1)
    full = physics_losses(model, kin, batch, PhysicsWeights(contact=1.0))
    assert set(full) == set(TERMS)
    torch.manual_seed(1)
    doubled = physics_losses(model, kin, batch, PhysicsWeights(contact=2.0))
    assert math.isclose(float(doubled["contact"]), 2 * float(full["contact"]), rel_tol=1e-5)
    off = physics_losses(model, kin, batch, PhysicsWeights(contact=0.0, self_penetration=0.0))
    assert "contact" not in off and "self_penetration" not in off
    with pytest.raises(nicag.errors.InputError, match="contact"):
        PhysicsWeights(contact=-1.0)


def test_the_terms_work_on_every_registered_hand(hand):
    torch.manual_seed(0)
    model = GraspCVAE(hand, TINY)
    mesh = trimesh.creation.cylinder(radius=0.03, height=0.1)
    cloud = torch.tensor(trimesh.sample.sample_surface_even(mesh, 300, seed=0)[0], dtype=torch.float32)
    batch = SampleSet(cloud[None], torch.zeros(4, dtype=torch.long), random_grasps(hand, 4),
                      object_field(mesh.vertices, mesh.faces))
    losses = physics_losses(model, hand.kinematics(dtype=torch.float32), batch, PhysicsWeights())
    assert set(losses) == set(TERMS)
    assert all(torch.isfinite(v) for v in losses.values())
    sum(losses.values()).backward()
    assert model.decoder[-1].weight.grad.abs().sum() > 0


def _one_object_samples(hand, n=12):
    mesh = trimesh.creation.cylinder(radius=0.03, height=0.1)
    cloud = torch.tensor(trimesh.sample.sample_surface_even(mesh, 300, seed=0)[0], dtype=torch.float32)
    return SampleSet(cloud[None], torch.zeros(n, dtype=torch.long), random_grasps(hand, n))


def test_the_mean_grasp_detector_flags_a_model_at_the_mean_grasp_and_not_one_that_learned(dlr):
    from nicag.losses import mean_grasp_loss
    from nicag.model.physics import OFF
    from nicag.train import TrainConfig, at_mean_grasp, evaluate_loss, stalled, train_model

    samples = _one_object_samples(dlr)
    kin = dlr.kinematics(dtype=torch.float32)
    baseline = float(mean_grasp_loss(kin, samples).mean())
    at_mean = mean_grasp_model(dlr, samples)
    terms = evaluate_loss(at_mean, kin, samples)
    recon = float((terms.total - terms.kl).mean())
    assert math.isclose(recon, baseline, rel_tol=1e-3)  # the mean grasp's own loss: exactly the baseline
    assert at_mean_grasp({"val_total": recon + 1.0, "val_kl": 1.0, "val_baseline": baseline})

    torch.manual_seed(0)
    learner = GraspCVAE(dlr, TINY)
    history = train_model(learner, samples, samples, TrainConfig(epochs=150, batch_size=12, physics=OFF, seed=0),
                          progress=False)
    assert history[0]["at_mean_grasp"] or history[0]["val_total"] > 0.8 * baseline
    assert not stalled(history), [round(r["val_total"] / baseline, 2) for r in history[::10]]
    assert not history[-1]["at_mean_grasp"]
    assert all(r["val_baseline"] == pytest.approx(baseline, rel=1e-5) for r in history)


def test_one_point_encoder_pass_per_step_gives_the_gradients_of_two(dlr):
    """The reconstruction loss and the training terms over the same clouds: encoding the
    clouds once (sharing_point_features) gives the gradients of encoding them twice."""
    from nicag.losses import model_loss

    samples = _one_object_samples(dlr, 6)
    kin = dlr.kinematics(dtype=torch.float32)
    grads = []
    for shared in (False, True):
        torch.manual_seed(0)
        model = GraspCVAE(dlr, TINY)
        torch.manual_seed(1)
        block = model.sharing_point_features() if shared else torch.enable_grad()
        with block:
            loss = model_loss(model, kin, samples.points, samples.grasps, samples.object_index).total.mean()
            terms = physics_losses(model, kin, samples, PhysicsWeights(hand_in_object=0.0))
        (loss + sum(terms.values())).backward()
        grads.append([p.grad.clone() for p in model.point_encoder.parameters()])
    assert all(torch.allclose(a, b, rtol=1e-4, atol=1e-6) for a, b in zip(*grads))


def test_the_hand_body_is_made_once_per_description_and_anew_for_other_fingertips(dlr):
    import dataclasses

    from nicag.hand import Hand

    same = Hand(dlr.spec)  # another Hand of the same spec: the cached body
    fewer = Hand(dataclasses.replace(dlr.spec, fingertip_links=dlr.spec.fingertip_links[:3]))
    assert hand_body(same) is hand_body(dlr)
    # DLR/HIT Hand II: two pads a finger, so five fingers give 10 and three give 6
    assert len(hand_body(dlr).pad_point) == 10 and len(hand_body(fewer).pad_point) == 6
