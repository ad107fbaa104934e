"""nicag.metrics: Average Loss, mAL (Eq. 8) and forgetting (Eq. 9, read with max) over
a loss matrix, checked against values worked out by hand."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from nicag.errors import InputError
from nicag.metrics import (
    as_loss_matrix,
    average_forgetting,
    average_losses,
    experience_forgetting,
    forgetting_curve,
    mean_average_loss,
    summarize,
)

NAN = float("nan")

# R[i][j]: loss on experience j after training through experience i; NaN above the diagonal.
R3 = [
    [1.0, NAN, NAN],
    [2.0, 0.5, NAN],
    [3.0, 1.0, 0.5],
]
# L_0 = 1.0 / 1                   = 1.0
# L_1 = (2.0 + 0.5) / 2           = 1.25
# L_2 = (3.0 + 1.0 + 0.5) / 3     = 1.5
# mAL = (1.0 + 1.25 + 1.5) / 3    = 3.75 / 3 = 1.25
# curve = [0, max(1.25 - 1.0, 0), max(1.5 - 1.25, 0)] = [0, 0.25, 0.25]
# F = (0.25 + 0.25) / 2           = 0.25
# experience forgetting:
#   j=0: R[2][0] - min(1.0, 2.0, 3.0) = 3.0 - 1.0 = 2.0
#   j=1: R[2][1] - min(0.5, 1.0)      = 1.0 - 0.5 = 0.5
#   j=2: R[2][2] - min(0.5)           = 0.0

R4 = [
    [4.0, NAN, NAN, NAN],
    [3.0, 2.0, NAN, NAN],
    [1.0, 1.0, 1.0, NAN],
    [2.0, 3.0, 1.0, 2.0],
]
# L_0 = 4.0 / 1                   = 4.0
# L_1 = (3.0 + 2.0) / 2           = 2.5
# L_2 = (1.0 + 1.0 + 1.0) / 3     = 1.0
# L_3 = (2.0 + 3.0 + 1.0 + 2.0)/4 = 2.0
# mAL = (4.0 + 2.5 + 1.0 + 2.0)/4 = 9.5 / 4 = 2.375
# differences L_i - L_{i-1}: -1.5, -1.5, +1.0
# curve = [0, max(-1.5, 0), max(-1.5, 0), max(1.0, 0)] = [0, 0, 0, 1.0]
# F = (0 + 0 + 1.0) / 3           = 1/3
#   (the printed min reading would give (-1.5 - 1.5 + 0) / 3 = -1.0, a negative forgetting)
# experience forgetting:
#   j=0: R[3][0] - min(4.0, 3.0, 1.0, 2.0) = 2.0 - 1.0 = 1.0
#   j=1: R[3][1] - min(2.0, 1.0, 3.0)      = 3.0 - 1.0 = 2.0
#   j=2: R[3][2] - min(1.0, 1.0)           = 1.0 - 1.0 = 0.0
#   j=3: R[3][3] - min(2.0)                = 0.0


def test_hand_computed_3x3():
    np.testing.assert_allclose(average_losses(R3), [1.0, 1.25, 1.5])
    assert mean_average_loss(R3) == pytest.approx(1.25)
    np.testing.assert_allclose(forgetting_curve(R3), [0.0, 0.25, 0.25])
    assert average_forgetting(R3) == pytest.approx(0.25)
    np.testing.assert_allclose(experience_forgetting(R3), [2.0, 0.5, 0.0])


def test_hand_computed_4x4():
    np.testing.assert_allclose(average_losses(R4), [4.0, 2.5, 1.0, 2.0])
    assert mean_average_loss(R4) == pytest.approx(2.375)
    np.testing.assert_allclose(forgetting_curve(R4), [0.0, 0.0, 0.0, 1.0])
    assert average_forgetting(R4) == pytest.approx(1.0 / 3.0)
    np.testing.assert_allclose(experience_forgetting(R4), [1.0, 2.0, 0.0, 0.0])


def test_summarize_4x4():
    summary = summarize(R4)
    assert set(summary) == {"average_losses", "mean_average_loss", "average_forgetting",
                            "forgetting_curve", "experience_forgetting", "final_average_loss"}
    assert summary["average_losses"] == pytest.approx([4.0, 2.5, 1.0, 2.0])
    assert summary["mean_average_loss"] == pytest.approx(2.375)
    assert summary["average_forgetting"] == pytest.approx(1.0 / 3.0)
    assert summary["forgetting_curve"] == pytest.approx([0.0, 0.0, 0.0, 1.0])
    assert summary["experience_forgetting"] == pytest.approx([1.0, 2.0, 0.0, 0.0])
    assert summary["final_average_loss"] == pytest.approx(2.0)  # L_3
    for key in ("average_losses", "forgetting_curve", "experience_forgetting"):
        assert isinstance(summary[key], list) and all(type(v) is float for v in summary[key])
    for key in ("mean_average_loss", "average_forgetting", "final_average_loss"):
        assert type(summary[key]) is float
    json.dumps(summary, allow_nan=False)  # plain, finite values


@pytest.mark.parametrize("upper", [NAN, float("inf"), -7.0, 1e300])
def test_entries_above_the_diagonal_are_ignored(upper):
    matrix = np.array(R3)
    matrix[np.triu_indices(3, k=1)] = upper
    assert summarize(matrix) == summarize(np.tril(np.nan_to_num(np.array(R3))))
    assert summarize(matrix) == summarize(R3)


def test_as_loss_matrix_gives_a_float64_copy():
    given = np.array([[1, 0], [2, 3]], dtype=np.int64)
    matrix = as_loss_matrix(given)
    assert matrix.dtype == np.float64 and matrix.shape == (2, 2)
    matrix[1, 0] = 99.0
    assert given[1, 0] == 2
    assert as_loss_matrix(((1.0, NAN), (2.0, 3.0))).shape == (2, 2)  # any array-like


@pytest.mark.parametrize("value, text", [(NAN, "nan"), (float("inf"), "inf"), (float("-inf"), "-inf")])
@pytest.mark.parametrize("i, j", [(3, 1), (0, 0), (2, 2), (3, 0)])
def test_a_non_finite_entry_in_the_lower_triangle_is_named(i, j, value, text):
    matrix = np.array(R4)
    matrix[i, j] = value
    for function in (as_loss_matrix, average_losses, mean_average_loss, forgetting_curve,
                     average_forgetting, experience_forgetting, summarize):
        with pytest.raises(InputError, match=rf"R\[{i}\]\[{j}\] is {text}\b"):
            function(matrix)


def test_the_first_of_several_bad_entries_is_named():
    matrix = np.array(R4)
    matrix[3, 1] = NAN
    matrix[2, 0] = float("inf")
    with pytest.raises(InputError, match=r"R\[2\]\[0\] is inf.*1 more"):
        as_loss_matrix(matrix)


@pytest.mark.parametrize("bad, text", [
    ([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], r"square .*\(2, 3\)"),
    ([1.0, 2.0], r"square .*\(2,\)"),
    (np.ones((2, 2, 2)), r"square .*\(2, 2, 2\)"),
    (3.0, r"square .*\(\)"),
    ([], "empty"),
    ([[]], "empty"),
    (np.zeros((0, 0)), "empty"),
    ([[1.0], [2.0, 3.0]], "matrix of numbers"),
    ([["a", "b"], ["c", "d"]], "matrix of numbers"),
])
def test_bad_shapes_raise_input_error(bad, text):
    for function in (as_loss_matrix, average_losses, mean_average_loss, forgetting_curve,
                     average_forgetting, experience_forgetting, summarize):
        with pytest.raises(InputError, match=text):
            function(bad)


def test_one_experience():
    # L_0 = 0.7, mAL = 0.7, nothing to forget: F = 0.0, curve [0], experience forgetting [0]
    assert average_losses([[0.7]]).tolist() == [0.7]
    assert mean_average_loss([[0.7]]) == 0.7
    assert average_forgetting([[0.7]]) == 0.0
    assert forgetting_curve([[0.7]]).tolist() == [0.0]
    assert experience_forgetting([[0.7]]).tolist() == [0.0]
    assert summarize([[0.7]]) == {
        "average_losses": [0.7], "mean_average_loss": 0.7, "average_forgetting": 0.0,
        "forgetting_curve": [0.0], "experience_forgetting": [0.0], "final_average_loss": 0.7,
    }


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8, 13])
def test_forgetting_is_never_negative(n):
    rng = np.random.default_rng(n)
    for _ in range(50):
        matrix = np.tril(rng.uniform(0.0, 10.0, size=(n, n))) + np.triu(np.full((n, n), NAN), k=1)
        curve = forgetting_curve(matrix)
        assert curve[0] == 0.0 and (curve >= 0).all()
        assert average_forgetting(matrix) >= 0.0
        per_experience = experience_forgetting(matrix)
        assert (per_experience >= 0).all() and per_experience[-1] == 0.0
        assert not np.signbit(curve).any() and not np.signbit(per_experience).any()  # no -0.0


def test_a_falling_average_loss_forgets_nothing():
    # L = [3.0, 2.0, 1.0]: every difference is negative, so every term is max(., 0) = 0
    matrix = [[3.0, NAN, NAN], [2.0, 2.0, NAN], [1.0, 1.0, 1.0]]
    np.testing.assert_allclose(average_losses(matrix), [3.0, 2.0, 1.0])
    assert forgetting_curve(matrix).tolist() == [0.0, 0.0, 0.0]
    assert average_forgetting(matrix) == 0.0


def test_experience_forgetting_measures_from_the_best_loss_not_the_first():
    # Experience 0's loss drops, then rises: 2.0, 1.0, 0.5, then 1.5.
    # Largest gain: R[3][0] - min(2.0, 1.0, 0.5, 1.5) = 1.5 - 0.5 = 1.0
    # (first minus last, 1.5 - 2.0 = -0.5, would call it negative forgetting).
    # Experience 1: 1.0, 0.25, 0.75 -> 0.75 - 0.25 = 0.5.
    # Experience 2: 0.5, 0.5       -> 0.5 - 0.5  = 0.0.  Experience 3: 0.0 by definition.
    matrix = [
        [2.0, NAN, NAN, NAN],
        [1.0, 1.0, NAN, NAN],
        [0.5, 0.25, 0.5, NAN],
        [1.5, 0.75, 0.5, 0.25],
    ]
    np.testing.assert_allclose(experience_forgetting(matrix), [1.0, 0.5, 0.0, 0.0])
    # A loss that only falls forgets nothing.
    assert experience_forgetting([[2.0, NAN], [1.0, 1.0]]).tolist() == [0.0, 0.0]


def test_metrics_does_not_import_torch():
    code = "import sys, nicag.metrics; sys.exit(1 if 'torch' in sys.modules else 0)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_mean_average_loss_is_a_float():
    value = mean_average_loss(np.array([[1.0, 0.0], [3.0, 1.0]]))  # L = [1.0, 2.0], mAL = 1.5
    assert type(value) is float and math.isclose(value, 1.5)
