"""The grasp model and its loss, on small real fixtures."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

import nicag
from nicag._fields import replace_checked
from nicag.errors import CheckpointError, InputError
from nicag.losses import LossWeights, grasp_loss, learnability, model_loss
from nicag.model import GraspCVAE, load_checkpoint, make_model_config, save_checkpoint
from nicag.sealed import load_sealed
from nicag.rotations import axis_angle_to_matrix, matrix_to_quat, quat_to_matrix
from nicag.data.samples import SampleSet
from nicag.train import TrainConfig, evaluate_loss, train_model
from model_helpers import TINY, cloud, random_grasps


def test_loss_is_zero_for_a_perfect_reconstruction_and_grows_with_each_error(dlr):
    kin = dlr.kinematics(dtype=torch.float64)
    target = random_grasps(dlr, 8, dtype=torch.float64)
    exact = grasp_loss(kin, target, target)
    assert float(exact.total.abs().max()) < 1e-12
    moved_t = nicag.Grasp(target.t + 0.01, target.q, target.theta)
    turn = matrix_to_quat(axis_angle_to_matrix(torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64), torch.tensor(0.2, dtype=torch.float64)) @ nicag.rotations.quat_to_matrix(target.q))
    turned = nicag.Grasp(target.t, turn, target.theta)
    bent = nicag.Grasp(target.t, target.q, torch.tensor(dlr.spec.couple(np.clip(target.theta.numpy() + 0.1, dlr.spec.lower, dlr.spec.upper))))
    for wrong, grown in ((moved_t, ("translation", "vertices")), (turned, ("rotation", "vertices")), (bent, ("joints", "vertices"))):
        small = grasp_loss(kin, wrong, target)
        for term in grown:
            assert float(getattr(small, term).min()) > 0, term
        worse = nicag.Grasp(target.t + 2 * (wrong.t - target.t), wrong.q, wrong.theta) if wrong is moved_t else None
        if worse is not None:
            assert (grasp_loss(kin, worse, target).total > small.total).all()
    mu, logvar = torch.zeros(8, 4, dtype=torch.float64), torch.zeros(8, 4, dtype=torch.float64)
    assert float(grasp_loss(kin, target, target, mu, logvar).kl.abs().max()) < 1e-12
    assert (grasp_loss(kin, target, target, mu + 1, logvar).kl > 0).all()
    assert torch.allclose(learnability(exact.total), torch.ones(8, dtype=torch.float64))


def test_loss_is_in_the_papers_units_worked_by_hand(dlr):
    """L in 10 cm and radians (nicag.losses): numbers worked out on paper, not the formula."""
    kin = dlr.kinematics(dtype=torch.float64)
    target = random_grasps(dlr, 4, dtype=torch.float64)
    # a 1 cm wrist shift moves every surface point 1 cm: 30 x (0.1 unit)^2 = 0.3, and the
    # wrist translation term as much; nothing else
    shifted = nicag.Grasp(target.t + torch.tensor([0.01, 0.0, 0.0], dtype=torch.float64), target.q, target.theta)
    terms = grasp_loss(kin, shifted, target)
    assert torch.allclose(terms.vertices, torch.full((4,), 0.3, dtype=torch.float64), rtol=1e-9)
    assert torch.allclose(terms.translation, torch.full((4,), 0.3, dtype=torch.float64), rtol=1e-9)
    assert float(terms.joints.abs().max()) == 0.0 and float(terms.rotation.abs().max()) < 1e-12
    assert torch.allclose(terms.paper, terms.vertices) and torch.allclose(terms.wrist, terms.translation)
    # every one of the 20 joints 0.1 rad off: lambda_theta 0.5 x (20 x 0.1) = 1.0, Eq. 5's L1 norm
    bent = nicag.Grasp(target.t, target.q, target.theta + 0.1)
    assert torch.allclose(grasp_loss(kin, bent, target).joints, torch.ones(4, dtype=torch.float64), rtol=1e-9)
    # posterior N(1, 1) in 4 dimensions against N(0, I): KL 0.5 x 4 = 2 nats, weighted 0.6
    mu, logvar = torch.ones(4, 4, dtype=torch.float64), torch.zeros(4, 4, dtype=torch.float64)
    with_kl = grasp_loss(kin, target, target, mu, logvar)
    assert torch.allclose(with_kl.kl, torch.full((4,), 1.2, dtype=torch.float64))
    assert torch.allclose(with_kl.paper, with_kl.total) and float(with_kl.wrist.abs().max()) < 1e-12


@pytest.mark.parametrize("prior", ["standard", "learned"])
def test_gradients_reach_every_parameter(dlr, prior):
    torch.manual_seed(0)
    model = GraspCVAE(dlr, replace_checked(TINY, prior=prior))
    if model.prior_net is not None:  # its zero-initialised output layer blocks the layers below at the start
        torch.nn.init.normal_(model.prior_net[-1].weight, std=0.01)
    kin = dlr.kinematics(dtype=torch.float32)
    grasps = random_grasps(dlr, 6)
    loss = model_loss(model, kin, torch.stack([cloud(), cloud(seed=1)]), grasps, torch.tensor([0, 1] * 3))
    loss.total.mean().backward()
    missing = [name for name, p in model.named_parameters() if p.grad is None or float(p.grad.abs().sum()) == 0]
    assert not missing
    assert (model.prior_net is not None) == (prior == "learned")


def test_a_learned_prior_starts_standard_and_is_what_kl_and_generation_use(dlr, tmp_path):
    torch.manual_seed(0)
    model = GraspCVAE(dlr, replace_checked(TINY, prior="learned")).eval()
    standard = GraspCVAE(dlr, TINY).eval()
    standard.load_state_dict({k: v for k, v in model.state_dict().items() if not k.startswith("prior_net.")})
    kin = dlr.kinematics(dtype=torch.float32)
    grasps, index = random_grasps(dlr, 4), torch.zeros(4, dtype=torch.long)
    # zero-initialised output layer: p(z | P) = N(0, I), so the KL is the standard one
    kl = model_loss(model, kin, cloud()[None], grasps, index, sample=False).kl
    assert torch.allclose(kl, model_loss(standard, kin, cloud()[None], grasps, index, sample=False).kl)
    with torch.no_grad():  # a prior with a shifted mean and almost no spread
        model.prior_net[-1].bias.copy_(torch.cat([torch.full((TINY.latent,), 2.0), torch.full((TINY.latent,), -12.0)]))
    shifted = model_loss(model, kin, cloud()[None], grasps, index, sample=False).kl
    assert (shifted > kl).all()
    generated = model.generate(cloud(), 5, generator=torch.Generator().manual_seed(0))

    @torch.no_grad()
    def distance_to_decoded(z_value):
        z = torch.full((5, TINY.latent), z_value)
        decoded = model.decode(cloud()[None], z, torch.zeros(5, dtype=torch.long)).grasp
        return float((generated.theta - decoded.theta).abs().max())

    assert distance_to_decoded(2.0) < 0.01 * distance_to_decoded(0.0)  # drawn at the prior's mean, not around 0
    loaded = load_checkpoint(save_checkpoint(model, tmp_path / "learned.pt"))
    assert loaded.config.prior == "learned"
    assert torch.equal(loaded.generate(cloud(), 5, generator=torch.Generator().manual_seed(0)).theta, generated.theta)
    with pytest.raises(InputError, match="ModelConfig.prior must be one of standard, learned, got 'flat'"):
        replace_checked(TINY, prior="flat")


def test_model_overfits_a_tiny_experience(dlr):
    torch.manual_seed(0)
    model = GraspCVAE(dlr, TINY)
    samples = SampleSet(cloud()[None], torch.zeros(16, dtype=torch.long), random_grasps(dlr, 16, seed=1))
    kin = dlr.kinematics(dtype=torch.float32)
    weights = LossWeights(kl=0.01)  # capacity to reconstruct, not the prior's fit
    before = float(evaluate_loss(model, kin, samples, weights).total.mean())
    # random wrist rotations are harder to memorize than real grasps: a larger first step
    history = train_model(model, samples, config=TrainConfig(epochs=250, batch_size=16, lr=5e-3,
                                                             early_stop_patience=250, weights=weights), progress=False)
    after = float(evaluate_loss(model, kin, samples, weights).total.mean())
    assert after < 0.1 * before, (before, after)
    assert len(history) == 250 and history[-1]["train_loss"] < history[0]["train_loss"]


def test_generate_respects_limits_couplings_and_seed(dlr):
    model = GraspCVAE(dlr, TINY).eval()
    grasps = model.generate(cloud(), 20, generator=torch.Generator().manual_seed(3))
    assert grasps.batch_shape == (20,)
    assert dlr.within_limits(grasps.theta.double()).all()
    assert torch.allclose(grasps.theta, dlr.apply_couplings(grasps.theta))
    again = model.generate(cloud(), 20, generator=torch.Generator().manual_seed(3))
    assert torch.equal(grasps.theta, again.theta)
    near = model.generate(cloud(), 20, generator=torch.Generator().manual_seed(3), temperature=0.25)
    assert not torch.equal(near.t, grasps.t) and dlr.within_limits(near.theta.double()).all()
    with pytest.raises(InputError, match="temperature must be positive"):
        model.generate(cloud(), 2, temperature=0.0)
    batch = model.generate(torch.stack([cloud(), cloud(seed=1)]), 5)
    assert batch.batch_shape == (2, 5)
    assert torch.allclose(batch.q.norm(dim=-1), torch.ones(2, 5))


def test_oversampling_keeps_the_draws_of_lowest_grasp_energy_in_order(dlr):
    """The energy, worked out here from the unweighted terms of each of the 12 draws."""
    from nicag.model.physics import GENERATION_WEIGHTS, grasp_terms, hand_body

    torch.manual_seed(0)
    model = GraspCVAE(dlr, TINY).eval()
    every = model.generate(cloud(), 12, generator=torch.Generator().manual_seed(3), oversample=1)
    kept = model.generate(cloud(), 4, generator=torch.Generator().manual_seed(3), oversample=3)  # the same 12 codes
    kin = dlr.kinematics(dtype=torch.float32)
    free = every.theta.index_select(-1, model.free_index)
    terms = grasp_terms(kin, hand_body(dlr), every, free, model.lower[model.free_index], model.upper[model.free_index],
                        cloud()[None], torch.zeros(12, dtype=torch.long))
    energy = sum(getattr(GENERATION_WEIGHTS, name) * value for name, value in terms.items())
    chosen = [int((every.theta - row).abs().sum(-1).argmin()) for row in kept.theta]
    assert chosen == sorted(chosen) and len(set(chosen)) == 4  # distinct draws, in the order drawn
    rest = [k for k in range(12) if k not in chosen]
    assert float(energy[chosen].max()) <= float(energy[rest].min()) + 1e-5
    with pytest.raises(InputError, match="unknown selection"):
        model.generate(cloud(), 2, select="best")


def test_oversampling_by_consistency_keeps_the_most_self_consistent_draws_in_order(dlr):
    torch.manual_seed(0)
    model = GraspCVAE(dlr, TINY).eval()
    every = model.generate(cloud(), 12, generator=torch.Generator().manual_seed(3), oversample=1)
    kept = model.generate(cloud(), 4, generator=torch.Generator().manual_seed(3), oversample=3, select="consistency")
    error = model.reconstruction_error(cloud()[None], every, torch.zeros(12, dtype=torch.long))
    assert error.shape == (12,) and (error >= 0).all()
    chosen = [int((every.theta - row).abs().sum(-1).argmin()) for row in kept.theta]
    assert chosen == sorted(chosen) and len(set(chosen)) == 4  # distinct draws, in the order drawn
    assert torch.allclose(kept.theta, every.theta[chosen]) and torch.allclose(kept.t, every.t[chosen])
    rest = [k for k in range(12) if k not in chosen]
    assert float(error[chosen].max()) <= float(error[rest].min())
    batch = model.generate(torch.stack([cloud(), cloud(seed=1)]), 3, oversample=2)
    assert batch.batch_shape == (2, 3) and dlr.within_limits(batch.theta.double()).all()
    for bad in (0, True, 2.5):
        with pytest.raises(InputError, match="oversample must be a positive integer"):
            model.generate(cloud(), 2, oversample=bad)


def test_output_size_follows_the_hand():
    gripper = nicag.load_hand("test_gripper")
    model = GraspCVAE(gripper, TINY)
    assert model.generate(cloud(), 3).theta.shape == (3, 6)
    assert len(model.free_index) == 5


@pytest.mark.parametrize("reference", ["grasp_centre", "wrist"])
def test_grasp_encoding_round_trips_for_each_translation_reference(dlr, reference):
    model = GraspCVAE(dlr, replace_checked(TINY, translation_reference=reference))
    grasps = random_grasps(dlr, 8, seed=3)
    vector = model.grasp_vector(grasps)
    # the free joints are squashed by a sigmoid: invert it for the decoder's raw output
    raw = torch.cat([vector[:, :9], torch.logit((vector[:, 9:] + 1) / 2, eps=1e-6)], dim=-1)
    decoded, rotation = model._decode_vector(raw)
    assert torch.allclose(decoded.t, grasps.t, atol=1e-5)
    assert torch.allclose(rotation, quat_to_matrix(grasps.q), atol=1e-5)
    centre = vector[:, :3] * TINY.translation_scale
    if reference == "wrist":
        assert torch.allclose(centre, grasps.t, atol=1e-6)
    else:  # the grasp centre lies in front of the palm, not at the wrist
        assert ((centre - grasps.t).norm(dim=-1) > 0.05).all()
    with pytest.raises(InputError, match="translation_reference must be one of"):
        make_model_config(translation_reference="elbow")
    with pytest.raises(InputError, match="canonical_heading must be true or false, got 'yes'"):
        make_model_config(canonical_heading="yes")


def test_bad_point_clouds_are_refused(dlr):
    model = GraspCVAE(dlr, TINY)
    bad = cloud().clone()
    bad[3, 1] = float("nan")
    with pytest.raises(InputError, match="point cloud contains NaN"):
        model.generate(bad, 2)
    with pytest.raises(InputError, match=r"shape \(N, 3\)"):
        model.generate(torch.zeros(10, 2), 2)
    with pytest.raises(InputError, match="19 joints"):
        model.encode(cloud()[None], nicag.Grasp(torch.zeros(1, 3), torch.tensor([[1.0, 0, 0, 0]]), torch.zeros(1, 19)))


def test_checkpoint_round_trip_and_refusals(dlr, tmp_path):
    model = GraspCVAE(dlr, TINY).eval()
    path = save_checkpoint(model, tmp_path / "model.pt", extra={"epochs": 3})
    loaded = load_checkpoint(path)
    assert loaded.config == TINY and loaded.checkpoint_extra == {"epochs": 3}
    g = torch.Generator()
    assert torch.equal(model.generate(cloud(), 4, generator=g.manual_seed(1)).t,
                       loaded.generate(cloud(), 4, generator=g.manual_seed(1)).t)
    assert load_checkpoint(tmp_path).config == TINY  # a run folder holding model.pt
    with pytest.raises(CheckpointError, match="trained for hand 'dlr_hit2', not 'test_gripper'"):
        load_checkpoint(path, hand="test_gripper")
    broken = tmp_path / "broken.pt"
    broken.write_bytes(path.read_bytes()[:200])
    with pytest.raises(CheckpointError, match="broken.pt is corrupt"):
        load_checkpoint(broken)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


def test_a_checkpoint_written_before_the_newer_fields_predicts_the_wrist_in_the_object_frame(dlr, tmp_path):
    model = GraspCVAE(dlr, replace_checked(TINY, translation_reference="wrist", canonical_heading=False)).eval()
    path = save_checkpoint(model, tmp_path / "old.pt")
    payload = load_sealed(path, "nicag-checkpoint", "checkpoint")
    del payload["config"]["translation_reference"], payload["config"]["canonical_heading"]
    torch.save(payload, path)  # as files were written then: the bare payload, no digest
    config = load_checkpoint(path).config
    assert config.translation_reference == "wrist" and config.canonical_heading is False


def turn_about_z(angle: float) -> torch.Tensor:
    return axis_angle_to_matrix(torch.tensor([0.0, 0.0, 1.0]), torch.tensor(angle))


def lopsided_cloud(n=512, seed=0):
    """A box 12 x 5 x 8 cm with a 3 cm knob on one end: a heading and a preferred side."""
    box = trimesh.creation.box((0.12, 0.05, 0.08))
    knob = trimesh.creation.icosphere(radius=0.03).apply_translation((0.07, 0.0, 0.0))
    points, _ = trimesh.sample.sample_surface(trimesh.util.concatenate([box, knob]), n, seed=seed)
    return torch.tensor(points, dtype=torch.float32)


def test_canonical_heading_follows_the_cloud_when_it_turns():
    from nicag.model.canonical import upright_frames, upright_headings

    def wrapped(angle):
        return abs(float(np.angle(np.exp(1j * angle))))

    points = lopsided_cloud()
    heading = float(upright_headings(points))
    # the long axis is x; the points trail further out on the side away from the knob
    assert wrapped(heading - np.pi) < 0.02  # up to sampling noise
    for angle in (0.4, 2.0, -2.9):
        turned = points @ turn_about_z(angle).T
        assert wrapped(float(upright_headings(turned)) - heading - angle) < 1e-3
        canonical = turned @ upright_frames(turned).transpose(-1, -2)
        assert torch.allclose(canonical, points @ upright_frames(points).T, atol=1e-5)
    mirrored = points * torch.tensor([-1.0, 1.0, 1.0])  # the knob on the other side
    assert wrapped(float(upright_headings(mirrored)) - (np.pi - heading)) < 1e-3


@pytest.mark.parametrize("canonical", [True, False])
def test_a_turned_object_gets_turned_grasps_only_with_canonical_heading(dlr, canonical):
    model = GraspCVAE(dlr, replace_checked(TINY, canonical_heading=canonical)).eval()
    points, turn = lopsided_cloud(), turn_about_z(1.1)
    g = torch.Generator()
    grasps = model.generate(points, 6, generator=g.manual_seed(2))
    turned = model.generate(points @ turn.T, 6, generator=g.manual_seed(2))
    expected_t = grasps.t @ turn.T
    expected_r = turn @ quat_to_matrix(grasps.q)
    same = torch.allclose(turned.t, expected_t, atol=1e-4) and torch.allclose(quat_to_matrix(turned.q), expected_r, atol=1e-4)
    assert same == canonical
    assert torch.allclose(turned.theta, grasps.theta, atol=1e-4) == canonical
    # the loss of a turned sample is the loss of the sample
    target = random_grasps(dlr, 6, seed=5)
    kin = dlr.kinematics(dtype=torch.float32)
    index = torch.zeros(6, dtype=torch.long)
    moved = nicag.Grasp(target.t @ turn.T, matrix_to_quat(turn @ quat_to_matrix(target.q)), target.theta)
    plain = model_loss(model, kin, points[None], target, index, sample=False).total
    rotated = model_loss(model, kin, (points @ turn.T)[None], moved, index, sample=False).total
    assert torch.allclose(plain, rotated, rtol=1e-3) == canonical


@pytest.mark.parametrize("average", [None, 0.9])
def test_interrupted_training_resumes_to_the_same_model(dlr, tmp_path, average):
    samples = SampleSet(cloud()[None], torch.zeros(24, dtype=torch.long), random_grasps(dlr, 24, seed=4))
    config = TrainConfig(epochs=6, batch_size=8, early_stop_patience=100, weight_average=average)
    torch.manual_seed(5)
    straight = GraspCVAE(dlr, TINY)
    start = {k: v.clone() for k, v in straight.state_dict().items()}
    full = train_model(straight, samples, samples, config, progress=False)

    resumed = GraspCVAE(dlr, TINY)
    resumed.load_state_dict(start)
    state = tmp_path / "state.pt"
    train_model(resumed, samples, samples, replace_checked(config, epochs=3), progress=False,
                resume_path=state)  # "killed" after 3 epochs
    again = GraspCVAE(dlr, TINY)
    again.load_state_dict(start)
    history = train_model(again, samples, samples, config, progress=False, resume_path=state)
    assert [round(r["train_loss"], 6) for r in history] == [round(r["train_loss"], 6) for r in full]
    for key, value in straight.state_dict().items():
        assert torch.allclose(value, again.state_dict()[key], atol=1e-6), key


def test_unknown_config_fields_are_refused_by_name():
    with pytest.raises(InputError, match="unknown ModelConfig field.*widht"):
        make_model_config(widht=3)
    with pytest.raises(InputError, match="unknown model preset 'huge'"):
        make_model_config("huge")


def test_training_augments_batches_but_not_validation(dlr):
    from nicag.data.augment import Augmentation

    samples = SampleSet(cloud()[None], torch.zeros(16, dtype=torch.long), random_grasps(dlr, 16, seed=6))
    turned = TrainConfig(epochs=2, batch_size=8, augmentation=Augmentation(rotate=True, rotation_axis=(0.0, 0.0, 1.0)))
    plain = replace_checked(turned, augmentation=None)
    runs = []
    for config in (turned, plain):
        torch.manual_seed(0)
        model = GraspCVAE(dlr, TINY)
        runs.append((model, train_model(model, samples, samples, config, progress=False)))
    assert runs[0][1][0]["train_loss"] != runs[1][1][0]["train_loss"]  # the batches were turned
    # validation saw the untouched samples: the best epoch's record is the restored model's loss on them
    model, history = runs[0]
    from nicag.train import best_record

    best = best_record(history)["val_total"]
    kin = dlr.kinematics(dtype=torch.float32)
    assert abs(float(evaluate_loss(model, kin, samples).total.mean()) - best) < 1e-3 * best


def test_stalled_reads_the_best_epochs_record_against_its_mean_grasp_baseline():
    from nicag.train import stalled

    def record(val_total, baseline=500.0, monitored=None):
        return {"train_loss": val_total, "val_total": val_total, "val_kl": 0.0, "val_baseline": baseline,
                "monitored": val_total if monitored is None else monitored}

    learned = [record(520.0), record(200.0)]  # the best epoch at 0.4 of the baseline
    stuck = [record(520.0), record(450.0)]  # 0.9 of it
    assert not stalled(learned) and stalled(stuck) and not stalled([])
    # the best epoch is the one training kept (lowest monitored), even where val_total is lower elsewhere
    assert stalled([record(200.0, monitored=900.0), record(450.0, monitored=460.0)])
    # without validation, the training loss against the training set's baseline
    assert stalled([{"train_loss": 480.0, "train_baseline": 500.0}])
    assert not stalled([{"train_loss": 100.0, "train_baseline": 500.0}])


def test_the_point_encoder_pools_the_same_with_and_without_gradients(dlr):
    """Without gradients the max pool takes the faster path (amax); its features are the
    gradient path's, bit for bit."""
    model = GraspCVAE(dlr, TINY)
    clouds = torch.stack([cloud(seed=k) for k in range(3)])
    with torch.no_grad():
        fast = model.point_encoder(clouds)
    tracked = model.point_encoder(clouds)
    assert tracked.requires_grad and not fast.requires_grad
    assert torch.equal(fast, tracked.detach())
    assert torch.equal(fast, model.point_encoder.point_mlp(clouds).max(dim=-2).values.detach())


def test_loop_hooks_without_the_batch_loss_are_named(dlr):
    from nicag.train import LoopHooks, fit

    class OnlyPenalty(LoopHooks):
        def minibatch_losses(self, model, kinematics, batch, weights):
            return {"penalty": sum(p.square().sum() for p in model.parameters())}

    samples = SampleSet(cloud()[None], torch.zeros(8, dtype=torch.long), random_grasps(dlr, 8))
    with pytest.raises(InputError, match="OnlyPenalty.minibatch_losses must give .*'current'.*'penalty'"):
        fit(GraspCVAE(dlr, TINY), samples, None, TrainConfig(epochs=1, batch_size=8), generator=torch.Generator(),
            hooks=OnlyPenalty())
