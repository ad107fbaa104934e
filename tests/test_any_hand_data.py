"""`nicag data make` stops early, with the commonest rejection reasons and what to check,
when a hand grasps none of the first objects."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import trimesh

import nicag
from nicag.data.errors import DatasetError

THREE = Path(__file__).parent / "fixtures" / "any_hand" / "three_finger.urdf"


@pytest.fixture(scope="module")
def three():
    return nicag.load_hand(THREE)


# ---- data make gives up on a hand that grasps nothing ---------------------------------------------
def test_data_make_stops_when_the_first_objects_give_nothing(three, tmp_path):
    from nicag.data.make import make_dataset
    from nicag.objects import GraspObject

    # boxes far wider than the hand: no candidate closes two fingers on them
    objects = [GraspObject(f"wide_{k}", trimesh.creation.box(extents=(0.4 + 0.01 * k, 0.4, 0.4))) for k in range(4)]
    said = []
    with pytest.raises(DatasetError) as error:
        make_dataset(tmp_path / "d", three, objects, objects_limit=4, grasps=2, min_grasps=1, workers=1,
                     progress=False, synthesizer="sample_and_close", synthesis={"max_attempts": 8}, log=said.append)
    message = str(error.value)
    assert "\n" not in message
    assert "hand 'three_finger' found no grasp on the first 3 objects (wide_0, wide_1, wide_2)" in message
    assert "most rejected for: " in message and "approach direction" in message and "joint limits" in message
    assert any(line.startswith("wide_0: skipped, 0 grasps") and "most rejected for" in line for line in said)
    manifest = json.loads((tmp_path / "d" / "manifest.json").read_text())
    assert [s["name"] for s in manifest["skipped"]] == ["wide_0", "wide_1", "wide_2"]  # the fourth never ran
    # an unchanged run again gives up at once, without synthesizing
    with pytest.raises(DatasetError, match="found no grasp on the first 3 objects"):
        make_dataset(tmp_path / "d", three, objects, objects_limit=4, grasps=2, min_grasps=1, workers=1,
                     progress=False, synthesizer="sample_and_close", synthesis={"max_attempts": 8})
    # and the check can be turned off
    dataset = make_dataset(tmp_path / "e", three, objects[:3], objects_limit=3, grasps=2, min_grasps=1, workers=1,
                           progress=False, synthesizer="sample_and_close", synthesis={"max_attempts": 2},
                           give_up_after_empty=0)
    assert len(dataset) == 0 and dataset.complete
