"""Sizes of `nicag run`: how many objects, grasps, epochs; when an object goes back."""

from __future__ import annotations

from dataclasses import dataclass, field

from nicag.data.optimize import OptimizeConfig
from nicag.errors import InputError
from nicag.refine import REFINE_BUDGETS, REFINE_CANDIDATES
from nicag.train import TrainConfig


@dataclass(frozen=True)
class RunPreset:
    """What one closed-loop run does.

    objects: household objects in the stream (when no --objects is given); unseen:
    adversarial objects held out for judging only; grasps / min_grasps: grasps synthesized
    per experience (fewer than min_grasps and the experience is skipped); points: points
    per object cloud; train: every experience's training loop; buffer: the strategy's
    memory in grasps; judge_grasps: grasps generated per object at every evaluation;
    threshold: an object whose success rate is below it goes back for fresh data, at most
    max_requeues times; workers: processes for synthesis and evaluation (None: every core);
    refine_steps: the judged grasps are also refined this many steps (nicag.refine) and the
    threshold applies to the refined ones (0: no refinement, the model's own grasps decide);
    refine_candidates: grasps drawn and refined for each refined grasp judged, the lowest in
    energy kept (nicag.refine.refine_drawn; 1: the judged grasps themselves refined);
    refine_budgets: other numbers of refinement steps tried at every judging beside
    refine_steps; the run keeps the one at which its refined grasps hold most often above
    random wrists refined the same way, on its seen objects (nicag.refine.choose_refine_steps,
    ties to refine_steps); the threshold, the report's refined figures and
    `load_run(...).generate(refine=True)` use it. () tries refine_steps only.
    """

    name: str
    objects: int
    unseen: int
    grasps: int
    min_grasps: int
    points: int
    train: TrainConfig
    buffer: int
    model: str = "quick"
    judge_grasps: int = 20
    threshold: float = 0.3
    max_requeues: int = 1
    workers: int | None = None
    refine_steps: int = 150
    refine_candidates: int = REFINE_CANDIDATES
    refine_budgets: tuple[int, ...] = REFINE_BUDGETS
    optimize: OptimizeConfig = field(default_factory=OptimizeConfig)

    def refine_choices(self) -> tuple[int, ...]:
        """The numbers of refinement steps tried at every judging, fewest first (() without refinement)."""
        if not self.refine_steps:
            return ()
        return tuple(sorted(set(self.refine_budgets) | {self.refine_steps}))

    def to_dict(self) -> dict:
        import dataclasses

        out = dataclasses.asdict(self)
        out["train"].pop("augmentation", None)
        return out


RUN_PRESETS = {
    # the built-in default: minutes on a 2-core CPU (docs/run.md has the measured times).
    # Three household objects of 100 grasps, two adversarial objects never trained on, 20
    # grasps judged per object after every experience, and each object sent back once
    # when fewer than half of its refined grasps pass the headline test. Batches of 64 poses:
    # an object the hand cannot grasp costs one batch before it is skipped. With 40 grasps
    # (24 to train on, one or two minibatches) the model sat at the mean grasp for a few
    # hundred epochs and needed 350 to 500 of them; its own grasps then held 2-18% on seen
    # and 0% on unseen objects. 100 grasps (60 to train on) learn in 200 epochs, with the
    # patiences scaled alike, in about the same time: own 13% / 25%, refined 52% / 82% with
    # seed 0, 13% / 22% and 38% / 52% with seed 1 (benchmarks/README.md, "The main job"); an
    # epoch at the mean grasp never counts toward the early stop. The KL weight warms up
    # over 100 epochs, its clock waiting while training is at the mean grasp: without it a
    # public gripper's model collapsed in 3 of 6 experiences (own grasps 22% / 0%, with it
    # 43% / 33%) and the DLR/HIT hand's own grasps held 20% unseen (with it 82%; refined
    # 98% and 88%, L 6.39 and 8.22)
    "quick": RunPreset("quick", objects=3, unseen=2, grasps=100, min_grasps=50, points=256,
                       train=TrainConfig(epochs=200, batch_size=16, plateau_patience=57, early_stop_patience=80,
                                         kl_warmup_epochs=100, kl_warmup_waits=True),
                       buffer=48, threshold=0.5,
                       optimize=OptimizeConfig(batch_size=64, max_attempts=512, give_up_after=64)),
    # for tests and trials: two objects, a few grasps, a few epochs
    "tiny": RunPreset("tiny", objects=2, unseen=1, grasps=8, min_grasps=4, points=128,
                      train=TrainConfig(epochs=3, batch_size=16, plateau_patience=2, early_stop_patience=3),
                      buffer=8, judge_grasps=4, threshold=0.5, refine_steps=20, refine_candidates=2,
                      refine_budgets=(5,),
                      optimize=OptimizeConfig(batch_size=32, max_attempts=96, give_up_after=96)),
    # the paper's scale, for a GPU or a cluster: 278 objects, 3600 grasps each, 150 epochs
    # of batches of 512, a 1K buffer, 48 unseen objects
    "paper": RunPreset("paper", objects=278, unseen=48, grasps=3600, min_grasps=1000, points=2048,
                       train=TrainConfig(), buffer=1000, model="paper",
                       optimize=OptimizeConfig(max_attempts=50000, give_up_after=2048)),
}


def run_preset(name: str) -> RunPreset:
    if isinstance(name, RunPreset):
        return name
    if name not in RUN_PRESETS:
        raise InputError(f"unknown run preset {name!r}; presets: {', '.join(RUN_PRESETS)}")
    return RUN_PRESETS[name]
