"""rppm_opt: force capability, optimal torque distribution and control of the RPPM.

The Reconfigurable Planar Parallel Manipulator reconfigures into a 5-bar, 6-bar or 8-bar
with any shoulder or elbow actuated. The packages, lowest layer first (a package imports
only from those above it in this list):

- :mod:`rppm_opt.errors`: the one root error, :class:`~rppm_opt.errors.RPPMError`, and its
  subclasses.
- :mod:`rppm_opt.models`: the machine as CasADi functions: geometry, layouts, kinematics,
  screws and the wrench matrix, joint limits, drives, mass parameters and dynamics.
- :mod:`rppm_opt.problems`: robot-agnostic maths on wrench matrices: exact force
  capability, torque distribution and the per-cycle solver, solver back-ends, batched
  evaluation, time-optimal and point-to-point optimal control (it never imports
  :mod:`rppm_opt.models`).
- :mod:`rppm_opt.planning`: desired motion: paths, plans and their checks, the planners,
  trajectories and the feed-forward table.
- :mod:`rppm_opt.runtime`: the machine in time: machines (simulated, CANopen), controllers,
  the fused cycle, the loop, safety, the log and homing.
- :mod:`rppm_opt.studies`: pose sweeps, the thesis's Chapter 5, the lab experiments and
  the simulator's calibration, returned as data.
- :mod:`rppm_opt.figures`: every figure (matplotlib).
- :mod:`rppm_opt.cli`: the ``rppm-opt`` command line.

This module re-exports the names most code needs: :class:`~rppm_opt.models.robot.RPPM`,
:class:`~rppm_opt.models.pose.Pose`, :class:`~rppm_opt.models.geometry.Geometry`,
:data:`~rppm_opt.models.layout.PRESETS`, the capability functions
(:func:`~rppm_opt.problems.capability.capacity`,
:func:`~rppm_opt.problems.capability.force_polygon`,
:func:`~rppm_opt.problems.capability.moment_capacity`,
:func:`~rppm_opt.problems.capability.max_moment`,
:func:`~rppm_opt.problems.capability.wrench_zonotope`), the distribution
(:func:`~rppm_opt.problems.distribution.distribute`,
:class:`~rppm_opt.problems.distribution_solver.DistributionSolver`) and
:class:`~rppm_opt.errors.RPPMError`. The thesis's figures the code uses, each with where in
the thesis it comes from, are on the documentation's reference page (docs/reference.md).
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
