"""The moving average of the weights, alone and inside the training loop."""

from __future__ import annotations

import pytest
import torch

from nicag.errors import InputError
from nicag.data.samples import SampleSet
from nicag.train import TrainConfig, evaluate_loss, train_model
from nicag.weight_average import WeightAverage
from model_helpers import TINY, cloud, random_grasps


def test_the_average_follows_its_formula_with_a_warmed_up_decay():
    layer = torch.nn.Linear(2, 1)
    with torch.no_grad():
        layer.weight.fill_(1.0)
    average = WeightAverage(layer, decay=0.99)
    for step in range(3):
        with torch.no_grad():
            layer.weight.fill_(float(step + 2))
        before = average.state["weight"].clone()
        average.update(layer)
        decay = min(0.99, (1 + step) / (10 + step))  # 0.1, 0.18, 0.25
        assert torch.allclose(average.state["weight"], decay * before + (1 - decay) * (step + 2))
    assert average.updates == 3


def test_applied_swaps_the_average_in_and_back_out():
    layer = torch.nn.Linear(2, 1)
    average = WeightAverage(layer, decay=0.5)
    with torch.no_grad():
        layer.weight.add_(1.0)
    own = layer.weight.detach().clone()
    with average.applied(layer):
        assert torch.equal(layer.weight, average.state["weight"])
        assert not torch.equal(layer.weight, own)
    assert torch.equal(layer.weight, own)


@pytest.mark.parametrize("decay", [1.0, -0.1, "0.9", True])
def test_a_bad_decay_is_refused(decay):
    with pytest.raises(InputError, match="weight average decay"):
        WeightAverage(torch.nn.Linear(2, 1), decay)


def test_training_validates_and_returns_the_averaged_weights(dlr, tmp_path):
    from nicag.model import GraspCVAE

    samples = SampleSet(cloud()[None], torch.zeros(16, dtype=torch.long), random_grasps(dlr, 16, seed=3))
    torch.manual_seed(0)
    model = GraspCVAE(dlr, TINY)
    state_path = tmp_path / "state.pt"
    history = train_model(model, samples, samples, TrainConfig(epochs=4, batch_size=4, weight_average=0.9),
                          progress=False, resume_path=state_path)
    from nicag.train import _load_state

    state = _load_state(state_path)
    final = model.state_dict()
    for key, value in state["best_state"].items():
        assert torch.equal(final[key], value), key
    # the kept weights are the average, not the optimizer's own last weights
    assert any(not torch.equal(final[key], state["model"][key]) for key in final)
    # and validation judged them: the best record is the returned model's loss
    from nicag.train import best_record

    best = best_record(history)["val_total"]
    kin = dlr.kinematics(dtype=torch.float32)
    assert abs(float(evaluate_loss(model, kin, samples).total.mean()) - best) < 1e-3 * best
