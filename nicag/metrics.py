"""Continual-learning metrics over a loss matrix R (the paper's Average Loss, Eq. 8, Eq. 9).

R is an n x n array-like with R[i][j] the test loss on experience j after training
through experience i (0-based here; the paper numbers experiences from 1). Only the lower
triangle j <= i is read: the entries above the diagonal (experiences not yet seen) may be
NaN or anything, and are never used.

- `average_losses`: L_i = mean over j <= i of R[i][j], the paper's Average Loss after
  experience i.
- `mean_average_loss`: Eq. 8, mAL = mean over i of L_i.
- `forgetting_curve`: 0 at i = 0, max(L_i - L_{i-1}, 0) at i >= 1.
- `average_forgetting`: Eq. 9, F = mean over i = 1..n-1 of max(L_i - L_{i-1}, 0).
- `experience_forgetting`: per experience j, R[n-1][j] - min over i >= j of R[i][j].
- `summarize`: all of them, plain Python values.

Eq. 9 as printed in the paper reads min(L_i - L_{i-1}, 0), which can never be positive,
yet the paper's Table 2 reports positive forgetting. It is therefore read as
max(L_i - L_{i-1}, 0): the average rise of the average loss from one experience to the
next, 0 where the average loss fell. (The paper sums over i = 2..n in its 1-based
numbering, which is i = 1..n-1 here.)

Pure numpy: importing this module does not load torch.
"""

from __future__ import annotations

import numpy as np

from nicag.errors import InputError

__all__ = [
    "as_loss_matrix",
    "average_losses",
    "mean_average_loss",
    "forgetting_curve",
    "average_forgetting",
    "experience_forgetting",
    "summarize",
]


def as_loss_matrix(R) -> np.ndarray:
    """R as a float64 (n, n) numpy array (a copy), checked.

    Raises `InputError` naming the problem when R is empty, is not a square matrix, does
    not convert to floats, or has a NaN or inf in its lower triangle j <= i (naming the
    first such entry in row order, e.g. "R[3][1] is nan"). Entries above the diagonal are
    kept as given and never checked.
    """
    try:
        matrix = np.array(R, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise InputError(f"R must be an (n, n) matrix of numbers: {error}") from None
    if matrix.size == 0:
        raise InputError(f"R is empty (shape {matrix.shape}): it needs at least one experience")
    if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1]:
        raise InputError(f"R must be a square (n, n) matrix, got shape {matrix.shape}")
    lower = np.tril(np.ones(matrix.shape, dtype=bool))
    bad = np.argwhere(lower & ~np.isfinite(matrix))
    if len(bad):
        i, j = (int(k) for k in bad[0])
        more = f"; {len(bad) - 1} more entries with j <= i are not finite" if len(bad) > 1 else ""
        raise InputError(f"R[{i}][{j}] is {float(matrix[i, j])}: entries with j <= i must be finite{more}")
    return matrix


def _lower(matrix: np.ndarray) -> np.ndarray:
    """The matrix with every entry above the diagonal replaced by 0."""
    return np.where(np.tril(np.ones(matrix.shape, dtype=bool)), matrix, 0.0)


def average_losses(R) -> np.ndarray:
    """The Average Loss after each experience, shape (n,):

        L_i = (1 / (i + 1)) * sum_{j=0..i} R[i][j]

    the mean test loss over every experience seen so far.
    """
    matrix = as_loss_matrix(R)
    n = len(matrix)
    return _lower(matrix).sum(axis=1) / np.arange(1, n + 1, dtype=np.float64)


def mean_average_loss(R) -> float:
    """Eq. 8, the mean Average Loss:

        mAL = (1 / n) * sum_{i=0..n-1} L_i
    """
    return float(average_losses(R).mean())


def forgetting_curve(R) -> np.ndarray:
    """The rise of the Average Loss at each experience, shape (n,):

        f_0 = 0                             (nothing to forget yet)
        f_i = max(L_i - L_{i-1}, 0)         for i >= 1

    never negative; Eq. 9's terms (see the module docstring for the max reading).
    """
    losses = average_losses(R)
    curve = np.zeros_like(losses)
    curve[1:] = np.maximum(np.diff(losses), 0.0)
    return curve + 0.0  # no -0.0


def average_forgetting(R) -> float:
    """Eq. 9, read with max (the paper prints min; see the module docstring):

        F = (1 / (n - 1)) * sum_{i=1..n-1} max(L_i - L_{i-1}, 0)

    (i = 2..n in the paper's 1-based numbering); 0.0 when n == 1. Never negative.
    """
    curve = forgetting_curve(R)
    if len(curve) == 1:
        return 0.0
    return float(curve[1:].mean())


def experience_forgetting(R) -> np.ndarray:
    """How much of each experience has been forgotten by the end, shape (n,):

        phi_j = R[n-1][j] - min_{i=j..n-1} R[i][j]

    the final loss on experience j above the best (lowest) loss it ever had once learned
    (the largest-gain reading). Never negative, since the minimum includes i = n-1; the
    last entry is 0.
    """
    matrix = as_loss_matrix(R)
    n = len(matrix)
    best = np.array([matrix[j:, j].min() for j in range(n)])
    return (matrix[n - 1] - best) + 0.0  # no -0.0


def summarize(R) -> dict:
    """Every metric of R as plain Python values (JSON-ready):

    {"average_losses": [L_0, ..., L_{n-1}], "mean_average_loss": mAL,
     "average_forgetting": F, "forgetting_curve": [f_0, ..., f_{n-1}],
     "experience_forgetting": [phi_0, ..., phi_{n-1}], "final_average_loss": L_{n-1}}
    """
    matrix = as_loss_matrix(R)
    losses = average_losses(matrix)
    return {
        "average_losses": [float(v) for v in losses],
        "mean_average_loss": mean_average_loss(matrix),
        "average_forgetting": average_forgetting(matrix),
        "forgetting_curve": [float(v) for v in forgetting_curve(matrix)],
        "experience_forgetting": [float(v) for v in experience_forgetting(matrix)],
        "final_average_loss": float(losses[-1]),
    }
