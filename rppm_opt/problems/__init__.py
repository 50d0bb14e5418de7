"""Maths on a wrench matrix, robot-agnostic: capability sets, polygons, distribution.

Everything here takes plain arrays (a wrench matrix ``A`` and torque limits) and never
imports :mod:`rppm_opt.models` or :mod:`rppm_opt.runtime`.

- :mod:`~rppm_opt.problems.limits`: torque limits in one normal form.
- :mod:`~rppm_opt.problems.capability`: the exact reachable wrench set (a zonotope), the
  capacity along a direction, force polygons, moment capacities, and LP / scaling-factor
  references.
- :mod:`~rppm_opt.problems.distribution`: torque distribution (non-redundant inverse,
  pseudo-inverse, exact min-max, regularised QP, the thesis's p-norm BFGS).
- :mod:`~rppm_opt.problems.distribution_solver`: the per-cycle, warm-started distribution solver.
- :mod:`~rppm_opt.problems.backends`: LP/QP back-ends (HiGHS, OSQP, Clarabel, DAQP, qpOASES).
"""

from rppm_opt.problems.backends import available_backends
from rppm_opt.problems.capability import (
    ForcePolygon,
    MomentRange,
    PolygonLP,
    WrenchZonotope,
    capacity,
    capacity_lp,
    capacity_scaling,
    force_polygon,
    max_moment,
    moment_capacity,
    polygon_lp,
    ray_lp,
    worst_force,
    wrench_zonotope,
)
from rppm_opt.problems.distribution import (
    METHODS,
    Distribution,
    Status,
    distribute,
    pnorm_bfgs,
)
from rppm_opt.problems.distribution_solver import DistributionSolver
from rppm_opt.problems.limits import TorqueLimits, torque_limits

__all__ = [
    "METHODS",
    "Distribution",
    "DistributionSolver",
    "ForcePolygon",
    "MomentRange",
    "PolygonLP",
    "Status",
    "TorqueLimits",
    "WrenchZonotope",
    "available_backends",
    "capacity",
    "capacity_lp",
    "capacity_scaling",
    "distribute",
    "force_polygon",
    "max_moment",
    "moment_capacity",
    "pnorm_bfgs",
    "polygon_lp",
    "ray_lp",
    "torque_limits",
    "worst_force",
    "wrench_zonotope",
]
