"""The grasp generator: a conditional VAE over wrist pose and joint angles, conditioned on
the object's point cloud (DVGG's variational generator, without point completion or
refinement)."""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from nicag.errors import InputError
from nicag.grasp import Grasp, as_float_tensor
from nicag.model.canonical import upright_frames
from nicag.model.config import ModelConfig
from nicag.model.layers import PointNetEncoder, residual_mlp
from nicag.rotations import matrix_to_quat, matrix_to_rot6d, quat_to_matrix, rot6d_to_matrix

# codes drawn per generated grasp; those of lowest grasp energy are kept (GraspCVAE.generate).
# On the quick stream (IID-Offline, no training terms) 5, 50 and 100 codes a grasp kept
# grasps that held 21.7%, 63.3% and 64.2% on seen objects (11.2%, 35.0%, 35.0% unseen):
# 50 is where it stops paying; it costs about 33 ms a grasp on one core (docs/model.md)
DEFAULT_OVERSAMPLE = 50
GENERATION_SELECTIONS = ("energy", "consistency")


@dataclass
class ModelOutput:
    """What one pass gives: the decoded grasp, its rotation matrix, and q(z | P, g)."""

    grasp: Grasp
    rotation: torch.Tensor  # (B, 3, 3), the decoder's rotation before conversion to q
    mu: torch.Tensor
    logvar: torch.Tensor
    # p(z | P) of a learned prior; None for the standard normal one
    prior_mu: torch.Tensor | None = None
    prior_logvar: torch.Tensor | None = None

    def rows(self, index) -> "ModelOutput":
        """The outputs of the rows at `index`."""
        def pick(x):
            return None if x is None else x[index]

        return ModelOutput(self.grasp[index], self.rotation[index], self.mu[index], self.logvar[index],
                           pick(self.prior_mu), pick(self.prior_logvar))


def _gaussian(stats: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(mu, logvar) from a network's (..., 2 * latent) output; logvar kept where exp is safe."""
    mu, logvar = stats.chunk(2, dim=-1)
    return mu, logvar.clamp(-12, 8)


def _reference_point(hand, reference: str) -> np.ndarray:
    """The point of the hand base frame whose position the network predicts."""
    if reference == "wrist":
        return np.zeros(3)
    from nicag.data.hand_frames import hand_frames

    return np.asarray(hand_frames(hand).centre, dtype=np.float64)


class GraspCVAE(nn.Module):
    """q(z | P, g) and p(g | P, z) with a standard normal prior.

    The decoder predicts where the hand's reference point lies in the object frame (the
    grasp centre by default, in units of `translation_scale`), the orientation in the
    continuous 6-d representation, and the hand's free joints squashed
    into their limits; coupled joints are filled in from their sources, so every output
    respects the hand's limits and couplings. The output size comes from the hand spec.
    """

    def __init__(self, hand, config: ModelConfig | None = None):
        super().__init__()
        from nicag.hand import load_hand

        self.hand = load_hand(hand)
        self.config = config or ModelConfig()
        spec = self.hand.spec
        self.hand_name = spec.name
        free = [spec.index(j) for j in spec.free_joints]
        self.register_buffer("free_index", torch.tensor(free, dtype=torch.long))
        self.register_buffer("lower", torch.tensor(np.asarray(spec.lower), dtype=torch.float32))
        self.register_buffer("upper", torch.tensor(np.asarray(spec.upper), dtype=torch.float32))
        self._couplings = [(spec.index(c.follower), spec.index(c.source), c.multiplier, c.offset) for c in spec.couplings]
        cfg = self.config
        # the predicted point in the hand base frame (derived from the hand, so not saved)
        self.register_buffer("reference_point", torch.tensor(_reference_point(self.hand, cfg.translation_reference),
                                                             dtype=torch.float32), persistent=False)
        grasp_size = 3 + 6 + len(free)
        self.point_encoder = PointNetEncoder(cfg.point_hidden, cfg.point_features)
        self.grasp_encoder = residual_mlp(cfg.point_features + grasp_size, cfg.hidden, cfg.blocks, 2 * cfg.latent)
        self.decoder = residual_mlp(cfg.point_features + cfg.latent, cfg.hidden, cfg.blocks, grasp_size)
        self.prior_net = None
        if cfg.prior == "learned":
            self.prior_net = residual_mlp(cfg.point_features, cfg.hidden, 1, 2 * cfg.latent)
            final = self.prior_net[-1]
            nn.init.zeros_(final.weight)  # starts as N(0, I)
            nn.init.zeros_(final.bias)

    # ---- input checks ------------------------------------------------------------------
    def _points(self, points) -> torch.Tensor:
        points = as_float_tensor(points, "point cloud", dtype=self.lower.dtype, device=self.lower.device)
        if points.ndim not in (2, 3) or points.shape[-1] != 3:
            raise InputError(f"point cloud must have shape (N, 3) or (B, N, 3), got {tuple(points.shape)}")
        return points

    def _condition(self, points: torch.Tensor, object_index: torch.Tensor | None):
        """Per-sample cloud features and canonical frames (None without canonical headings).

        With `canonical_heading`, each cloud is turned about z into its canonical frame
        (nicag.model.canonical) before encoding, and its grasps are encoded and decoded in
        that frame: the model is then equivariant to turning the object upright.
        """
        shared = getattr(self, "_shared_clouds", None)
        if shared is not None and id(points) in shared and shared[id(points)][0] is points:
            _, features, frames = shared[id(points)]
        else:
            frames = upright_frames(points) if self.config.canonical_heading else None
            cloud = points if frames is None else points @ frames.transpose(-1, -2)
            features = self.point_encoder(cloud / self.config.point_scale)
            if shared is not None:
                shared[id(points)] = (points, features, frames)
        if object_index is not None:
            features = features.index_select(0, object_index)
            frames = None if frames is None else frames.index_select(0, object_index)
        return features, frames

    @contextmanager
    def sharing_point_features(self):
        """Within the block, a cloud tensor passed again is not encoded again: its features
        (and their graph) are reused. One training step scores its batch's reconstructions
        and the training terms in two passes over the same clouds; the point encoder runs once."""
        self._shared_clouds = {}
        try:
            yield
        finally:
            self._shared_clouds = None

    # ---- grasp <-> network vectors ----------------------------------------------------------
    def grasp_vector(self, grasp: Grasp, frames: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 9 + free) network encoding of grasps: scaled reference point, 6-d rotation,
        joints in [-1, 1]; with `frames` (B, 3, 3), expressed in those canonical frames."""
        if grasp.dof != len(self.lower):
            raise InputError(f"grasp has {grasp.dof} joints, hand {self.hand_name!r} has {len(self.lower)}")
        grasp = grasp.to(dtype=self.lower.dtype)
        theta = grasp.theta.index_select(-1, self.free_index)
        lo, hi = self.lower[self.free_index], self.upper[self.free_index]
        scaled = 2 * (theta - lo) / (hi - lo).clamp_min(1e-9) - 1
        rotation = quat_to_matrix(grasp.q)
        point = grasp.t + rotation @ self.reference_point
        if frames is not None:
            point, rotation = (frames @ point[..., None])[..., 0], frames @ rotation
        return torch.cat([point / self.config.translation_scale, matrix_to_rot6d(rotation), scaled], dim=-1)

    def _decode_vector(self, raw: torch.Tensor, frames: torch.Tensor | None = None) -> tuple[Grasp, torch.Tensor]:
        rotation = rot6d_to_matrix(raw[..., 3:9])
        point = raw[..., :3] * self.config.translation_scale
        if frames is not None:  # back from the canonical frames to the object frame
            back = frames.transpose(-1, -2)
            point, rotation = (back @ point[..., None])[..., 0], back @ rotation
        t = point - rotation @ self.reference_point
        lo, hi = self.lower[self.free_index], self.upper[self.free_index]
        free = lo + (hi - lo) * torch.sigmoid(raw[..., 9:])
        theta = self.lower.expand(raw.shape[:-1] + self.lower.shape).clone()
        theta[..., self.free_index] = free
        for follower, source, multiplier, offset in self._couplings:
            theta[..., follower] = (multiplier * theta[..., source] + offset).clamp(self.lower[follower], self.upper[follower])
        return Grasp(t, matrix_to_quat(rotation), theta), rotation

    # ---- the model ------------------------------------------------------------------------
    def _posterior(self, features, frames, grasp: Grasp) -> tuple[torch.Tensor, torch.Tensor]:
        return _gaussian(self.grasp_encoder(torch.cat([features, self.grasp_vector(grasp, frames)], dim=-1)))

    def _prior(self, features) -> tuple[torch.Tensor, torch.Tensor] | tuple[None, None]:
        """(mu, logvar) of p(z | P) for a learned prior, (None, None) for N(0, I)."""
        return (None, None) if self.prior_net is None else _gaussian(self.prior_net(features))

    def encode(self, points, grasp: Grasp, object_index=None) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu, logvar) of q(z | P, g), each (B, latent)."""
        return self._posterior(*self._condition(self._points(points), object_index), grasp)

    def decode(self, points, z: torch.Tensor, object_index=None) -> ModelOutput:
        features, frames = self._condition(self._points(points), object_index)
        grasp, rotation = self._decode_vector(self.decoder(torch.cat([features, z], dim=-1)), frames)
        zeros = torch.zeros_like(z)
        return ModelOutput(grasp, rotation, zeros, zeros)

    def forward(self, points, grasp: Grasp, object_index=None, sample: bool | torch.Tensor | None = None) -> ModelOutput:
        """Encode (P, g), draw z (the mean unless sampling; sampling by default in training
        mode), and decode. With object_index, points holds one cloud per object (O, N, 3)
        and object_index (B,) picks each grasp's cloud, so each cloud is encoded once.

        sample may also be a (B,) bool mask: those rows draw z, the others decode the mean
        (one call for sampled and distilled grasps). The noise of the k masked rows is one
        draw of shape (k, latent): the same numbers, row for row, as sampling those rows alone.
        """
        features, frames = self._condition(self._points(points), object_index)
        mu, logvar = self._posterior(features, frames, grasp)
        sample = self.training if sample is None else sample
        if isinstance(sample, torch.Tensor):
            if sample.shape != mu.shape[:1] or sample.dtype != torch.bool:
                raise InputError(f"sample mask must be a bool tensor of shape ({len(mu)},), got "
                                 f"{sample.dtype} {tuple(sample.shape)}")
            rows = torch.nonzero(sample).flatten()
            noise = torch.zeros_like(mu)
            noise[rows] = torch.randn((len(rows), mu.shape[-1]), dtype=mu.dtype, device=mu.device)
            z = mu + noise * (0.5 * logvar).exp()
        else:
            z = mu + torch.randn_like(mu) * (0.5 * logvar).exp() if sample else mu
        decoded, rotation = self._decode_vector(self.decoder(torch.cat([features, z], dim=-1)), frames)
        return ModelOutput(decoded, rotation, mu, logvar, *self._prior(features))

    def reconstruct_and_draw(self, points, grasp: Grasp, object_index=None, draws: int = 1,
                             sample: bool = True) -> tuple[Grasp, Grasp | None]:
        """(reconstructions (B,), prior grasps (B * draws,) or None): the grasps decoded
        from q(z | P, g) (a draw when `sample`, else its mean) and from `draws` prior codes
        per row, on each row's own cloud, from one pass of the point encoder; with gradients."""
        features, frames = self._condition(self._points(points), object_index)
        mu, logvar = self._posterior(features, frames, grasp)
        z = mu + torch.randn_like(mu) * (0.5 * logvar).exp() if sample else mu
        recon, _ = self._decode_vector(self.decoder(torch.cat([features, z], dim=-1)), frames)
        if draws < 1:
            return recon, None
        features = features.repeat_interleave(draws, dim=0)
        frames = None if frames is None else frames.repeat_interleave(draws, dim=0)
        codes = torch.randn(len(features), self.config.latent, dtype=features.dtype, device=features.device)
        prior_mu, prior_logvar = self._prior(features)
        if prior_mu is not None:
            codes = prior_mu + (0.5 * prior_logvar).exp() * codes
        prior, _ = self._decode_vector(self.decoder(torch.cat([features, codes], dim=-1)), frames)
        return recon, prior

    @torch.no_grad()
    def reconstruct(self, points, grasp: Grasp, object_index=None) -> Grasp:
        """The grasp decoded from the mean of q(z | P, g)."""
        return self.forward(points, grasp, object_index, sample=False).grasp

    @torch.no_grad()
    def reconstruction_error(self, points, grasp: Grasp, object_index=None) -> torch.Tensor:
        """Per grasp, the grasp loss (without KL) of `reconstruct(P, g)` against g: small
        where the encoder and decoder agree on g, as on the training grasps."""
        return self._reconstruction_error(*self._condition(self._points(points), object_index), grasp)

    def _reconstruction_error(self, features, frames, grasp: Grasp) -> torch.Tensor:
        from nicag.losses import grasp_loss

        mu, _ = self._posterior(features, frames, grasp)
        back, rotation = self._decode_vector(self.decoder(torch.cat([features, mu], dim=-1)), frames)
        kinematics = self.hand.kinematics(dtype=self.lower.dtype, device=self.lower.device)
        return grasp_loss(kinematics, back, grasp, predicted_rotation=rotation).total

    @torch.no_grad()
    def generate(self, points, n: int, generator: torch.Generator | None = None, temperature: float = 1.0,
                 oversample: int = DEFAULT_OVERSAMPLE, fields=None, select: str = "energy") -> Grasp:
        """n grasps per cloud from the prior: (n,) for one cloud (N, 3), (B, n) for (B, N, 3).

        temperature scales the prior's standard deviation: below 1 the samples stay nearer
        the prior's centre, where the decoder has seen most training codes. With
        oversample k > 1, k * n codes are drawn and n of them kept, in the order they were
        drawn, by `select`:

        - "energy" (the default): the n with the lowest grasp energy
          (`nicag.model.physics.grasp_energy`: the training terms with the generation
          weights, no simulation) among the draws that would pass the start check, then
          the shallowest of the rest (`nicag.model.physics.rank_draws`: no hand sphere
          more than 4 mm inside the object). `fields` (a FieldStack, one field per cloud,
          in the clouds' frame) lets it see hand points inside the object; without it the
          energy reads the cloud alone (object points inside the hand, fingers' distance
          to it) and ranks alone;
        - "consistency": the n with the smallest `reconstruction_error`.

        oversample=1 keeps every draw (docs/model.md).
        """
        if select not in GENERATION_SELECTIONS:
            raise InputError(f"unknown selection {select!r}; choose one of {', '.join(GENERATION_SELECTIONS)}")
        points = self._points(points)
        single = points.ndim == 2
        clouds = points[None] if single else points
        if int(n) < 1:
            raise InputError(f"n must be at least 1, got {n}")
        if not temperature > 0:
            raise InputError(f"temperature must be positive, got {temperature}")
        if isinstance(oversample, bool) or not isinstance(oversample, (int, np.integer)) or oversample < 1:
            raise InputError(f"oversample must be a positive integer, got {oversample!r}")
        draws = int(n) * int(oversample)
        features, frames = self._condition(clouds, None)
        z = torch.randn(len(clouds), draws, self.config.latent, generator=generator, dtype=features.dtype) * temperature
        z = z.to(features.device)
        prior_mu, prior_logvar = self._prior(features)
        if prior_mu is not None:
            z = prior_mu[:, None] + (0.5 * prior_logvar[:, None]).exp() * z
        inputs = torch.cat([features[:, None].expand(-1, draws, -1), z], dim=-1)
        if frames is not None:
            frames = frames[:, None].expand(-1, draws, -1, -1)
        grasp, _ = self._decode_vector(self.decoder(inputs), frames)
        if draws > int(n):
            if select == "energy":
                from nicag.model.physics import draw_scores, rank_draws

                order = rank_draws(*draw_scores(self, grasp, clouds, fields))
            else:
                order = self._consistency(inputs[..., : features.shape[-1]], frames, grasp).argsort(dim=1, stable=True)
            keep = order[:, : int(n)].sort(dim=1).values
            grasp = grasp[torch.arange(len(clouds), device=keep.device)[:, None], keep]
        return grasp[0] if single else grasp

    def _consistency(self, features, frames, grasp: Grasp) -> torch.Tensor:
        """(B, draws) reconstruction errors of each cloud's (B, draws) grasps; features
        (B, draws, F) and frames (B, draws, 3, 3) or None are those they were drawn with."""
        count, draws = grasp.batch_shape
        flat = Grasp(grasp.t.reshape(count * draws, 3), grasp.q.reshape(count * draws, 4),
                     grasp.theta.reshape(count * draws, -1))
        error = self._reconstruction_error(features.reshape(count * draws, -1),
                                           None if frames is None else frames.reshape(count * draws, 3, 3), flat)
        return error.reshape(count, draws)
