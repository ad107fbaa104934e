"""Training reads validation by the median of the grasps' losses (TrainConfig.monitor): a
validation split with two grasps far from every training grasp, the epoch kept, the
mean-grasp test on numbers worked by hand."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import nicag
from model_helpers import TINY, cloud, random_grasps
from nicag.data.samples import SampleSet
from nicag.errors import InputError
from nicag.grasp import Grasp
from nicag.model import GraspCVAE
from nicag.model.physics import OFF
from nicag.train import TrainConfig, at_mean_grasp, evaluate_loss, stalled, train_model


@pytest.fixture(scope="module")
def dlr():
    return nicag.load_hand("dlr_hit2")


def _sets(hand):
    points = cloud()[None]
    grasps = random_grasps(hand, 12)
    train = SampleSet(points, torch.zeros(12, dtype=torch.long), grasps)
    # two more validation grasps 1 m from the object: no training grasp is near them
    far = random_grasps(hand, 2, seed=5)
    far = Grasp(far.t + torch.tensor([1.0, 0.0, 0.0]), far.q, far.theta)
    val = SampleSet(points, torch.zeros(14, dtype=torch.long), Grasp.cat([grasps, far]))
    return train, val


def _train(hand, monitor):
    train, val = _sets(hand)
    torch.manual_seed(0)
    model = GraspCVAE(hand, TINY)
    config = TrainConfig(epochs=40, batch_size=12, physics=OFF, seed=0, monitor=monitor, early_stop_patience=100)
    history = train_model(model, train, val, config, progress=False)
    losses = evaluate_loss(model, hand.kinematics(dtype=torch.float32), val).total.double().numpy()
    return history, losses


def test_the_kept_weights_are_those_of_the_lowest_median_validation_loss(dlr):
    history, losses = _train(dlr, "median")
    # the two far grasps are the two worst of the kept model, by a wide margin
    order = np.argsort(losses)
    assert set(order[-2:]) == {12, 13} and losses[12:].min() > 10 * np.median(losses[:12])
    # the restored model's median (numpy's, of its own per-grasp losses) is the lowest recorded
    assert np.median(losses) == pytest.approx(min(r["val_median"] for r in history), rel=1e-4)
    # 14 losses: the median is the mean of the 7th and 8th, worked out from the sorted values
    ranked = np.sort(losses)
    assert np.median(losses) == pytest.approx((ranked[6] + ranked[7]) / 2)
    # on this split the mean would have kept another epoch: the median decided
    by_mean = min(history, key=lambda r: r["val_total"])["epoch"]
    by_median = min(history, key=lambda r: r["val_median"])["epoch"]
    assert by_mean != by_median


def test_the_mean_reading_keeps_the_lowest_mean_and_records_no_median(dlr):
    history, losses = _train(dlr, "mean")
    assert losses.mean() == pytest.approx(min(r["val_total"] for r in history), rel=1e-4)
    assert not any("val_median" in r for r in history)


def test_the_mean_grasp_test_reads_medians_where_the_record_has_them():
    # the mean says "at the mean grasp" (100 >= 0.8 x 50) and the median says not (10 < 0.8 x 40)
    learned = {"val_total": 100.0, "val_kl": 0.0, "val_baseline": 50.0,
               "val_median_reconstruction": 10.0, "val_baseline_median": 40.0}
    assert not at_mean_grasp(learned) and not stalled([learned])
    # the mean says learned (10 < 40) and the median says not (35 >= 32)
    stuck = {"val_total": 10.0, "val_kl": 0.0, "val_baseline": 50.0,
             "val_median_reconstruction": 35.0, "val_baseline_median": 40.0}
    assert at_mean_grasp(stuck) and stalled([stuck])
    # a record without medians (monitor="mean", or older logs) is read by its mean
    assert at_mean_grasp({"val_total": 45.0, "val_kl": 5.0, "val_baseline": 50.0})


def test_an_unknown_monitor_is_refused_by_name():
    with pytest.raises(InputError, match="TrainConfig.monitor"):
        TrainConfig(monitor="max")


def test_the_stall_message_names_the_reading_and_its_figures():
    from nicag.train import mean_grasp_reading

    by_median = {"val_total": 10.0, "val_kl": 0.0, "val_baseline": 50.0,
                 "val_median_reconstruction": 35.0, "val_baseline_median": 40.0}
    assert mean_grasp_reading(by_median) == ("the median of its validation reconstruction losses, 35.0, "
                                             "against 0.8 x the mean grasp's 40.0")
    # the mean's reconstruction is val_total less the KL: 45 - 5 = 40
    by_mean = {"val_total": 45.0, "val_kl": 5.0, "val_baseline": 50.0}
    assert "the mean of its validation reconstruction losses, 40.0" in mean_grasp_reading(by_mean)
    assert "training loss, 480.0" in mean_grasp_reading({"train_loss": 480.0, "train_baseline": 500.0})
