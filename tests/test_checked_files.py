"""Every file nicag reads back is checked: a changed byte in a checkpoint or a training
state is a one-line error naming the file, and files that could run code are refused."""

from __future__ import annotations

import pickle

import pytest
import torch

from nicag.checksum import sha256_bytes
from model_helpers import TINY, cloud, random_grasps
from nicag.errors import CheckpointError
from nicag.model import GraspCVAE, load_checkpoint, save_checkpoint
from nicag.data.samples import SampleSet
from nicag.train import TrainConfig, train_model


def flip(path, at: float = 0.5, count: int = 1) -> None:
    data = bytearray(path.read_bytes())
    start = int(len(data) * at)
    for k in range(start, start + count):
        data[k] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("count", [1, 200])
def test_a_flipped_byte_in_a_checkpoint_is_refused_naming_the_file(dlr, tmp_path, count):
    path = save_checkpoint(GraspCVAE(dlr, TINY), tmp_path / "model.pt")
    load_checkpoint(path)
    flip(path, count=count)
    with pytest.raises(CheckpointError) as caught:
        load_checkpoint(path)
    message = str(caught.value)
    assert str(path) in message and "\n" not in message
    assert "bad checksum" in message


def test_a_flipped_byte_in_a_training_state_is_refused_naming_the_file(dlr, tmp_path):
    samples = SampleSet(cloud()[None], torch.zeros(8, dtype=torch.long), random_grasps(dlr, 8, seed=1))
    state = tmp_path / "state.pt"
    config = TrainConfig(epochs=1, batch_size=8)
    train_model(GraspCVAE(dlr, TINY), samples, None, config, progress=False, resume_path=state)
    flip(state)
    with pytest.raises(CheckpointError) as caught:
        train_model(GraspCVAE(dlr, TINY), samples, None, TrainConfig(epochs=2, batch_size=8), progress=False,
                    resume_path=state)
    message = str(caught.value)
    assert f"training state {state}" in message and "\n" not in message and "delete it to start over" in message


class _Payload:
    def __reduce__(self):
        return (print, ("this ran",))


def test_a_checkpoint_that_would_run_code_is_refused(tmp_path, capsys):
    path = tmp_path / "evil.pt"
    torch.save({"format": "nicag-checkpoint", "version": 1, "x": _Payload()}, path)
    with pytest.raises(CheckpointError, match="evil.pt is corrupt or not a nicag checkpoint"):
        load_checkpoint(path)
    inner = pickle.dumps(_Payload(), protocol=2)
    sealed = torch.frombuffer(bytearray(inner), dtype=torch.uint8)
    torch.save({"format": "nicag-checkpoint", "version": 2, "sha256": sha256_bytes(inner), "payload": sealed}, path)
    with pytest.raises(CheckpointError, match="evil.pt"):
        load_checkpoint(path)
    assert "this ran" not in capsys.readouterr().out
