"""Maths on a wrench matrix, robot-agnostic: capability sets, polygons, distribution.

Everything here takes plain arrays (a wrench matrix ``A`` and torque limits) or CasADi
functions and never imports :mod:`rppm_opt.models` or anything above it.

- :mod:`~rppm_opt.problems.limits`: torque limits in one normal form.
- :mod:`~rppm_opt.problems.capability`: the exact reachable wrench set (a zonotope), the
  capacity along a direction, force polygons, moment capacities, and LP / scaling-factor
  references.
- :mod:`~rppm_opt.problems.distribution`: torque distribution (non-redundant inverse,
  pseudo-inverse, exact min-max, regularised QP, the thesis's p-norm BFGS).
- :mod:`~rppm_opt.problems.linear`: the square inverse and the pseudo-inverse.
- :mod:`~rppm_opt.problems.minmax`: the min-max distribution in closed form on scalar data,
  with the tolerances the fused control cycle shares.
- :mod:`~rppm_opt.problems.distribution_solver`: the per-cycle, warm-started distribution
  solver.
- :mod:`~rppm_opt.problems.backends`: LP/QP back-ends (HiGHS, OSQP, Clarabel, DAQP, qpOASES,
  SciPy), registered by name.
- :mod:`~rppm_opt.problems.batch`: the capability of a stack of wrench matrices at once (the
  robot-agnostic part of a pose sweep) and a chunk runner.
- :mod:`~rppm_opt.problems.topp`: time-optimal path following with the torques as
  variables (an SOCP; with a voltage range, an NLP).
- :mod:`~rppm_opt.problems.reachability`: the same time-optimal problem by reachability on
  the capability set's facets (controllable sets and a greedy pass, no iterative solver).
- :mod:`~rppm_opt.problems.kernels`: the loops that do not vectorise, compiled by numba when
  it is installed and plain Python otherwise.
- :mod:`~rppm_opt.problems.ocp`: free-time point-to-point motion as a direct collocation
  OCP (IPOPT).
- ``_checks``: the input validation and the tolerances every problem shares.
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
