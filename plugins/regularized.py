"""EWC and SI: importance-weighted penalties that hold weights near where earlier
experiences left them. nicag.cl.regularizers states each choice; every choice on which
the original papers and the paper's library (Avalanche) differ is a parameter here,
the original's reading the default (SI's `path_from` aside, see SIParams)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from nicag.cl import Strategy
from nicag.cl.regularizers import EWCState, SIState, check_fisher_reading, ewc_fisher
from nicag.errors import InputError
from nicag.train import stalled


def _number(value, name: str, *, positive: bool = False, optional: bool = False):
    if value is None and optional:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or (value <= 0 if positive else value < 0):
        kind = "positive" if positive else "non-negative"
        raise InputError(f"{name} must be a {kind} number{' or null' if optional else ''}, got {value!r}")


def _flag(value, name: str):
    if not isinstance(value, bool):
        raise InputError(f"{name} must be true or false, got {value!r}")


@dataclass(frozen=True)
class EWCParams:
    lam: float = 0.1  # Table 1
    fisher_samples: int = 256  # training samples of an experience its Fisher is estimated from, at most
    fisher: str = "per_sample"  # the original's empirical Fisher; "minibatch": Avalanche's squared minibatch means
    half: bool = True  # the original's (lam / 2); False: Avalanche's lam

    def __post_init__(self):
        _number(self.lam, "lam")
        if isinstance(self.fisher_samples, bool) or not isinstance(self.fisher_samples, int) or self.fisher_samples < 1:
            raise InputError(f"fisher_samples must be a positive integer, got {self.fisher_samples!r}")
        check_fisher_reading(self.fisher)
        _flag(self.half, "half")


class EWC(Strategy):
    """Online EWC: (lam / 2) sum F (w - w*)^2, F the accumulated empirical Fisher."""

    Params = EWCParams

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.ewc = EWCState(half=self.params.half)

    def extra_losses(self, batch):
        return {"ewc": self.ewc.penalty(self.model, self.params.lam)} if self.ewc.anchor else {}

    def after_experience(self):
        train = self.view.train()
        count = min(len(train), self.params.fisher_samples)
        pick = torch.randperm(len(train), generator=self.generator)[:count]
        self.model.eval()  # the loss of the trained model, without sampling noise

        def loss_of_rows(rows):
            return self.batch_loss(train.subset(pick[rows]), sample=False)

        fisher = ewc_fisher(self.model, loss_of_rows, count, self.params.fisher, self.config.batch_size)
        self.ewc.consolidate(self.model, fisher)

    def strategy_state(self):
        return {"ewc": self.ewc.state_dict()}

    def load_strategy_state(self, state):
        self.ewc.load_state_dict(state["ewc"])


SI_GRADIENTS = ("task", "total")
SI_PATH_STARTS = ("learned", "experience")


@dataclass(frozen=True)
class SIParams:
    c: float = 0.5  # Table 1
    damping: float = 1e-3  # xi of the original (1e-3 to 0.1); Avalanche's eps is 1e-7
    gradient: str = "task"  # the original's; "total": Avalanche's, SI's own penalty gradient included
    floor: float | None = 0.0  # the original's ReLU on each experience's gain; None: Avalanche's, no floor
    cap: float | None = None  # the original's, no upper clip; Avalanche clips the importance at 0.001
    half: bool = False  # the original's c sum Omega (w - w*)^2; True: Avalanche's (c / 2)
    # "experience": the path of every experience from its first step, as the original and
    # Avalanche. "learned": the same, except that while no importance has been gathered yet
    # (the model starts unlearned) the path begins only once training has left the mean
    # grasp (the first epoch after which nicag.train.stalled says no)
    path_from: str = "learned"

    def __post_init__(self):
        _number(self.c, "c")
        _number(self.damping, "damping", positive=True)
        if self.gradient not in SI_GRADIENTS:
            raise InputError(f"gradient must be one of {', '.join(SI_GRADIENTS)}, got {self.gradient!r}")
        _number(self.floor, "floor", optional=True)
        _number(self.cap, "cap", positive=True, optional=True)
        _flag(self.half, "half")
        if self.path_from not in SI_PATH_STARTS:
            raise InputError(f"path_from must be one of {', '.join(SI_PATH_STARTS)}, got {self.path_from!r}")


AVALANCHE_SI = {"damping": 1e-7, "gradient": "total", "floor": None, "cap": 0.001, "half": True,
                "path_from": "experience"}  # the paper's library's reading, as SIParams values


class SI(Strategy):
    """Synaptic intelligence: c sum Omega (w - w*)^2, Omega from the task loss's path integral."""

    Params = SIParams

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        p = self.params
        self.si = SIState(p.damping, task_gradient=p.gradient == "task", floor=p.floor, cap=p.cap, half=p.half)

    def extra_losses(self, batch):
        return {"si": self.si.penalty(self.model, self.params.c)} if self.si.omega else {}

    def before_experience(self):
        if not self._path_waits():  # else after_epoch begins it, once training has left the mean grasp
            self.si.begin_experience(self.model)

    def _path_waits(self) -> bool:
        return self.params.path_from == "learned" and not self.si.omega

    def after_epoch(self):
        if not self.si.on_path and self._path_waits() and not stalled(self.history):
            self.si.begin_path(self.model)

    def before_backward(self):
        self.si.before_step(self.model)

    def after_update(self):
        self.si.after_step(self.model, self.params.c)

    def after_experience(self):
        self.si.end_experience(self.model)

    def strategy_state(self):
        return {"si": self.si.state_dict()}

    def load_strategy_state(self, state):
        self.si.load_state_dict(state["si"])
