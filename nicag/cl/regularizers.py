"""Importance-weighted penalties: EWC and SI, with each choice on which the original
papers and the paper's library (Avalanche) differ made a parameter.

EWC (Kirkpatrick et al. 2017), online form: after experience i, F_i is the mean squared
gradient of the grasp loss; the importance accumulates, F <- F + F_i, and the anchor moves
to the weights just learned. The penalty is s * lambda * sum F (w - w*)^2.
- `fisher="per_sample"` (the original's empirical Fisher): the gradient of each sample's
  loss, squared, averaged over the samples. `fisher="minibatch"` (Avalanche): the
  gradient of each minibatch's mean loss, squared, averaged over the minibatches: the
  squared mean gradient plus only 1/B of the per-sample variance, so it depends on the
  batch size B.
- `half=True` (the original): s = 1/2. `half=False` (Avalanche): s = 1.

SI (Zenke et al. 2017): per step, path += -g * delta_w; after the experience,
Omega <- Omega + path / ((w_end - w_start)^2 + xi); penalty s * c * sum Omega (w - w*)^2.
- `task_gradient=True` (the original): g is the task loss's gradient only (SI's own
  penalty gradient taken back out of the total). False (Avalanche): the total gradient.
- `floor=0.0` (the original's ReLU): each experience's gain is clipped at zero.
  None (Avalanche): no floor, so importances can turn negative.
- `cap=None` (the original): no upper clip. Avalanche clips the accumulated importance
  at 0.001.
- `half=False` (the original): s = 1. True (Avalanche): s = 1/2.
- xi (`damping`): 1e-3 here (the original's 1e-3 to 0.1); Avalanche's eps is 1e-7.
When the path of an experience starts (its first step, or once the model has learned
something) is the strategy's choice: `begin_path` may be called after `begin_experience`.
"""

from __future__ import annotations

import torch

from nicag.errors import InputError

FISHER_READINGS = ("per_sample", "minibatch")


def _named(model) -> dict[str, torch.Tensor]:
    return {n: p for n, p in model.named_parameters() if p.requires_grad}


def _copy(model) -> dict[str, torch.Tensor]:
    return {n: p.detach().clone() for n, p in _named(model).items()}


def quadratic_penalty(model, importance: dict, anchor: dict) -> torch.Tensor:
    """sum over parameters of importance * (w - anchor)^2 (a differentiable scalar)."""
    terms = [(importance[n] * (p - anchor[n]).square()).sum() for n, p in _named(model).items() if n in importance]
    return torch.stack(terms).sum() if terms else torch.zeros(())


def empirical_fisher(model, loss_of, count: int) -> dict[str, torch.Tensor]:
    """Mean over k < count of the squared gradient of loss_of(k) (a scalar: one sample's
    loss, or one minibatch's mean loss)."""
    params = _named(model)
    fisher = {n: torch.zeros_like(p) for n, p in params.items()}
    for k in range(count):
        model.zero_grad(set_to_none=True)
        loss_of(k).backward()
        for n, p in params.items():
            if p.grad is not None:
                fisher[n] += p.grad.detach().square()
    model.zero_grad(set_to_none=True)
    return {n: f / max(count, 1) for n, f in fisher.items()}


def check_fisher_reading(fisher: str) -> str:
    if fisher not in FISHER_READINGS:
        raise InputError(f"fisher must be one of {', '.join(FISHER_READINGS)}, got {fisher!r}")
    return fisher


def ewc_fisher(model, loss_of_rows, count: int, fisher: str = "per_sample", batch_size: int = 1):
    """EWC's F_i from `count` rows: `loss_of_rows(indices)` gives the per-row losses of
    those rows (a 1-d tensor). "per_sample": the mean of each row's squared gradient;
    "minibatch": rows taken in order in minibatches of `batch_size` (the last one may be
    short, as a data loader's), the mean of each minibatch's squared mean-loss gradient."""
    check_fisher_reading(fisher)
    if fisher == "per_sample":
        return empirical_fisher(model, lambda k: loss_of_rows(torch.tensor([k])).sum(), count)
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise InputError(f"batch_size must be a positive integer, got {batch_size!r}")
    starts = list(range(0, count, batch_size))
    return empirical_fisher(
        model, lambda k: loss_of_rows(torch.arange(starts[k], min(starts[k] + batch_size, count))).mean(), len(starts))


class EWCState:
    """Online EWC's accumulated Fisher and anchor."""

    def __init__(self, half: bool = True):
        self.half = bool(half)
        self.fisher: dict[str, torch.Tensor] = {}
        self.anchor: dict[str, torch.Tensor] = {}

    def consolidate(self, model, fisher: dict) -> None:
        for n, f in fisher.items():
            self.fisher[n] = self.fisher[n] + f if n in self.fisher else f.clone()
        self.anchor = _copy(model)

    def penalty(self, model, lam: float) -> torch.Tensor:
        """(lam / 2) * sum F (w - w*)^2 (`half`), or lam * sum F (w - w*)^2."""
        if not self.anchor:
            return torch.zeros(())
        return (0.5 if self.half else 1.0) * lam * quadratic_penalty(model, self.fisher, self.anchor)

    def state_dict(self) -> dict:
        return {"fisher": self.fisher, "anchor": self.anchor}

    def load_state_dict(self, state: dict) -> None:
        self.fisher, self.anchor = dict(state["fisher"]), dict(state["anchor"])


class SIState:
    """SI's importance Omega, anchor, and the path integral of the experience under way."""

    def __init__(self, damping: float, *, task_gradient: bool = True, floor: float | None = 0.0,
                 cap: float | None = None, half: bool = False):
        self.damping = float(damping)
        self.task_gradient = bool(task_gradient)
        self.floor = None if floor is None else float(floor)
        self.cap = None if cap is None else float(cap)
        self.half = bool(half)
        self.omega: dict[str, torch.Tensor] = {}  # the importance the penalty uses (capped)
        self.total: dict[str, torch.Tensor] = {}  # the accumulated gains, before the cap
        self.anchor: dict[str, torch.Tensor] = {}
        self.path: dict[str, torch.Tensor] = {}
        self.start: dict[str, torch.Tensor] = {}
        self._before: dict[str, torch.Tensor] = {}

    @property
    def scale(self) -> float:
        """The penalty's factor s: 1/2 with `half`, else 1."""
        return 0.5 if self.half else 1.0

    def begin_experience(self, model) -> None:
        self.begin_path(model)

    def begin_path(self, model) -> None:
        """Start the path integral here: w_start is the model's weights now, the path zero."""
        self.start = _copy(model)
        self.path = {n: torch.zeros_like(p) for n, p in self.start.items()}

    @property
    def on_path(self) -> bool:
        return bool(self.start)

    def before_step(self, model) -> None:
        if self.on_path:
            self._before = _copy(model)

    def after_step(self, model, c: float) -> None:
        """Add -g * delta_w for the step just taken (the grads still hold the total loss's);
        with `task_gradient`, g is the total's gradient minus the penalty's,
        2 s c Omega (w_before - w*)."""
        if not self.on_path:
            return
        for n, p in _named(model).items():
            if p.grad is None:
                continue
            before = self._before[n]
            grad = p.grad.detach()
            if self.task_gradient and n in self.omega:
                grad = grad - 2 * self.scale * c * self.omega[n] * (before - self.anchor[n])
            self.path[n] -= grad * (p.detach() - before)

    def end_experience(self, model) -> None:
        """Omega += path / ((w_end - w_start)^2 + xi), floored per experience, capped in
        total; the anchor moves to w_end. Without a path (it never began), Omega stays."""
        end = _copy(model)
        if self.on_path:
            for n, w in end.items():
                gain = self.path[n] / ((w - self.start[n]).square() + self.damping)
                if self.floor is not None:
                    gain = gain.clamp_min(self.floor)
                self.total[n] = self.total[n] + gain if n in self.total else gain
                self.omega[n] = self.total[n] if self.cap is None else self.total[n].clamp_max(self.cap)
        self.anchor = end
        self.start, self.path, self._before = {}, {}, {}

    def penalty(self, model, c: float) -> torch.Tensor:
        """c * sum Omega (w - w*)^2, times 1/2 with `half`; zero before the first anchor."""
        if not self.anchor or not self.omega:
            return torch.zeros(())
        return self.scale * c * quadratic_penalty(model, self.omega, self.anchor)

    def state_dict(self) -> dict:
        return {"omega": self.omega, "total": self.total, "anchor": self.anchor}

    def load_state_dict(self, state: dict) -> None:
        self.omega, self.anchor = dict(state["omega"]), dict(state["anchor"])
        self.total = dict(state.get("total", self.omega))  # a state saved before the cap existed: uncapped
