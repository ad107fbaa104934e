"""Knowledge distillation on strongly learned samples (the paper's Eq. 4-6).

    L_kd = w_kl * KL(q_i(z | P, g) || q_{i-1}(z | P, g))                         (Eq. 4)
         + w_v * mean_k |V_k(M_i(P, g)) - V_k(M_{i-1}(P, g))|^2                     (Eq. 5)
         + w_theta * |theta(M_i(P, g)) - theta(M_{i-1}(P, g))|                       (Eq. 5)

M_{i-1} is a frozen copy of the model taken when experience i-1 ended; both models decode
the mean of their own posterior (no sampling noise in the comparison). V are the hand's
surface points (nicag.losses), so the term compares grasps as the main loss does.

Table 1's lambda_kl 0.1, lambda_v 30 and lambda_theta 0.5 apply as printed
(scale="paper", the default): nicag's loss is in the paper's units (nicag.losses: squared
lengths in 10 cm, joint errors summed over joints), so the distillation terms cost what
the main loss charges for the same quantities. scale="si" applies the same numbers to
SI quantities instead (metres squared), the only other literal reading; there the vertex
term is about 1e-4 of the joint term.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch

from nicag.errors import InputError
from nicag.losses import PAPER_UNITS_PER_METRE, kl_between

SCALES = ("paper", "si")
KD_TERMS = ("kd_kl", "kd_vertices", "kd_joints")


@dataclass(frozen=True)
class DistillationWeights:
    """Per-quantity weights: kl per nat, vertices per m^2 of mean squared distance, joints
    per radian of absolute error summed over the joints (Eq. 5's L1 norm)."""

    kl: float
    vertices: float
    joints: float


def distillation_weights(lambda_kl: float, lambda_v: float, lambda_theta: float,
                         scale: str = "paper") -> DistillationWeights:
    """Table 1's lambdas in the paper's units (default) or on SI quantities (scale="si")."""
    if scale not in SCALES:
        raise InputError(f"unknown loss scale {scale!r}; scales: {', '.join(SCALES)}")
    if min(lambda_kl, lambda_v, lambda_theta) < 0:
        raise InputError("distillation weights must not be negative")
    per_metre = PAPER_UNITS_PER_METRE if scale == "paper" else 1
    return DistillationWeights(lambda_kl, lambda_v * per_metre ** 2, lambda_theta)


def frozen_copy(model):
    """A copy of `model` that is not trained: eval mode, no gradients."""
    previous = copy.deepcopy(model)
    previous.eval()
    for p in previous.parameters():
        p.requires_grad_(False)
    return previous


def distillation_loss(model, previous, kinematics, samples, weights: DistillationWeights) -> dict[str, torch.Tensor]:
    """The three terms of L_kd (scalars, weighted) of `samples` between `model` and `previous`."""
    out = model(samples.points, samples.grasps, object_index=samples.object_index, sample=False)
    return distillation_terms(out, previous_outputs(previous, samples), kinematics, weights)


def previous_outputs(previous, samples):
    """The frozen previous model's outputs on `samples` (posterior means), without gradients."""
    with torch.no_grad():
        return previous(samples.points, samples.grasps, object_index=samples.object_index, sample=False)


def distillation_terms(out, old, kinematics, weights: DistillationWeights,
                       surface_points: tuple[torch.Tensor, torch.Tensor] | None = None) -> dict[str, torch.Tensor]:
    """L_kd's three terms between the current model's outputs `out` (decoded from the
    posterior mean) and the previous model's `old`, row for row. `surface_points`: the
    hand's surface points of (out, old) when the caller has posed them already."""
    kl = kl_between(out.mu, out.logvar, old.mu, old.logvar).mean()
    if surface_points is None:
        v_new, v_old = kinematics.surface_points(out.grasp), kinematics.surface_points(old.grasp)
    else:
        v_new, v_old = surface_points
    vertices = (v_new - v_old).square().sum(-1).mean(-1).mean()
    joints = (out.grasp.theta - old.grasp.theta).abs().sum(-1).mean()
    return {"kd_kl": weights.kl * kl, "kd_vertices": weights.vertices * vertices, "kd_joints": weights.joints * joints}
