"""Back-end ``"qpoases"``: qpOASES through ``casadi.conic`` (dense active set).

The conic interface is built for one (dense) sparsity pattern and cached per problem size,
so qpOASES prints its banner once per size rather than on every call. No warm start here
(each call is a one-shot solve).
"""

from __future__ import annotations

import time
from functools import lru_cache

import casadi as ca
import numpy as np

from rppm_opt.problems.backends.base import BackendResult, QPProblem, quiet_stdout, violation

__all__ = ["solve"]

_OPTIONS = {"printLevel": "none", "error_on_fail": False, "terminationTolerance": 1e-12}


@lru_cache(maxsize=16)
def _conic(nx: int, nc: int) -> ca.Function:
    with quiet_stdout():  # qpOASES prints its banner to the C-level stdout when built
        return ca.conic(
            "rppm_qpoases",
            "qpoases",
            {"h": ca.Sparsity.dense(nx, nx), "a": ca.Sparsity.dense(nc, nx)},
            dict(_OPTIONS),
        )


def solve(problem: QPProblem) -> BackendResult:
    """Solve ``problem`` with qpOASES (an LP is passed with a zero Hessian)."""
    nx = problem.q.size
    H = np.zeros((nx, nx)) if problem.P is None else problem.P
    C = np.vstack([problem.G, problem.A])
    lba = np.concatenate([np.full(problem.h.size, -np.inf), problem.b])
    uba = np.concatenate([problem.h, problem.b])
    lbx = np.full(nx, -np.inf) if problem.lb is None else problem.lb
    ubx = np.full(nx, np.inf) if problem.ub is None else problem.ub
    t0 = time.perf_counter()
    solver = _conic(nx, C.shape[0])
    with quiet_stdout():  # and on its first solve
        res = solver(h=H, g=problem.q, a=C, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
    stats = solver.stats()
    elapsed = time.perf_counter() - t0
    x = np.asarray(res["x"]).reshape(-1)
    why = violation(problem, x) if stats.get("success", False) else "not solved"
    found = not why
    return BackendResult(
        x if found else None,
        found,
        "qpoases",
        elapsed,
        stats.get("iter_count"),
        f"{stats.get('return_status', '')} {why}".strip(),
    )
