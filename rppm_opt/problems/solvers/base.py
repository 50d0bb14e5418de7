"""Problem and result types shared by every solver back-end.

A problem is data (as in mink/qpsolvers): building it and solving it are separate steps.

    minimise    1/2 x^T P x + q^T x
    subject to  G x <= h,  A x = b,  lb <= x <= ub

``P = None`` marks a linear program.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["BackendResult", "QPProblem"]


@dataclass(frozen=True, eq=False)
class QPProblem:
    """A dense QP (or LP when ``P`` is ``None``) in the form of the module docstring."""

    P: np.ndarray | None
    q: np.ndarray
    G: np.ndarray
    h: np.ndarray
    A: np.ndarray
    b: np.ndarray
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None

    @property
    def is_lp(self) -> bool:
        """True when there is no quadratic term."""
        return self.P is None


@dataclass(frozen=True, eq=False)
class BackendResult:
    """What a back-end returns.

    Attributes:
        x: The primal solution, or ``None`` if the back-end found none.
        found: The back-end reports success.
        backend: Name of the back-end.
        solve_time: Wall time of the call, seconds (building included).
        iterations: Iterations reported by the back-end, ``None`` if it does not say.
        message: The back-end's status text.
    """

    x: np.ndarray | None
    found: bool
    backend: str
    solve_time: float
    iterations: int | None = None
    message: str = ""
