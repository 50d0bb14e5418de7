"""rppm_opt: force capability, optimal torque distribution and control of the RPPM.

The Reconfigurable Planar Parallel Manipulator reconfigures into a 5-bar, 6-bar or 8-bar
with any shoulder or elbow actuated. This package models it symbolically with CasADi
(:mod:`rppm_opt.models`), computes exact force capability and optimal joint torques on any
wrench matrix (:mod:`rppm_opt.problems`) and runs the machine, simulated by default
(:mod:`rppm_opt.runtime`).
"""

from rppm_opt.errors import RPPMError
from rppm_opt.models import PRESETS, RPPM, Geometry, Pose
from rppm_opt.models import dynamics as _dynamics
from rppm_opt.problems import (
    DistributionSolver,
    capacity,
    distribute,
    force_polygon,
    max_moment,
    moment_capacity,
    wrench_zonotope,
)
from rppm_opt.problems import Status as _Status
from rppm_opt.problems import torque_limits as _torque_limits

# the one place models meet problems: inverse dynamics distributes through problems
_dynamics.use_distribution(distribute, _torque_limits, _Status.INFEASIBLE)

__version__ = "0.1.0"

__all__ = [
    "PRESETS",
    "RPPM",
    "DistributionSolver",
    "Geometry",
    "Pose",
    "RPPMError",
    "__version__",
    "capacity",
    "distribute",
    "force_polygon",
    "max_moment",
    "moment_capacity",
    "wrench_zonotope",
]
