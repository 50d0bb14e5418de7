"""Motion plans for a robot: time-optimal path following and point-to-point moves.

The robot-aware layer above :mod:`rppm_opt.models` and the robot-agnostic optimal control
problems of :mod:`rppm_opt.problems.topp` and :mod:`rppm_opt.problems.ocp`:

- :class:`Path`: a geometric path of poses ``x(s)``, ``s`` in ``[0, 1]``, with exact first
  and second derivatives: a line, an arc, a C2 spline through waypoints, or the path of the
  thesis's test trajectory without its pauses (:meth:`Path.thesis`).
- :func:`plan_path`: the fastest motion along a path under the torque limits (an SOCP,
  globally optimal; or by reachability on the capability set's facets, ``solver=``) and,
  with ``voltage``, the amplifiers' range (IPOPT from the SOCP).
- :func:`plan_path_jerk`: the same with a bound on the path jerk or on the drives' torque
  rate (a second stage from :func:`plan_path`'s solution, IPOPT), checked the same way.
- :func:`plan_move`: a free-time point-to-point move (direct collocation, IPOPT), with the
  joint travel and a distance from the singularities as path constraints; the problem is
  built once per :class:`MovePlanner` and re-solved warm.
- :func:`check_plan`: an independent check of a plan between its grid points: on a fine
  re-sampling of the motion, the min-max distribution of the required wrench within the
  torque limits (bounded between the samples too), under the planners' friction convention
  and under the model's own (``Dynamics.inverse_dynamics``), the voltages within range, the
  boundary poses met.

The package also holds the desired motion the loop follows: :mod:`.trajectory` (the
thesis's test trajectory, waypoint profiles, holds, speed scaling) and :mod:`.feedforward`
(the model's feed-forward torques of a trajectory, computed before the run).

Modules: :mod:`.path` (paths), :mod:`.plan` (plans and their check), :mod:`.drive_limits`
(the drives' torque and voltage limits a plan keeps), :mod:`.time_optimal` (path
following), :mod:`.jerk` (jerk and torque-rate limits), :mod:`.point_to_point` (moves),
:mod:`.toppra_peer` (the same problem solved by toppra, an independent peer),
:mod:`.trajectory`, :mod:`.feedforward`.

A :class:`Plan` is a trajectory with exact twists and accelerations, so
``simulate(robot, trajectory=plan, feedforward="model")`` runs it on the simulated machine
with the model's feed-forward torques.

Torque convention and friction: a torque limit bounds what a drive is commanded,
``(tau + tau_f(qdot)) / eta`` (:meth:`~rppm_opt.models.dynamics.Dynamics.drive_torque`, the
same convention as the model's feed-forward): the distributed torques ``tau`` plus the drive's
Coulomb and viscous friction, through its gear efficiency ``eta``. The planners keep
``eta lo + F_c <= tau + b qdot <= eta hi - F_c`` (Coulomb at its worst sign): viscous friction
exactly in the IPOPT problems (``solve_topp_nlp``, the move OCP), conservatively in the
convex TOPP (tangent bounds on ``sdot``, :func:`~rppm_opt.problems.topp.solve_topp`); its
voltage is part of the motor law's rate term. The passive bearings' friction is a wrench:
its Coulomb share at the exact sign of each bearing's rate (a constant along a path
travelled forwards), its viscous share linear in the path speed, handled like the drives'
(``PathDynamics.viscous``); the move OCP takes the model's own ``friction_wrench``. Every
friction term of the model is in the planners and in :func:`check_plan`.
"""

from rppm_opt.planning.drive_limits import TAU_MAX, voltage_range
from rppm_opt.planning.feedforward import FeedforwardTable, ModelFeedforward, feedforward_table
from rppm_opt.planning.jerk import JerkPlan, measure_motion, min_jerk_duration, plan_path_jerk
from rppm_opt.planning.path import MAX_GRID_INTERVALS, MIN_GRID_INTERVALS, Path
from rppm_opt.planning.plan import Plan, PlanCheck, check_plan
from rppm_opt.planning.point_to_point import MovePlanner, default_moves, plan_move
from rppm_opt.planning.time_optimal import path_dynamics, plan_path
from rppm_opt.planning.toppra_peer import toppra_parametrisation
from rppm_opt.planning.trajectory import (
    START_POSES,
    Hold,
    ThesisTrajectory,
    TimeScaled,
    Trajectory,
    WaypointTrajectory,
    start_pose,
)

__all__ = [
    "MAX_GRID_INTERVALS",
    "MIN_GRID_INTERVALS",
    "START_POSES",
    "TAU_MAX",
    "FeedforwardTable",
    "Hold",
    "JerkPlan",
    "ModelFeedforward",
    "MovePlanner",
    "Path",
    "Plan",
    "PlanCheck",
    "ThesisTrajectory",
    "TimeScaled",
    "Trajectory",
    "WaypointTrajectory",
    "check_plan",
    "default_moves",
    "feedforward_table",
    "measure_motion",
    "min_jerk_duration",
    "path_dynamics",
    "plan_move",
    "plan_path",
    "plan_path_jerk",
    "start_pose",
    "toppra_parametrisation",
    "voltage_range",
]
