"""The grasp loss: one definition used for training, test loss, learnability and memory scores.

Per sample, in the paper's units (lengths in PAPER_LENGTH_UNIT, 10 cm; angles in radians):

    L = lambda_v * mean_k |V_k(g') - V_k(g)|^2          hand surface points (Eq. 5's V)
      + lambda_theta * sum_j |theta'_j - theta_j|        joint angles, L1 (Eq. 5)
      + lambda_kl * KL(q(z | P, g) || p(z))      p(z) = N(0, I), or p(z | P) when learned
    [ + lambda_t * |t' - t|^2 + lambda_r * |R' - R|_F^2 ]   wrist: nicag's extra terms

The first three are the paper's L (DVGG's reconstruction form, `LossTerms.paper`): the L
of Tables 2 and 3 and of every L_i, mAL and F nicag reports. The wrist terms (`wrist`)
are trained on and reported beside it. V are the posed surface points of
`HandKinematics.surface_points`, in the object frame, so the first term couples wrist pose
and joints the way the hand's shape does.

Why 10 cm: Table 1 tunes lambda_v over [1, 10, 30] against lambda_theta over [0.1, 0.5,
1], so the vertex and joint terms must be of one order; for a grasp a few centimetres and
a few tenths of a radian per joint off, that holds with lengths in decimetres (about an
object's radius) and with no other power of ten (in metres the vertex term is 1e-4 of the
joint term, in centimetres 100 times it).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import torch

from nicag.grasp import Grasp
from nicag.rotations import quat_to_matrix


# the paper's unit of length: the vertex and wrist terms are squared distances in it
PAPER_LENGTH_UNIT = 0.1  # m
PAPER_UNITS_PER_METRE = 10  # exact, for squared lengths: 30 per unit^2 is 3000 per m^2


@dataclass(frozen=True)
class LossWeights:
    """Weights per SI quantity. vertices and joints are Table 1's lambda_v 30 (per squared
    10 cm) and lambda_theta 0.5 (per radian, summed over joints), the weights of the same
    terms in the paper's distillation (Eq. 5), taken as its main loss's. The wrist
    translation costs what the vertices cost for the same shift. The rotation and KL
    weights are 0.3 times those tuned before the paper's units (10 and 2), which keeps
    their balance against the vertices: the KL weight trades reconstruction against how
    well prior samples land on real grasps (on the quick household stream, generated grasps
    of a wrist-predicting model held 9%, 28%, 42% and 45% of the time with the old 0.01,
    0.5, 1 and 2; benchmarks/README.md). Against those old weights the joint term weighs
    3.3 times more."""

    vertices: float = 3000.0  # 30 per (10 cm)^2, as m^2: a 1 cm error of every point -> 0.3
    joints: float = 0.5  # per rad of L1 error over the joints: 0.1 rad on each of 20 -> 1
    translation: float = 3000.0  # per m^2, as the vertices
    rotation: float = 3.0  # per |dR|_F^2: 0.2 rad -> about 0.24
    kl: float = 0.6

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

    @property
    def paper(self) -> torch.Tensor:
        """The paper's L: vertices, joints and KL (what L_i, mAL, F and Table 3 report)."""
        return self.vertices + self.joints + self.kl

    @property
    def wrist(self) -> torch.Tensor:
        """nicag's extra wrist terms, reported beside the paper's L."""
        return self.translation + self.rotation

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
    joints = weights.joints * (predicted.theta - target.theta).abs().sum(-1)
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
