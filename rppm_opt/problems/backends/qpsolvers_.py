"""Back-ends through qpsolvers: OSQP, Clarabel, DAQP and HiGHS (one call, no warm start).

Each back-end gets the settings under which it is right on the min-max LP and the
regularised QP of :mod:`rppm_opt.problems.distribution`, not its defaults:

- OSQP (ADMM) stops at ``eps_abs = eps_rel = 1e-3`` by default, which on the min-max LP
  leaves the optimal ratio wrong in the fourth digit. rppm_opt asks for ``1e-10`` on both,
  solution polishing (an active-set refinement that lands on the exact vertex), and enough
  iterations to get there.
- Clarabel (interior point): gaps and feasibility tightened to ``1e-12``.
- HiGHS: primal/dual feasibility tightened to ``1e-10``.
- DAQP (dual active set): defaults are already exact at a vertex.
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as sp

from rppm_opt.errors import InvalidSettingError
from rppm_opt.problems.backends.base import (
    HIGHS_OPTIONS,
    BackendResult,
    QPProblem,
    quiet_stdout,
    violation,
)

__all__ = ["SETTINGS", "solve"]

#: Settings per back-end (see the module docstring for why).
SETTINGS: dict[str, dict[str, Any]] = {
    "osqp": {
        "eps_abs": 1e-10,
        "eps_rel": 1e-10,
        "polishing": True,
        "polish_refine_iter": 10,
        "max_iter": 200_000,
    },
    "clarabel": {
        "tol_gap_abs": 1e-12,
        "tol_gap_rel": 1e-12,
        "tol_feas": 1e-12,
        "tol_ktratio": 1e-10,
    },
    "highs": dict(HIGHS_OPTIONS),
    "daqp": {},
}

_SPARSE = {"osqp", "clarabel", "highs"}


def solve(name: str, problem: QPProblem, settings: dict[str, Any] | None = None) -> BackendResult:
    """Solve ``problem`` with the qpsolvers back-end ``name``.

    Args:
        name: One of ``SETTINGS``.
        problem: The QP or LP.
        settings: Back-end options; ``None`` uses :data:`SETTINGS` (``{}`` gives the
            back-end's own defaults).
    """
    if name == "highs":
        _silence_highs_banner()
    opts = SETTINGS[name] if settings is None else settings
    nx = problem.q.size
    P = problem.P if problem.P is not None else np.zeros((nx, nx))
    G, A = problem.G, problem.A
    if name in _SPARSE:
        P, G, A = sp.csc_matrix(P), sp.csc_matrix(G), sp.csc_matrix(A)
    qp = qpsolvers.Problem(P, problem.q, G, problem.h, A, problem.b, problem.lb, problem.ub)
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            # qpsolvers calls OSQP's solve() without raise_error; failures are read from
            # the solution's status here, so OSQP's notice about the default is noise
            warnings.filterwarnings(
                "ignore", "The default value of raise_error", PendingDeprecationWarning
            )
            sol = qpsolvers.solve_problem(qp, solver=name, **opts)
    except (TypeError, ValueError) as exc:
        if settings is not None:  # the caller's options: a named error, not a status
            raise InvalidSettingError(f"{name} rejects the settings {settings!r}: {exc}") from exc
        return BackendResult(None, False, name, time.perf_counter() - t0, message=str(exc))
    except Exception as exc:  # a back-end failure is a status, reported by the caller
        return BackendResult(None, False, name, time.perf_counter() - t0, message=str(exc))
    elapsed = time.perf_counter() - t0
    if not sol.found:
        return BackendResult(None, False, name, elapsed, _iterations(sol), "not found")
    why = violation(problem, sol.x)
    if why:
        return BackendResult(
            None, False, name, elapsed, _iterations(sol), f"reported success: {why}"
        )
    return BackendResult(sol.x, True, name, elapsed, _iterations(sol))


_BANNER_DONE = False


def _silence_highs_banner() -> None:
    """HiGHS prints its banner to the C-level stdout on the first ``Highs()`` of a process
    (before any option can turn it off), which breaks machine-readable output such as
    ``--json``. Make that first instance here, with file descriptor 1 pointed at
    ``/dev/null``; later instances print nothing.
    """
    global _BANNER_DONE
    if _BANNER_DONE:
        return
    _BANNER_DONE = True
    import highspy

    with quiet_stdout():
        highspy.Highs()


def _iterations(sol: qpsolvers.Solution) -> int | None:
    info = sol.extras.get("info") if isinstance(sol.extras, dict) else None
    for attr in ("iter", "iterations"):
        if info is not None and hasattr(info, attr):
            return int(getattr(info, attr))
    return None
