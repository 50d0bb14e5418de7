"""Back-end ``"scipy"``: ``scipy.optimize.linprog`` with HiGHS (LPs only, no warm start)."""

from __future__ import annotations

import time

from scipy.optimize import linprog

from rppm_opt.errors import InvalidSettingError
from rppm_opt.problems.backends.base import HIGHS_OPTIONS, BackendResult, QPProblem, violation

__all__ = ["solve"]


def solve(problem: QPProblem) -> BackendResult:
    """Solve the LP ``problem`` (``problem.P`` must be ``None``)."""
    if not problem.is_lp:
        raise InvalidSettingError("the 'scipy' back-end (linprog) solves linear programs only")
    nx = problem.q.size
    lb = [None] * nx if problem.lb is None else problem.lb
    ub = [None] * nx if problem.ub is None else problem.ub
    t0 = time.perf_counter()
    res = linprog(
        problem.q,
        A_ub=problem.G,
        b_ub=problem.h,
        A_eq=problem.A,
        b_eq=problem.b,
        bounds=list(zip(lb, ub, strict=True)),
        method="highs",
        options=HIGHS_OPTIONS,
    )
    elapsed = time.perf_counter() - t0
    why = violation(problem, res.x) if res.status == 0 else str(res.message)
    found = not why
    return BackendResult(res.x if found else None, found, "scipy", elapsed, res.nit, why)
