"""Validation of the arrays every problem takes: wrench matrices, wrenches, directions."""

from __future__ import annotations

from typing import Any

import numpy as np

from rppm_opt.errors import NonFiniteInputError, ShapeError

#: Relative singular-value threshold below which a wrench matrix counts as rank deficient.
RANK_RTOL = 1e-12


def wrench_matrix(A: Any) -> np.ndarray:
    """``A`` as a float ``(m, n)`` array with ``m`` in {2, 3}, finite.

    Raises:
        ShapeError: Not two-dimensional, or not 2 or 3 rows, or no column.
        NonFiniteInputError: A NaN or infinite entry (its row and column are named).
    """
    arr = np.asarray(A, dtype=float)
    if arr.ndim != 2 or arr.shape[0] not in (2, 3) or arr.shape[1] < 1:
        raise ShapeError(
            "a wrench matrix must have shape (3, n) (rows fx, fy, mz) or (2, n) (fx, fy), "
            f"got {arr.shape}"
        )
    bad = ~np.isfinite(arr)
    if bad.any():
        r, c = (int(v) for v in np.argwhere(bad)[0])
        raise NonFiniteInputError(f"wrench matrix entry ({r}, {c}) is {arr[r, c]}")
    return arr


def vector(v: Any, m: int, what: str) -> np.ndarray:
    """``v`` as a finite float vector of length ``m``; ``what`` names it in errors."""
    arr = np.asarray(v, dtype=float)
    if arr.shape != (m,):
        raise ShapeError(f"{what} must have {m} components, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise NonFiniteInputError(f"{what} is not finite: {arr.tolist()}")
    return arr


def rank(A: np.ndarray) -> int:
    """Numerical rank of ``A`` (singular values above ``RANK_RTOL`` times the largest)."""
    if A.size == 0:
        return 0
    sv = np.linalg.svd(A, compute_uv=False)
    if sv[0] == 0.0:
        return 0
    return int(np.sum(sv > RANK_RTOL * sv[0]))
