"""The strategy template: one loop over a grasp stream, with named callbacks.

A strategy is a small subclass. Its algorithm lives in short modules beside this one
(nicag.cl.memory, .regularizers, .distill); the subclass wires them to callbacks and adds
loss terms through `extra_losses`. Everything else is the same for every strategy:

- each experience starts from the model the previous one ended with;
- training on an experience is the model's own loop, `nicag.train.fit` (the one
  `train_model` runs), with the strategy's loss terms and callbacks as its hooks: Adam at
  `config.lr`, the rate divided by 10 on a plateau of the validation loss, at most
  `config.epochs` epochs (more where `config.min_steps` asks for more steps than that
  makes: `nicag.train.epochs_for`) of minibatches of `config.batch_size` from the current
  experience, early stop, and the weights of the best validation epoch kept. Validation
  is the current experience's val split (for a strategy that trains on the union: the union's);
- the optimizer and its schedule are made afresh for every experience, for every strategy
  (so the learning rate starts at `config.lr` again on each new object);
- the strategy sees experience i's train and val splits and its own buffer, nothing else
  (nicag.cl.access).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import torch

from nicag import plugins
from nicag.cl.access import StrategyView
from nicag.cl.callbacks import CALLBACKS, CallbackError, callback_like_names, check_callback_name
from nicag.errors import InputError, PluginError
from nicag.losses import model_loss
from nicag.train import LoopHooks, TrainConfig, epochs_for, fit


@dataclasses.dataclass(frozen=True)
class NoParams:
    """A strategy without parameters."""


def coerce_params(cls, params) -> Any:
    """`params` as an instance of the strategy's Params dataclass (from None, a dict or one)."""
    if params is None:
        return cls()
    if isinstance(params, cls):
        return params
    if not isinstance(params, dict):
        raise InputError(f"strategy parameters must be a dict or {cls.__name__}, got {type(params).__name__}")
    from nicag._fields import check_field_names

    check_field_names(cls, params)
    return cls(**params)


class Strategy:
    """The template. Subclasses set `Params` (a frozen dataclass of their tuned defaults),
    `uses_memory` (they need a buffer size), `trains_on_union` (IID-Offline only), and
    override callbacks and `extra_losses`.

    model: a nicag.model.GraspCVAE, trained in place. config: nicag.train.TrainConfig
    (epochs, batch size, learning rate and schedule, loss weights) for every experience.
    memory_size: the buffer's capacity in grasps (replay strategies). seed: the batches,
    retrieval and augmentation draws.
    """

    name = "strategy"  # the registered name; the registry does not need it
    Params = NoParams
    uses_memory = False
    trains_on_union = False

    @property
    def learns_at_end(self) -> bool:
        """True for a strategy that trains one model when the stream ends, not per
        experience (IID-Offline's joint model): its earlier phases train nothing, and every
        row of its loss matrix is the final model's."""
        return False

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        for attr in callback_like_names(cls):  # a misspelt callback fails when the class is made
            check_callback_name(attr, f"{cls.__name__}.{attr}")
        if not (isinstance(cls.Params, type) and dataclasses.is_dataclass(cls.Params)):
            raise InputError(f"{cls.__name__}.Params must be a dataclass")

    def __init__(self, model, config: TrainConfig | None = None, params=None, memory_size: int = 0, seed: int = 0):
        self.model = model
        self.config = config or TrainConfig()
        # the loss weights of the step in progress (`config.weights` but for the KL warm-up,
        # nicag.train.training_weights); outside training, `config.weights`
        self.weights = self.config.weights
        self.params = coerce_params(self.Params, params)
        if isinstance(memory_size, bool) or not isinstance(memory_size, int) or memory_size < 0:
            raise InputError(f"memory_size must be a non-negative integer, got {memory_size!r}")
        if self.uses_memory and memory_size < 2:
            raise InputError(f"strategy {type(self).__name__} replays from a buffer: give it memory_size >= 2 grasps")
        self.memory_size = memory_size
        self.seed = int(seed)
        self.generator = torch.Generator().manual_seed(self.seed)
        self.kinematics = model.hand.kinematics(dtype=torch.float32)
        self._plugins: list = []
        self._extra_callbacks: dict[str, list[Callable]] = {name: [] for name in CALLBACKS}
        # what callbacks read: set by the loop as it goes
        self.view: StrategyView | None = None
        self.experience_index = -1
        self.epoch = -1
        self.planned_epochs = 0  # the epochs of the training under way, at most (nicag.train.epochs_for)
        self.batch = None
        self.losses: dict[str, torch.Tensor] = {}
        self.history: list[dict] = []  # one record per epoch of the current experience
        self.fired: list[str] | None = None  # set to [] to record every callback fired (tests)
        self.loop_options: LoopOptions | None = None  # a log, a progress bar, a resume file (LoopOptions)

    # ---- callbacks ----------------------------------------------------------------------------
    def add_plugin(self, plugin) -> None:
        """Call `plugin.<callback>(strategy)` at every callback it defines."""
        for attr in callback_like_names(plugin):
            check_callback_name(attr, f"{type(plugin).__name__}.{attr}")
        self._plugins.append(plugin)

    def on(self, name: str, function: Callable) -> None:
        """Call `function(strategy)` at callback `name`."""
        self._extra_callbacks[check_callback_name(name)].append(function)

    def _fire(self, name: str) -> None:
        if name not in self._extra_callbacks:
            raise CallbackError(f"the template fired {name!r}, which is not a callback")
        if self.fired is not None:
            self.fired.append(name)
        getattr(self, name)()
        for plugin in self._plugins:
            method = getattr(plugin, name, None)
            if method is not None:
                method(self)
        for function in self._extra_callbacks[name]:
            function(self)

    # the callbacks: no-ops here, overridden by strategies
    def before_training(self): pass
    def before_experience(self): pass
    def before_epoch(self): pass
    def before_minibatch(self): pass
    def before_backward(self): pass
    def after_update(self): pass
    def after_minibatch(self): pass
    def after_epoch(self): pass
    def after_experience(self): pass
    def before_evaluation(self): pass
    def after_evaluation(self): pass
    def after_training(self): pass

    # ---- what a strategy trains on and adds ---------------------------------------------------
    def training_samples(self):
        """The SampleSet trained on in this phase: the current experience's train split."""
        return self.view.union("train") if self.trains_on_union else self.view.train()

    def validation_samples(self):
        return self.view.union("val") if self.trains_on_union else self.view.val()

    def minibatch_losses(self, batch) -> dict[str, torch.Tensor]:
        """The named terms minimised on one minibatch: "current" (its mean grasp loss) and
        `extra_losses`. A strategy may override it to score several sets in one model call."""
        return {"current": self.batch_loss(batch).mean(), **self.extra_losses(batch)}

    def physics_samples(self, batch):
        """The grasps of this step that the training terms (nicag.model.physics) score:
        the batch; a strategy that trains on more grasps in a step (replayed ones) gives
        those too, so that no grasp it learns is learned without them."""
        return batch

    def extra_losses(self, batch) -> dict[str, torch.Tensor]:
        """Loss terms (scalars) added to the minibatch's mean grasp loss: replay,
        distillation, penalties. Named, so that logs show each."""
        return {}

    def batch_loss(self, samples, sample: bool | None = None) -> torch.Tensor:
        """Per-sample grasp loss of `samples` under the current model (nicag.losses)."""
        return model_loss(self.model, self.kinematics, samples.points, samples.grasps, samples.object_index,
                          self.weights, sample=sample).total

    # ---- state for checkpoints -----------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything a resumed run needs besides the model: the strategy's own state
        (`strategy_state`), the template's generator and torch's global RNG."""
        return {"strategy": self.strategy_state(), "generator": self.generator.get_state(),
                "torch_rng": torch.get_rng_state()}

    def load_state_dict(self, state: dict) -> None:
        self.load_strategy_state(state["strategy"])
        self.generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])

    def strategy_state(self) -> dict:
        """Buffer, regularizer state...: overridden by strategies that have any."""
        return {}

    def load_strategy_state(self, state: dict) -> None:
        pass

    # ---- the loop ------------------------------------------------------------------------------
    def train_stream(self, stream, evaluate: Callable[[int], Any] | None = None, start: int = 0,
                     after_each: Callable[[int], None] | None = None, progress: Callable[[int], None] | None = None):
        """Learn the experiences of `stream` from index `start` on, in order.

        After each experience i: `evaluate(i)` (between before_ and after_evaluation; its
        result is kept in `self.evaluation`), then `after_each(i)` (a checkpoint), then
        `progress(i)`. Returns self.
        """
        self._fire("before_training")
        for i in range(start, len(stream)):
            self.train_phase(stream.phase(i))
            if evaluate is not None:
                self._fire("before_evaluation")
                self.evaluation = evaluate(i)
                self._fire("after_evaluation")
            if after_each is not None:
                after_each(i)
            if progress is not None:
                progress(i)
        self._fire("after_training")
        return self

    def train_phase(self, phase) -> list[dict]:
        """Learn one experience (a nicag.data.StreamPhase); returns its epoch records."""
        with phase:
            self.view = StrategyView(phase, self.name, self.trains_on_union)
            self.experience_index = phase.index
            self._fire("before_experience")
            if self.learns_at_end and not phase.is_last:
                self.history = []
            else:
                self._fit(self.training_samples(), self.validation_samples())
            self._fire("after_experience")
        self.view = None
        return self.history

    def _fit(self, train, val) -> list[dict]:
        if len(train) == 0:
            raise InputError(f"experience {self.view.name!r} has no training grasps")
        self.history = []  # filled as the epochs end
        self.planned_epochs = epochs_for(self.config, len(train))  # what a progress bar counts to
        options = self.loop_options or LoopOptions()
        if options.resume_path is not None and not self.learns_at_end:
            raise InputError(f"strategy {self.name!r} learns at every experience: a per-epoch resume file holds one "
                             f"training only, so it is for a strategy that trains once at the end (IID-Offline's joint "
                             f"schedule); continual strategies resume between experiences (nicag bench)")
        try:
            return fit(self.model, train, val, self.config, generator=self.generator, hooks=_StrategyHooks(self),
                       kinematics=self.kinematics, history=self.history, log_path=options.log_path,
                       progress=options.progress, description=options.description or self.name,
                       resume_path=options.resume_path, report=options.report)
        finally:
            self.batch, self.losses, self.weights = None, {}, self.config.weights


@dataclasses.dataclass
class LoopOptions:
    """How the template runs `nicag.train.fit` on each experience: a JSON-lines log, a
    progress bar (and its label), and a per-epoch resume file. The resume file holds one
    training only, so it is for a strategy that trains once at the end of the stream
    (`learns_at_end`); continual strategies resume at experience boundaries (bench cells)."""

    log_path: Any = None
    progress: bool = False
    description: str | None = None
    resume_path: Any = None
    report: Callable[[str], None] | None = None


class _StrategyHooks(LoopHooks):
    """The loop's hooks as the strategy's callbacks and terms."""

    def __init__(self, strategy: Strategy):
        self.strategy = strategy

    def minibatch_losses(self, model, kinematics, batch, weights):
        self.strategy.weights = weights
        self.strategy.losses = self.strategy.minibatch_losses(batch)
        return self.strategy.losses

    def physics_samples(self, batch):
        return self.strategy.physics_samples(batch)

    def before_epoch(self, epoch):
        self.strategy.epoch = epoch
        self.strategy._fire("before_epoch")

    def before_minibatch(self, batch):
        self.strategy.batch = batch
        self.strategy._fire("before_minibatch")

    def before_backward(self, losses):
        self.strategy._fire("before_backward")

    def after_update(self):
        self.strategy._fire("after_update")

    def after_minibatch(self):
        self.strategy._fire("after_minibatch")

    def after_epoch(self, record):
        self.strategy._fire("after_epoch")


def make_strategy(name: str, model, config: TrainConfig | None = None, params=None, memory_size: int = 0,
                  seed: int = 0) -> Strategy:
    """The strategy registered as `name` in the nicag.strategies entry-point group."""
    cls = strategy_class(name)
    strategy = cls(model, config, params=params, memory_size=memory_size, seed=seed)
    strategy.name = name
    return strategy


def strategy_class(name: str) -> type:
    """The class registered as `name` in nicag.strategies, checked to subclass Strategy."""
    return plugins.load(plugins.STRATEGIES, name)


def check_strategy_plugin(cls: type, name: str) -> None:
    """The check of a strategy plugin in the registry: a subclass of Strategy."""
    if not issubclass(cls, Strategy):
        raise PluginError(f"strategy plugin {name!r} ({cls.__name__}) must subclass nicag.cl.Strategy")

