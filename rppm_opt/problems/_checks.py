"""Validation of what every problem takes: wrench matrices, wrenches, directions, settings.

Also the tolerances every problem's checks share: :data:`RANK_RTOL` (the rank of a wrench
matrix) and :data:`CHECK_RTOL` (the checks on every result: wrench residual, limits, a
back-end's constraints), stated here once.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rppm_opt.errors import InvalidSettingError, NonFiniteInputError, NotNumericError, ShapeError

#: Relative singular-value threshold below which a wrench matrix counts as rank deficient.
RANK_RTOL = 1e-12

#: Relative tolerance of the checks on every result: the wrench residual and the limits of
#: a distribution (:mod:`rppm_opt.problems.distribution`), a back-end's constraints
#: (:func:`rppm_opt.problems.backends.base.violation`), the ratio of a warm facet.
CHECK_RTOL = 1e-9


def _short(value: Any, limit: int = 120) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def as_float_array(value: Any, what: str) -> np.ndarray:
    """``value`` as a float array; a string, ragged list, None or object is a named error.

    Raises:
        NotNumericError: ``value`` is not a rectangular array of real numbers.
    """
    if isinstance(value, np.ndarray) and value.dtype.kind in "fiub":
        return value.astype(float, copy=False)
    if isinstance(value, (str, bytes)) or value is None:
        raise NotNumericError(f"{what} must be numbers, got {_short(value)}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise NotNumericError(
            f"{what} must be a rectangular array of real numbers, got {_short(value)}"
        ) from exc
    return arr


def wrench_matrix(A: Any) -> np.ndarray:
    """``A`` as a float ``(m, n)`` array with ``m`` in {2, 3}, finite.

    Raises:
        NotNumericError: Not numbers (a string, a ragged list).
        ShapeError: Not two-dimensional, or not 2 or 3 rows, or no column.
        NonFiniteInputError: A NaN or infinite entry (its row and column are named).
    """
    arr = as_float_array(A, "the wrench matrix")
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
    """``v`` as a finite float vector of length ``m``; ``what`` names it in errors.

    Raises:
        NotNumericError: Not numbers (a string, None, a ragged list).
        ShapeError: Not ``m`` components.
        NonFiniteInputError: A NaN or infinite component.
    """
    arr = as_float_array(v, what)
    if arr.shape != (m,):
        raise ShapeError(f"{what} must have {m} components, got shape {arr.shape}: {_short(v)}")
    if not np.isfinite(arr).all():
        raise NonFiniteInputError(f"{what} is not finite: {arr.tolist()}")
    return arr


def scalar(value: Any, what: str) -> float:
    """``value`` as one finite float; ``what`` names it in errors.

    Raises:
        NotNumericError: Not a number (a string, None, a ragged list).
        ShapeError: More than one number.
        NonFiniteInputError: NaN or infinite.
    """
    arr = as_float_array(value, what)
    if arr.shape != ():
        raise ShapeError(f"{what} must be one number, got shape {arr.shape}: {_short(value)}")
    x = float(arr)
    if not math.isfinite(x):
        raise NonFiniteInputError(f"{what} is not finite: {x}")
    return x


def setting(value: Any, what: str, *, low: float = 0.0, strict: bool = True) -> float:
    """A real setting above ``low`` (or at least ``low`` with ``strict=False``), finite.

    Raises:
        InvalidSettingError: Not a real number, NaN, infinite or out of range; quotes it.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidSettingError(f"{what} must be a real number, got {_short(value)}")
    x = float(value)
    if not math.isfinite(x) or (x <= low if strict else x < low):
        bound = f"> {low}" if strict else f">= {low}"
        raise InvalidSettingError(f"{what} must be finite and {bound}, got {x}")
    return x


def count(value: Any, what: str, *, low: int = 1) -> int:
    """An integer setting of at least ``low``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise InvalidSettingError(f"{what} must be an integer >= {low}, got {_short(value)}")
    return int(value)


def rank(A: np.ndarray) -> int:
    """Numerical rank of ``A`` (singular values above ``RANK_RTOL`` times the largest)."""
    if A.size == 0:
        return 0
    sv = np.linalg.svd(A, compute_uv=False)
    if sv[0] == 0.0:
        return 0
    return int(np.sum(sv > RANK_RTOL * sv[0]))
