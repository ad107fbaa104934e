"""EWC and SI: importance-weighted penalties that hold weights near where earlier
experiences left them (nicag.cl.regularizers states each choice)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from nicag.cl import Strategy
from nicag.cl.regularizers import EWCState, SIState, empirical_fisher


@dataclass(frozen=True)
class EWCParams:
    lam: float = 0.1  # Table 1
    fisher_samples: int = 256  # training samples of an experience its Fisher is estimated from, at most


class EWC(Strategy):
    """Online EWC: (lam / 2) sum F (w - w*)^2, F the accumulated empirical Fisher."""

    Params = EWCParams

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.ewc = EWCState()

    def extra_losses(self, batch):
        return {"ewc": self.ewc.penalty(self.model, self.params.lam)} if self.ewc.anchor else {}

    def after_experience(self):
        train = self.view.train()
        count = min(len(train), self.params.fisher_samples)
        pick = torch.randperm(len(train), generator=self.generator)[:count]
        self.model.eval()  # the loss of the trained model, without sampling noise

        def loss_of(k):
            return self.batch_loss(train.subset(pick[k:k + 1]), sample=False).sum()

        self.ewc.consolidate(self.model, empirical_fisher(self.model, loss_of, count))

    def strategy_state(self):
        return {"ewc": self.ewc.state_dict()}

    def load_strategy_state(self, state):
        self.ewc.load_state_dict(state["ewc"])


@dataclass(frozen=True)
class SIParams:
    c: float = 0.5  # Table 1
    damping: float = 1e-3  # xi of the original


class SI(Strategy):
    """Synaptic intelligence: c sum Omega (w - w*)^2, Omega from the task loss's path integral."""

    Params = SIParams

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.si = SIState(self.params.damping)

    def extra_losses(self, batch):
        return {"si": self.si.penalty(self.model, self.params.c)} if self.si.anchor else {}

    def before_experience(self):
        self.si.begin_experience(self.model)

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
