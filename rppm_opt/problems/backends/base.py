"""Problem and result types shared by every solver back-end.

A problem is data (as in mink/qpsolvers): building it and solving it are separate steps.

    minimise    1/2 x^T P x + q^T x
    subject to  G x <= h,  A x = b,  lb <= x <= ub

``P = None`` marks a linear program.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import sys
from dataclasses import dataclass

import numpy as np

from rppm_opt.problems import _checks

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


#: Relative tolerance of :func:`violation` (to the backward-error scale of each row): the
#: tolerance of every result check (``rppm_opt.problems._checks.CHECK_RTOL``).
CHECK_RTOL = _checks.CHECK_RTOL

#: HiGHS options of every LP solved with HiGHS here (the ``highs`` and ``scipy`` back-ends,
#: the capability LP references): primal and dual feasibility tighter than the 1e-7
#: defaults.
HIGHS_OPTIONS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}


def violation(problem: QPProblem, x: np.ndarray | None, rtol: float = CHECK_RTOL) -> str:
    """Why ``x`` is not a solution of ``problem``'s constraints (``""`` when it is).

    Every back-end's answer is checked here, not trusted: ``A x = b`` to ``rtol`` of
    ``|A| |x| + |b|`` (max norms), ``G x <= h`` and the bounds likewise. A back-end that
    reports success on an answer that fails (DAQP on subnormal wrenches, for one) is a
    failure.
    """
    if x is None:
        return "no solution"
    x = np.asarray(x, dtype=float)
    if x.shape != problem.q.shape or not np.isfinite(x).all():
        return f"solution of shape {x.shape} or not finite"
    xm = float(np.max(np.abs(x), initial=0.0))
    if problem.A is not None and problem.A.size:
        r = np.abs(problem.A @ x - problem.b)
        scale = np.max(np.abs(problem.A), axis=1) * xm + np.abs(problem.b)
        if np.any(r > rtol * scale):
            return f"equality residual {float(np.max(r)):.3g}"
    if problem.G is not None and problem.G.size:
        r = problem.G @ x - problem.h
        scale = np.max(np.abs(problem.G), axis=1) * xm + np.abs(problem.h)
        if np.any(r > rtol * scale):
            return f"inequality violated by {float(np.max(r)):.3g}"
    for bound, sign in ((problem.lb, -1.0), (problem.ub, 1.0)):
        if bound is not None:
            b = np.where(np.isfinite(bound), bound, 0.0)
            r = np.where(np.isfinite(bound), sign * (x - b), -np.inf)
            if np.any(r > rtol * (xm + np.abs(b))):
                return f"bound violated by {float(np.max(r)):.3g}"
    return ""


@contextlib.contextmanager
def quiet_stdout():
    """Send stdout (file descriptor 1 and ``sys.stdout``) to nowhere for the block.

    HiGHS and qpOASES print banners that no option turns off; machine-readable output
    (``--json``) must not carry them.
    """
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null, contextlib.redirect_stdout(io.StringIO()):
            os.dup2(null.fileno(), 1)  # C libraries write to fd 1, CasADi to sys.stdout
            yield
    finally:
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None).fflush(None)  # C stdio buffers, written while fd 1 is null
        os.dup2(saved, 1)
        os.close(saved)
