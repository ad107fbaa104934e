"""Optimization synthesis: the energy is finite and differentiable, annealing lowers it, a
seed gives the same grasps, the grasps found on a small cylinder (and those refined from
them) hold under the default success test, bad config values are refused by name, and
`data make` picks it by name."""

from __future__ import annotations

import pytest
import torch
import trimesh

from nicag import plugins
from nicag.data.anneal import Schedule, anneal
from nicag.data.make import make_dataset
from nicag.data.optimize import GraspOptimizer, OptimizeConfig
from nicag.errors import InputError, UnknownPluginError
from nicag.objects import as_object
from nicag.sim import GraspSimulator, SimConfig

FAST = {"batch_size": 16, "steps": 150}


@pytest.fixture(scope="module")
def cylinder():
    mesh = trimesh.creation.cylinder(radius=0.025, height=0.1, sections=32)
    return as_object(mesh, name="test/cylinder")


@pytest.fixture(scope="module")
def optimizer(dlr):
    return GraspOptimizer(dlr, FAST)


@pytest.fixture(scope="module")
def found(optimizer, cylinder):
    return optimizer.synthesize(cylinder, 3, seed=5, progress=False)


def test_energy_is_finite_and_its_gradient_matches_finite_differences(optimizer, cylinder):
    energy = optimizer.energy(cylinder, dtype=torch.float64)
    t, r6, free, contacts = optimizer.initial_poses(cylinder, 4, torch.Generator().manual_seed(0))
    terms = energy.terms(t, r6, free, contacts)
    assert all(bool(torch.isfinite(v).all()) and v.shape == (4,) for v in terms.values())
    t = t.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(energy.terms(t, r6, free, contacts)["dis"].sum(), t)
    h = 1e-6
    for axis in range(3):
        step = torch.zeros_like(t)
        step[:, axis] = h
        plus = energy.terms(t.detach() + step, r6, free, contacts)["dis"]
        minus = energy.terms(t.detach() - step, r6, free, contacts)["dis"]
        assert torch.allclose((plus - minus) / (2 * h), grad[:, axis], atol=1e-4)


def test_annealing_lowers_the_energy(optimizer, cylinder):
    energy = optimizer.energy(cylinder)
    generator = torch.Generator().manual_seed(1)
    t, r6, free, contacts = (x.float() if x.is_floating_point() else x
                             for x in optimizer.initial_poses(cylinder, 16, generator))

    def total(*params):
        return energy.total(energy.terms(*params, contacts))

    before = total(t, r6, free)
    schedule = Schedule(100, (0.004, 0.03, 0.05), 0.05, (1.0, 0.01), 0.3)
    _, after = anneal(total, [t, r6, free], schedule, generator)
    assert after.mean() < 0.5 * before.mean()


def test_a_discrete_choice_annealed_with_the_pose_leaves_a_poor_one():
    # energy (x - a[c])^2 + b[c]: from c = 0 the best is 1.0 at x = 2; c = 1 reaches 0 at x = -1
    a, b = torch.tensor([2.0, -1.0]), torch.tensor([1.0, 0.0])

    def energy(x, c):
        return (x[:, 0] - a[c[:, 0]]) ** 2 + b[c[:, 0]]

    x0, c0 = torch.zeros(8, 1, dtype=torch.float64), torch.zeros(8, 1, dtype=torch.long)
    schedule = Schedule(300, (0.05,), 0.05, (1.0, 0.001), 0.3)
    _, fixed = anneal(lambda x: energy(x, c0), [x0], schedule, torch.Generator().manual_seed(0))
    assert (fixed > 0.99).all()  # its choice fixed, every pose stays in c = 0's basin

    def flip(c, generator):  # a third of the poses offered the other choice at each step
        offered = torch.rand(c.shape, generator=generator, dtype=torch.float64) < 0.3
        return torch.where(offered, 1 - c, c)

    (x,), c, value = anneal(energy, [x0], schedule, torch.Generator().manual_seed(0), choice=c0, propose=flip)
    assert (c == 1).all() and (value < 0.01).all() and torch.allclose(x[:, 0], torch.full((8,), -1.0, dtype=x.dtype), atol=0.1)


def test_contact_switching_keeps_the_opposing_pad_and_never_pulls_one_pad_twice(dlr):
    optimizer = GraspOptimizer(dlr, {**FAST, "switch_contacts": 1.0})
    generator = torch.Generator().manual_seed(3)
    contacts = optimizer.contact_picks(64, generator)
    changed = torch.zeros(64, dtype=torch.bool)
    for _ in range(50):
        fresh = optimizer._switch(contacts, generator)
        assert torch.equal(fresh[:, 0], contacts[:, 0])  # the thumb's last pad stays
        assert ((fresh != contacts).sum(-1) <= 1).all()  # one pad at a time
        assert all(len(set(row.tolist())) == len(row) for row in fresh)
        assert set(fresh[:, 1:].flatten().tolist()) <= set(optimizer._others.tolist())
        changed |= (fresh != contacts).any(-1)
        contacts = fresh
    assert changed.all()


def test_a_seed_gives_the_same_grasps(optimizer, cylinder, found):
    again = optimizer.synthesize(cylinder, 3, seed=5, progress=False)
    assert len(found) == 3 and torch.equal(found.grasps.as_array(), again.grasps.as_array())
    assert found.attempts == again.attempts and sum(found.rejections.values()) == found.attempts - 3


def test_found_grasps_hold_under_the_default_success_test(dlr, cylinder, found):
    results = GraspSimulator(dlr, cylinder, SimConfig()).evaluate(found.grasps)
    assert all(r.success for r in results), [r.reason for r in results]
    assert (found.metrics["touching_fingers"] >= 2).all()
    assert (found.metrics["penetration_depth"] < OptimizeConfig().max_penetration_depth).all()


def test_local_refinement_starts_near_found_grasps_and_they_hold(dlr, cylinder):
    # fixed pads: with contact switching the first batch of 16 already holds all 6 on this
    # cylinder, and no pose would start from a found one
    optimizer = GraspOptimizer(dlr, FAST | {"local_fraction": 1.0, "switch_contacts": 0.0})
    result = optimizer.synthesize(cylinder, 6, seed=5, progress=False)
    refined = result.metrics["refined"].astype(bool)
    assert len(result) == 6 and refined.any() and not refined.all()  # the first batch has no parent
    assert all(r.success for r in GraspSimulator(dlr, cylinder, SimConfig()).evaluate(result.grasps[refined]))
    # local poses are their parents turned about the object's centre and moved a little: the
    # wrist's distance from the centre changes by millimetres
    t, r6, free, contacts = optimizer.initial_poses(cylinder, 4, torch.Generator().manual_seed(0))
    parents = [(t[k], r6[k], free[k], contacts[k]) for k in range(4)]
    lt, _, lfree, lcontacts = optimizer.local_poses(parents, 32, torch.Generator().manual_seed(1))
    nearest = (lt.norm(dim=-1)[:, None] - t.norm(dim=-1)[None]).abs().min(-1).values
    assert (nearest < 0.02).all() and (lfree - lfree.clamp(free.min(), free.max())).abs().max() < 0.3
    assert all(any(torch.equal(c, p) for p in contacts) for c in lcontacts)


def _posed_tips(hand, t, r6):
    """(B, F, 3) the fingertips of the open hand (its pregrasp) at wrists (t, r6), posed
    by the kinematics: the world frame of the poses."""
    from nicag.rotations import rot6d_to_matrix

    tips = hand.kinematics(dtype=torch.float64).fingertips(torch.tensor(hand.spec.pregrasp))  # (F, 3)
    return torch.einsum("bij,fj->bfi", rot6d_to_matrix(r6), tips) + t[:, None]


def test_orientations_turn_the_open_hand_across_a_slabs_thin_side(dlr):
    # a 3 x 20 x 20 cm slab: its width along a unit axis a is 3|a_x| + 20|a_y| + 20|a_z| cm,
    # below the hand's 8.1 cm aperture only for axes near x, which few uniform draws give
    slab = as_object(trimesh.creation.box((0.03, 0.2, 0.2)), name="test/slab")
    widths = {}
    for draws in (1, 16):
        optimizer = GraspOptimizer(dlr, FAST | {"direction_draws": draws})
        t, r6, _, _ = optimizer.initial_poses(slab, 256, torch.Generator().manual_seed(0))
        tips = _posed_tips(dlr, t, r6)
        thumb, others = tips[:, 0], tips[:, 1:].mean(1)  # the thumb is the first finger
        axes = (others - thumb) / (others - thumb).norm(dim=-1, keepdim=True)
        widths[draws] = axes.abs() @ torch.tensor([0.03, 0.2, 0.2], dtype=axes.dtype)
    aperture = GraspOptimizer(dlr, FAST).aperture.diameter
    assert 0.07 < aperture < 0.09
    fits_uniform, fits_chosen = ((widths[d] <= aperture).double().mean() for d in (1, 16))
    assert fits_uniform < 0.1 and fits_chosen > 0.3 and fits_chosen > 4 * fits_uniform
    assert widths[16].mean() < 0.6 * widths[1].mean()


def test_centred_poses_put_the_object_between_thumb_and_fingers(dlr):
    box = as_object(trimesh.creation.box((0.06, 0.09, 0.12)), name="test/box")
    optimizer = GraspOptimizer(dlr, FAST | {"centred_share": 1.0, "aim_spread": 0.0, "standoff": (0.0, 0.0)})
    t, r6, _, _ = optimizer.initial_poses(box, 8, torch.Generator().manual_seed(3))
    tips = _posed_tips(dlr, t, r6)
    thumb, others = tips[:, 0], tips[:, 1:].mean(1)
    # the box's centre (the origin) lies on the segment from the thumb's tip to the other
    # fingertips' centroid, at least 3 cm (the box's half width) from either end
    u = others - thumb
    along = (-thumb * u).sum(-1) / u.square().sum(-1)
    off_line = (-thumb - along[:, None] * u).norm(dim=-1)
    assert (off_line < 1e-6).all()
    assert ((along * u.norm(dim=-1)) > 0.03).all() and (((1 - along) * u.norm(dim=-1)) > 0.03).all()


def test_the_reach_is_judged_after_refinement_once_a_grasp_is_found(dlr, cylinder):
    # 60 grasps out of 64 poses are out of reach after the first 16 at any acceptance a
    # fresh batch gives; once one grasp is found, the search still runs a batch that refines
    # it before it gives up
    optimizer = GraspOptimizer(dlr, FAST | {"give_up_after": 16, "max_attempts": 64})
    result = optimizer.synthesize(cylinder, 60, seed=5, progress=False, required=60)
    assert len(result) >= 1 and result.stopped == "out of reach"
    assert result.attempts > 16 and result.metrics["refined"].astype(bool).any()
    # an object no grasp of the hand can hold stops as soon as before, after one batch
    wide = as_object(trimesh.creation.box((0.3, 0.3, 0.3)), name="test/wide_box")
    nothing = optimizer.synthesize(wide, 60, seed=5, progress=False, required=60)
    assert len(nothing) == 0 and nothing.attempts == 16 and nothing.stopped == "out of reach"


@pytest.mark.parametrize("changes, field", [
    ({"batch_size": 0}, "batch_size"), ({"steps": 1.5}, "steps"), ({"w_pen": -1.0}, "w_pen"),
    ({"field_pitch": 0.0}, "field_pitch"), ({"standoff": (0.02, 0.0)}, "standoff"),
    ({"temperature": (0.1, 1.0)}, "temperature"), ({"preshape": (0.0, 2.0)}, "preshape"),
    ({"sim": {"no_such_field": 1}}, "SimConfig"), ({"local_fraction": 1.5}, "local_fraction"),
    ({"local_step": 0.0}, "local_step"), ({"perturb_rotation": -0.1}, "perturb_rotation"),
    ({"direction_draws": 0}, "direction_draws"), ({"centred_share": 1.5}, "centred_share"),
    ({"switch_contacts": 1.5}, "switch_contacts"), ({"switch_contacts": -0.1}, "switch_contacts"),
])
def test_bad_config_values_are_refused_by_name(changes, field):
    with pytest.raises(InputError, match=field):
        OptimizeConfig(**changes)


def test_config_round_trips_and_too_many_contacts_are_refused(dlr):
    config = OptimizeConfig(standoff=[0.0, 0.01], sim={"friction": 1.2})
    assert OptimizeConfig.from_dict(config.to_dict()) == config
    with pytest.raises(InputError, match="contacts"):
        GraspOptimizer(dlr, {"contacts": 50})


def test_data_make_picks_the_synthesizer_by_name(dlr, cylinder, tmp_path):
    assert {"optimize", "sample_and_close"} <= set(plugins.names(plugins.SYNTHESIZERS))
    with pytest.raises(UnknownPluginError, match="available: .*optimize"):
        make_dataset(tmp_path / "bad", dlr, [cylinder], synthesizer="no_such_synthesizer", progress=False)
    dataset = make_dataset(tmp_path / "d", dlr, [cylinder], objects_limit=1, grasps=2, min_grasps=1, workers=1,
                           progress=False, synthesizer="optimize", synthesis=FAST)
    recipe = dataset.manifest["recipe"]
    assert recipe["synthesizer"] == "optimize" and recipe["synthesis"]["batch_size"] == 16
    assert dataset.summary()["grasps"] == 2
