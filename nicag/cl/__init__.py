"""The algorithm layer: the strategy template, memory buffers and their policies, the
penalties and the distillation loss, and the benchmark grid (docs/continual.md)."""

from nicag.cl.callbacks import CALLBACKS, CallbackError
from nicag.cl.template import NoParams, Strategy, make_strategy, strategy_class

__all__ = ["CALLBACKS", "CallbackError", "NoParams", "Strategy", "make_strategy", "strategy_class"]
