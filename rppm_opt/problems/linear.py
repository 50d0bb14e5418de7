"""Linear torque solutions: the square inverse and the pseudo-inverse (thesis section 5.3).

Non-redundant layouts have a square wrench matrix and a unique torque for every wrench,
``tau = A^-1 w``. Redundant ones have infinitely many; the pseudo-inverse picks the
least-squares (least Euclidean norm) one, ``tau = A^+ w``, which carries no internal force
but ignores the limits, so it is not the true capability.
"""

from __future__ import annotations

import numpy as np

from rppm_opt.errors import RankDeficientError, ShapeError
from rppm_opt.problems import _checks

__all__ = ["nonredundant_torques", "pinv_torques"]


def nonredundant_torques(A: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """``A^-1 wrench`` for a square, full-rank wrench matrix.

    Raises:
        ShapeError: ``A`` is not square (use ``pinv_torques`` for a redundant layout).
        RankDeficientError: ``A`` is singular.
    """
    A = _checks.wrench_matrix(A)
    m, n = A.shape
    wrench = _checks.vector(wrench, m, "wrench")
    if m != n:
        raise ShapeError(
            f"the non-redundant inverse needs a square wrench matrix, got {m}x{n}; "
            "use the pseudo-inverse or min-max for a redundant layout"
        )
    if _checks.rank(A) < m:
        raise RankDeficientError(f"the {m}x{n} wrench matrix is singular")
    return np.linalg.solve(A, wrench)


def pinv_torques(A: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """Least-norm torques ``A^+ wrench`` for a full-row-rank wrench matrix.

    Raises:
        RankDeficientError: ``A`` has rank below its number of rows.
    """
    A = _checks.wrench_matrix(A)
    m, n = A.shape
    wrench = _checks.vector(wrench, m, "wrench")
    r = _checks.rank(A)
    if r < m:
        raise RankDeficientError(f"the {m}x{n} wrench matrix has rank {r} < {m}")
    return np.linalg.lstsq(A, wrench, rcond=None)[0]
