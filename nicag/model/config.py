"""Model configurations, registered by name: a small CPU default and the paper-scale one."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from nicag._fields import check_field_names, replace_checked
from nicag.errors import InputError


TRANSLATION_REFERENCES = ("grasp_centre", "wrist")
PRIORS = ("standard", "learned")


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of the conditional VAE. DVGG's exact widths are not public; `paper` follows
    the close relatives: 1024-d PointNet features, 512-wide residual blocks, a 5-d latent
    (the published generator for the DLR/HIT Hand II)."""

    num_points: int = 1024  # points per object cloud fed to the encoder
    point_features: int = 256  # width of the PointNet global feature
    point_hidden: tuple[int, ...] = (64, 128)  # per-point MLP before the max pool
    hidden: int = 256  # width of the residual MLP blocks
    blocks: int = 2  # residual blocks in the grasp encoder and in the decoder
    latent: int = 8
    translation_scale: float = 0.1  # metres; translations are predicted in these units
    # the point whose position the network predicts: "grasp_centre" (the hand's grasp
    # centre, a point between the closed fingertips, so an orientation error does not move
    # it) or "wrist" (the hand base); the wrist follows from it and the orientation
    translation_reference: str = "grasp_centre"
    point_scale: float = 0.1  # metres; clouds are divided by this before encoding
    # work in each cloud's canonical heading (nicag.model.canonical): turning an object
    # about the vertical turns its generated grasps with it
    canonical_heading: bool = True
    # p(z): "standard" (N(0, I), as DVGG) or "learned" (N(mu(P), sigma(P)) from the cloud's
    # features, the conditional prior of the original CVAE): the KL term and generation use it
    prior: str = "standard"

    def __post_init__(self):
        for field in ("num_points", "point_features", "hidden", "latent"):
            if int(getattr(self, field)) < 1:
                raise InputError(f"ModelConfig.{field} must be positive, got {getattr(self, field)}")
        if self.blocks < 0 or self.translation_scale <= 0 or self.point_scale <= 0:
            raise InputError("ModelConfig: blocks must be >= 0 and scales positive")
        if self.translation_reference not in TRANSLATION_REFERENCES:
            raise InputError(f"ModelConfig.translation_reference must be one of {', '.join(TRANSLATION_REFERENCES)}, "
                             f"got {self.translation_reference!r}")
        if self.prior not in PRIORS:
            raise InputError(f"ModelConfig.prior must be one of {', '.join(PRIORS)}, got {self.prior!r}")
        if not isinstance(self.canonical_heading, bool):
            raise InputError(f"ModelConfig.canonical_heading must be true or false, got {self.canonical_heading!r}")
        object.__setattr__(self, "point_hidden", tuple(int(v) for v in self.point_hidden))

    def to_dict(self) -> dict:
        data = dataclasses.asdict(self)
        data["point_hidden"] = list(self.point_hidden)
        return data

    @classmethod
    def from_dict(cls, data: dict) -> "ModelConfig":
        check_field_names(cls, data)
        return cls(**data)


MODEL_PRESETS = {
    "quick": ModelConfig(),
    "paper": ModelConfig(num_points=2048, point_features=1024, point_hidden=(64, 128, 256), hidden=512, blocks=4, latent=5),
}


def make_model_config(preset: str = "quick", **overrides) -> ModelConfig:
    """A registered preset, with any field overridden by keyword."""
    if preset not in MODEL_PRESETS:
        raise InputError(f"unknown model preset {preset!r}; available: {', '.join(MODEL_PRESETS)}")
    return replace_checked(MODEL_PRESETS[preset], **overrides)
