"""Solver back-ends for the distribution problems, registered by name.

As in qpsolvers, each back-end lives in its own module and is registered behind
``try/except ImportError``: a missing package removes that option instead of breaking the
import. :data:`BACKENDS` maps a name to ``solve(problem) -> BackendResult``.

========== ============================ ======= ===========
name       package                      LP/QP   warm start
========== ============================ ======= ===========
highs      qpsolvers -> highspy         LP, QP  no
osqp       qpsolvers -> osqp            LP, QP  no (here)
clarabel   qpsolvers -> clarabel        LP, QP  no
daqp       qpsolvers -> daqp            LP, QP  no (here)
scipy      scipy.optimize.linprog       LP      no
qpoases    casadi.conic                 LP, QP  no (here)
========== ============================ ======= ===========

The per-cycle :class:`~rppm_opt.problems.distribution_solver.DistributionSolver` keeps its own
warm-started workspaces.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

from rppm_opt.problems.backends.base import BackendResult, QPProblem

__all__ = ["BACKENDS", "BackendResult", "QPProblem", "available_backends"]

BACKENDS: dict[str, Callable[[QPProblem], BackendResult]] = {}

try:
    from rppm_opt.problems.backends import qpsolvers_

    for _name in ("highs", "osqp", "clarabel", "daqp"):
        try:
            __import__({"highs": "highspy"}.get(_name, _name))
        except ImportError:
            continue
        BACKENDS[_name] = partial(qpsolvers_.solve, _name)
except ImportError:
    pass

try:
    from rppm_opt.problems.backends import scipy_

    BACKENDS["scipy"] = scipy_.solve
except ImportError:
    pass

try:
    from rppm_opt.problems.backends import casadi_

    BACKENDS["qpoases"] = casadi_.solve
except ImportError:
    pass


def available_backends() -> tuple[str, ...]:
    """Names of the registered back-ends."""
    return tuple(BACKENDS)
