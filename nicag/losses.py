"""The grasp loss: one definition used for training, test loss, learnability and memory scores.

Per sample (all terms reported separately, in SI units, weights below):

    L = lambda_v * mean_k |V_k(g') - V_k(g)|^2          hand surface points (Eq. 5's V)
      + lambda_theta * mean_j |theta'_j - theta_j|       joint angles, L1
      + lambda_t * |t' - t|^2                            wrist translation
      + lambda_r * |R' - R|_F^2                          wrist rotation matrix
      + lambda_kl * KL(q(z | P, g) || p(z))      p(z) = N(0, I), or p(z | P) when learned

V are the posed surface points of `HandKinematics.surface_points`, in the object frame,
so the first term couples wrist pose and joints the way the hand's shape does.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import torch

from nicag.grasp import Grasp
from nicag.rotations import quat_to_matrix


@dataclass(frozen=True)
class LossWeights:
    """Chosen so that a 1 cm error of the surface points or of the wrist, or a 0.1 rad
    error of every joint, costs about 1, and the rotation term about as much per 0.2 rad.
    The KL weight trades reconstruction against how well prior samples land on real
    grasps: on the quick household stream, generated grasps of a wrist-predicting model
    (100 epochs, strict rule) held 9%, 28%, 42% and 45% of the time with 0.01, 0.5, 1
    and 2; with the grasp-centre model, 4 did no better than 2, and with the canonical
    heading 3 did no better than 2 over three training seeds (benchmarks/README.md)."""

    vertices: float = 1e4  # per m^2: (1 cm)^2 -> 1
    joints: float = 10.0  # per rad: 0.1 rad -> 1
    translation: float = 1e4  # per m^2
    rotation: float = 10.0  # per |dR|_F^2: 0.2 rad -> about 0.8
    kl: float = 2.0

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class LossTerms:
    """Per-sample terms (B,), already weighted; `total` is their sum."""

    total: torch.Tensor
    vertices: torch.Tensor
    joints: torch.Tensor
    translation: torch.Tensor
    rotation: torch.Tensor
    kl: torch.Tensor

    def mean(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name).detach().mean()) for f in fields(self)}


def kl_to_standard_normal(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, exp(logvar)) || N(0, I)) per sample, summed over the latent."""
    return 0.5 * (mu.square() + logvar.exp() - 1 - logvar).sum(-1)


def kl_between(mu_q, logvar_q, mu_p, logvar_p) -> torch.Tensor:
    """KL(N_q || N_p) per sample for diagonal Gaussians (the distillation term, Eq. 4)."""
    return 0.5 * (logvar_p - logvar_q + (logvar_q.exp() + (mu_q - mu_p).square()) / logvar_p.exp() - 1).sum(-1)


def grasp_loss(
    kinematics,
    predicted: Grasp,
    target: Grasp,
    mu: torch.Tensor | None = None,
    logvar: torch.Tensor | None = None,
    weights: LossWeights = LossWeights(),
    predicted_rotation: torch.Tensor | None = None,
    prior_mu: torch.Tensor | None = None,
    prior_logvar: torch.Tensor | None = None,
    surface_points: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> LossTerms:
    """Per-sample loss of predicted against target grasps (both (B,) batches).

    `predicted_rotation` (B, 3, 3), when the model has it, avoids a round trip through
    the quaternion. Without mu and logvar the KL term is zero; it is taken against
    N(prior_mu, exp(prior_logvar)) when those are given, else against N(0, I).
    `surface_points`: the hand's surface points of (predicted, target) when the caller
    has posed them already (one kinematics pass for several sets).
    """
    dtype = kinematics.dtype
    predicted, target = predicted.to(dtype=dtype), target.to(dtype=dtype)
    if surface_points is None:
        v_pred, v_true = kinematics.surface_points(predicted), kinematics.surface_points(target)
    else:
        v_pred, v_true = surface_points
    vertices = weights.vertices * (v_pred - v_true).square().sum(-1).mean(-1)
    joints = weights.joints * (predicted.theta - target.theta).abs().mean(-1)
    translation = weights.translation * (predicted.t - target.t).square().sum(-1)
    r_pred = quat_to_matrix(predicted.q) if predicted_rotation is None else predicted_rotation.to(dtype)
    rotation = weights.rotation * (r_pred - quat_to_matrix(target.q)).square().sum((-1, -2))
    if mu is None:
        kl = torch.zeros_like(joints)
    elif prior_mu is None:
        kl = weights.kl * kl_to_standard_normal(mu.to(dtype), logvar.to(dtype))
    else:
        kl = weights.kl * kl_between(mu.to(dtype), logvar.to(dtype), prior_mu.to(dtype), prior_logvar.to(dtype))
    return LossTerms(vertices + joints + translation + rotation + kl, vertices, joints, translation, rotation, kl)


def model_loss(model, kinematics, points, grasp: Grasp, object_index=None, weights: LossWeights = LossWeights(),
               sample: bool | None = None) -> LossTerms:
    """Run the model on (P, g) and score its reconstruction: the loss every figure reports."""
    out = model(points, grasp, object_index=object_index, sample=sample)
    return grasp_loss(kinematics, out.grasp, grasp, out.mu, out.logvar, weights, out.rotation, out.prior_mu,
                      out.prior_logvar)


def learnability(loss: torch.Tensor) -> torch.Tensor:
    """Eq. 2: exp(-loss) of each sample under the model just trained."""
    return torch.exp(-loss)


def mean_grasps(samples) -> Grasp:
    """(O,) each cloud's mean grasp: the mean wrist position and joint angles, and the
    rotation nearest the mean of the rotation matrices (the chordal mean)."""
    from nicag.rotations import matrix_to_quat

    grasps, index = samples.grasps, samples.object_index
    count = len(samples.points)
    dtype = grasps.t.dtype
    n = torch.zeros(count, dtype=dtype).index_add_(0, index, torch.ones(len(index), dtype=dtype)).clamp_min(1)
    t = torch.zeros(count, 3, dtype=dtype).index_add_(0, index, grasps.t) / n[:, None]
    theta = torch.zeros(count, grasps.dof, dtype=dtype).index_add_(0, index, grasps.theta) / n[:, None]
    rotations = quat_to_matrix(grasps.q)
    total = torch.zeros(count, 3, 3, dtype=dtype).index_add_(0, index, rotations)
    u, _, vh = torch.linalg.svd(total + 1e-12 * torch.eye(3, dtype=dtype))
    d = torch.linalg.det(u @ vh)
    fix = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], dim=-1))
    return Grasp(t, matrix_to_quat(u @ fix @ vh), theta)


def mean_grasp_loss(kinematics, samples, weights: LossWeights = LossWeights(), batch_size: int = 1024) -> torch.Tensor:
    """(M,) the grasp loss (no KL) of predicting each sample's object's mean grasp
    (`mean_grasps`): the baseline a model that has learned nothing but the mean beats."""
    means = mean_grasps(samples)
    parts = []
    for start in range(0, len(samples), batch_size):
        rows = slice(start, start + batch_size)
        index = samples.object_index[rows]
        parts.append(grasp_loss(kinematics, means[index], samples.grasps[rows], weights=weights).total)
    return torch.cat(parts) if parts else torch.zeros(0)
