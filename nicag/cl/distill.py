"""Knowledge distillation on strongly learned samples (the paper's Eq. 4-6).

    L_kd = w_kl * KL(q_i(z | P, g) || q_{i-1}(z | P, g))                         (Eq. 4)
         + w_v * mean_k |V_k(M_i(P, g)) - V_k(M_{i-1}(P, g))|^2                     (Eq. 5)
         + w_theta * |theta(M_i(P, g)) - theta(M_{i-1}(P, g))|                       (Eq. 5)

M_{i-1} is a frozen copy of the model taken when experience i-1 ended; both models decode
the mean of their own posterior (no sampling noise in the comparison). V are the hand's
surface points (nicag.losses), so the term compares grasps as the main loss does.

Table 1's lambda_kl 0.1, lambda_v 30 and lambda_theta 0.5 belong to the paper's loss
scale, which it does not print. `distillation_weights` carries them over to nicag's
scale: each term is charged what nicag's own loss charges for the same quantity
(LossWeights), times Table 1's value over the paper's weight of that quantity in its main
loss, taken as lambda_v 30 and lambda_theta 0.5 (nicag's joint weight, 10 per radian of
mean error, is exactly 0.5 per radian of L1 error over the 20 joints of the paper's hand)
and 1 for the KL term. At the defaults the vertex and joint terms therefore cost what
nicag's reconstruction terms cost, and the KL term 0.1 of nicag's. scale="paper" applies
the values literally to SI quantities instead (metres squared, radians summed over joints).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch

from nicag.errors import InputError
from nicag.losses import LossWeights, kl_between

SCALES = ("nicag", "paper")
KD_TERMS = ("kd_kl", "kd_vertices", "kd_joints")
# the paper's weights of the same quantities in its main loss, as read above
PAPER_MAIN_WEIGHTS = {"kl": 1.0, "vertices": 30.0, "joints": 0.5}


@dataclass(frozen=True)
class DistillationWeights:
    """Per-quantity weights: kl per nat, vertices per m^2 of mean squared distance, joints
    per radian of mean absolute error over the joints."""

    kl: float
    vertices: float
    joints: float


def distillation_weights(lambda_kl: float, lambda_v: float, lambda_theta: float, scale: str = "nicag",
                         loss_weights: LossWeights = LossWeights(), dof: int = 20) -> DistillationWeights:
    """Table 1's lambdas on nicag's scale (default) or literally (scale="paper")."""
    if scale not in SCALES:
        raise InputError(f"unknown loss scale {scale!r}; scales: {', '.join(SCALES)}")
    if min(lambda_kl, lambda_v, lambda_theta) < 0:
        raise InputError("distillation weights must not be negative")
    if scale == "paper":  # the L1 norm sums over joints; nicag's terms average over them
        return DistillationWeights(lambda_kl, lambda_v, lambda_theta * dof)
    main = PAPER_MAIN_WEIGHTS
    return DistillationWeights(loss_weights.kl * lambda_kl / main["kl"],
                               loss_weights.vertices * lambda_v / main["vertices"],
                               loss_weights.joints * lambda_theta / main["joints"])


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
    joints = (out.grasp.theta - old.grasp.theta).abs().mean(-1).mean()
    return {"kd_kl": weights.kl * kl, "kd_vertices": weights.vertices * vertices, "kd_joints": weights.joints * joints}
