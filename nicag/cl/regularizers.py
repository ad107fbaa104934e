"""Importance-weighted penalties: EWC and SI, each with the choices the popular
implementations disagree on stated.

EWC (Kirkpatrick et al. 2017), online form: after experience i, the empirical Fisher F_i
is the mean over the experience's training samples of the squared per-sample gradient of
the grasp loss (not of a minibatch mean, which would depend on the batch size); the
importance accumulates, F <- F + F_i, and the anchor moves to the weights just learned.
Penalty (lambda / 2) * sum F (w - w*)^2, with the 1/2 of the original.

SI (Zenke et al. 2017), as the original: per step, path += -g * delta_w with g the
gradient of the task loss only (everything but SI's own penalty, whose gradient
2 c Omega (w - w*) is taken back out of the total); after the experience,
Omega <- Omega + max(path / ((w_end - w_start)^2 + xi), 0): importance is never negative.
Penalty c * sum Omega (w - w*)^2, without 1/2.
"""

from __future__ import annotations

import torch


def _named(model) -> dict[str, torch.Tensor]:
    return {n: p for n, p in model.named_parameters() if p.requires_grad}


def _copy(model) -> dict[str, torch.Tensor]:
    return {n: p.detach().clone() for n, p in _named(model).items()}


def quadratic_penalty(model, importance: dict, anchor: dict) -> torch.Tensor:
    """sum over parameters of importance * (w - anchor)^2 (a differentiable scalar)."""
    terms = [(importance[n] * (p - anchor[n]).square()).sum() for n, p in _named(model).items() if n in importance]
    return torch.stack(terms).sum() if terms else torch.zeros(())


def empirical_fisher(model, loss_of_sample, count: int) -> dict[str, torch.Tensor]:
    """Mean over samples k < count of the squared gradient of loss_of_sample(k)."""
    params = _named(model)
    fisher = {n: torch.zeros_like(p) for n, p in params.items()}
    for k in range(count):
        model.zero_grad(set_to_none=True)
        loss_of_sample(k).backward()
        for n, p in params.items():
            if p.grad is not None:
                fisher[n] += p.grad.detach().square()
    model.zero_grad(set_to_none=True)
    return {n: f / max(count, 1) for n, f in fisher.items()}


class EWCState:
    """Online EWC's accumulated Fisher and anchor."""

    def __init__(self):
        self.fisher: dict[str, torch.Tensor] = {}
        self.anchor: dict[str, torch.Tensor] = {}

    def consolidate(self, model, fisher: dict) -> None:
        for n, f in fisher.items():
            self.fisher[n] = self.fisher[n] + f if n in self.fisher else f.clone()
        self.anchor = _copy(model)

    def penalty(self, model, lam: float) -> torch.Tensor:
        if not self.anchor:
            return torch.zeros(())
        return 0.5 * lam * quadratic_penalty(model, self.fisher, self.anchor)

    def state_dict(self) -> dict:
        return {"fisher": self.fisher, "anchor": self.anchor}

    def load_state_dict(self, state: dict) -> None:
        self.fisher, self.anchor = dict(state["fisher"]), dict(state["anchor"])


class SIState:
    """SI's importance Omega, anchor, and the path integral of the experience under way."""

    def __init__(self, damping: float):
        self.damping = float(damping)
        self.omega: dict[str, torch.Tensor] = {}
        self.anchor: dict[str, torch.Tensor] = {}
        self.path: dict[str, torch.Tensor] = {}
        self.start: dict[str, torch.Tensor] = {}
        self._before: dict[str, torch.Tensor] = {}

    def begin_experience(self, model) -> None:
        self.start = _copy(model)
        self.path = {n: torch.zeros_like(p) for n, p in self.start.items()}

    def before_step(self, model) -> None:
        self._before = _copy(model)

    def after_step(self, model, c: float) -> None:
        """Add -g_task * delta_w for the step just taken (grads still hold the total's)."""
        for n, p in _named(model).items():
            if p.grad is None:
                continue
            before = self._before[n]
            grad = p.grad.detach()
            if n in self.omega:  # take the penalty's own gradient back out
                grad = grad - 2 * c * self.omega[n] * (before - self.anchor[n])
            self.path[n] -= grad * (p.detach() - before)

    def end_experience(self, model) -> None:
        end = _copy(model)
        for n, w in end.items():
            gain = (self.path[n] / ((w - self.start[n]).square() + self.damping)).clamp_min(0)
            self.omega[n] = self.omega[n] + gain if n in self.omega else gain
        self.anchor = end

    def penalty(self, model, c: float) -> torch.Tensor:
        if not self.anchor:
            return torch.zeros(())
        return c * quadratic_penalty(model, self.omega, self.anchor)

    def state_dict(self) -> dict:
        return {"omega": self.omega, "anchor": self.anchor}

    def load_state_dict(self, state: dict) -> None:
        self.omega, self.anchor = dict(state["omega"]), dict(state["anchor"])
