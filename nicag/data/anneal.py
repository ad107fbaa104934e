"""Annealed descent of a batch energy: RMSProp-scaled gradient steps with Gaussian noise,
each proposal accepted per pose by the Metropolis rule at a falling temperature.

Gradient steps alone settle in the nearest basin; the noise and the occasional uphill
acceptance early on let a pose leave a poor one, and both fade so the poses end at rest.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch


@dataclass(frozen=True)
class Schedule:
    """steps; step: per-parameter step sizes at the start (scaled by the RMSProp norm);
    final_step: their share left at the end (geometric decay); temperature (start, end);
    noise: the proposal noise as a share of the step; rms_decay: RMSProp averaging."""

    steps: int
    step: tuple
    final_step: float
    temperature: tuple
    noise: float
    rms_decay: float = 0.95


def anneal(energy: Callable[..., torch.Tensor], params: list[torch.Tensor], schedule: Schedule,
           generator: torch.Generator, choice: torch.Tensor | None = None,
           propose: Callable[[torch.Tensor, torch.Generator], torch.Tensor] | None = None):
    """(params at the end, their energies (B,)); energy(*params) -> (B,); params (B, ...).

    choice: a discrete part of every pose (B, ...) that energy takes last,
    energy(*params, choice); propose(choice, generator) gives a new one at every step,
    accepted with the continuous step by the same Metropolis rule. With choice, returns
    (params, choice, energies)."""
    params = [p.detach().clone() for p in params]
    discrete = choice
    value, grads = _value_and_grad(energy, params if choice is None else params + [discrete], discrete=choice is not None)
    rms = [g.square() for g in grads]
    steps = max(1, schedule.steps)
    t_start, t_end = schedule.temperature
    for k in range(steps):
        fraction = k / max(1, steps - 1)
        scale = schedule.final_step ** fraction
        temperature = t_start * (t_end / t_start) ** fraction if t_start > 0 else 0.0
        proposal = []
        for p, g, r, step in zip(params, grads, rms, schedule.step):
            r.mul_(schedule.rms_decay).add_((1 - schedule.rms_decay) * g.square())
            move = -g / (r.sqrt() + 1e-8) + schedule.noise * torch.randn(p.shape, generator=generator, dtype=p.dtype)
            proposal.append(p + step * scale * move)
        if choice is not None:
            fresh_choice = propose(discrete, generator)
            new_value, new_grads = _value_and_grad(energy, proposal + [fresh_choice], discrete=True)
        else:
            new_value, new_grads = _value_and_grad(energy, proposal)
        uphill = (value - new_value) / max(temperature, 1e-12)
        accept = torch.rand(value.shape, generator=generator, dtype=value.dtype) < torch.exp(uphill.clamp(max=0.0))
        accept &= torch.isfinite(new_value)
        for group in (params, grads):
            new = proposal if group is params else new_grads
            for i, (old, fresh) in enumerate(zip(group, new)):
                mask = accept.view((-1,) + (1,) * (old.ndim - 1))
                group[i] = torch.where(mask, fresh, old)
        value = torch.where(accept, new_value, value)
        if choice is not None:
            discrete = torch.where(accept.view((-1,) + (1,) * (discrete.ndim - 1)), fresh_choice, discrete)
    if choice is not None:
        return params, discrete, value
    return params, value


def _value_and_grad(energy, params, discrete: bool = False):
    """energy and its gradients; with discrete, the last of params is a discrete choice,
    passed as it is and given no gradient."""
    fixed = params[-1:] if discrete else []
    leaves = [p.detach().requires_grad_(True) for p in (params[:-1] if discrete else params)]
    with torch.enable_grad():
        value = energy(*leaves, *fixed)
        grads = torch.autograd.grad(value.sum(), leaves)
    return value.detach(), [g.detach() for g in grads]
