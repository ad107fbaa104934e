"""Has a trained model collapsed? A decoder that learned to ignore its code z gives the
same grasp for every draw: the KL term then falls to about zero and the model looks
trained, but it cannot give more than one grasp per object. The check draws grasps and
measures how much they differ."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from nicag.errors import InputError

# below both, the grasps of an object are "all alike": a wrist spread of a millimetre,
# and joints that differ by 1% of their range
MIN_POSITION_SPREAD = 0.005  # m: a working model spreads its wrists over centimetres; a collapsed one was seen at 1.2 mm
MIN_JOINT_SPREAD = 0.01  # share of each free joint's range


@dataclass(frozen=True)
class Spread:
    """How much n generated grasps of one object differ: the RMS distance of the wrist
    positions from their mean (m), and the mean standard deviation of the free joints as
    a share of their ranges."""

    object_name: str
    n: int
    position: float
    joints: float

    @property
    def collapsed(self) -> bool:
        return self.position < MIN_POSITION_SPREAD and self.joints < MIN_JOINT_SPREAD


def grasp_spread(model, points, n: int = 32, seed: int = 0, object_name: str = "") -> Spread:
    """The Spread of n grasps the model draws (one code each, no oversampling) for a cloud (N, 3)."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 2:
        raise InputError(f"a spread needs at least 2 grasps, got n={n!r}")
    was_training = model.training
    model.eval()
    try:
        grasps = model.generate(torch.as_tensor(np.asarray(points), dtype=torch.float32), n,
                                generator=torch.Generator().manual_seed(int(seed)), oversample=1)
    finally:
        model.train(was_training)
    t = grasps.t.detach().double().cpu().numpy()
    position = float(np.sqrt(((t - t.mean(0)) ** 2).sum(-1).mean()))
    free = model.free_index.cpu().numpy()
    theta = grasps.theta.detach().double().cpu().numpy()[:, free]
    span = (model.upper - model.lower).double().cpu().numpy()[free]
    joints = float((theta.std(0) / np.maximum(span, 1e-9)).mean()) if len(free) else 0.0
    return Spread(object_name, n, position, joints)


@dataclass(frozen=True)
class CollapseReport:
    """The spreads of the objects checked; `collapsed` names those whose grasps are all alike."""

    spreads: tuple[Spread, ...]
    kl: float | None = None

    @property
    def collapsed(self) -> tuple[Spread, ...]:
        return tuple(s for s in self.spreads if s.collapsed)

    @property
    def ok(self) -> bool:
        return not self.collapsed

    def warning(self) -> str:
        """One line saying the model collapsed, with the spread and the KL, or "" when it did not."""
        bad = self.collapsed
        if not bad:
            return ""
        worst = max(bad, key=lambda s: (s.position / MIN_POSITION_SPREAD, s.joints / MIN_JOINT_SPREAD))
        objects = worst.object_name or "the object checked"
        more = f" (and {len(bad) - 1} more of {len(self.spreads)} objects)" if len(bad) > 1 else ""
        kl = f"; KL {self.kl:.3g}" if self.kl is not None else ""
        return (f"the model has collapsed: its {worst.n} grasps for {objects}{more} are all alike (wrist spread "
                f"{worst.position * 1000:.2f} mm, joint spread {worst.joints:.2%} of their ranges{kl}), so it "
                f"ignores its latent code; train again with another --seed, or with more grasps per object")


def collapse_check(model, clouds, n: int = 32, seed: int = 0, kl: float | None = None) -> CollapseReport:
    """Draw n grasps for each cloud ({object name: (N, 3)} or one (N, 3) cloud) and report
    whether they are all alike. `kl`, when given (e.g. the last validation KL), goes into
    the warning."""
    if not isinstance(clouds, dict):
        clouds = {"": clouds}
    if not clouds:
        raise InputError("collapse_check needs at least one point cloud")
    spreads = tuple(grasp_spread(model, points, n=n, seed=seed, object_name=name) for name, points in clouds.items())
    return CollapseReport(spreads, None if kl is None else float(kl))
