"""Free-time point-to-point moves: :class:`MovePlanner`, :func:`plan_move` and test moves.

A move from a start pose to a goal pose at rest is an optimal control problem by direct
collocation (:class:`~rppm_opt.problems.ocp.PointToPoint`, IPOPT), minimising the time, the
energy at a given duration or a weighted sum, with the torque limits (and optionally the
voltage range) through the wrench zonotope, the joint travel and a distance from the
singularities as path constraints. :class:`MovePlanner` builds the problem once per robot
and objective (one IPOPT solver for every start and goal: the data enter as bounds; the
node functions' derivatives as generated C where a compiler is present) and re-solves it
warm, from the last solution's primal and dual values with IPOPT's warm-start options (a
nearby goal in a handful of iterations); :func:`plan_move` is the one-shot form, and
:func:`default_moves` gives short moves around the thesis's start pose for tests and
benchmarks.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import casadi as ca
import numpy as np

from rppm_opt.errors import (
    InvalidSettingError,
    PlanningError,
    RPPMError,
)
from rppm_opt.models import Pose
from rppm_opt.models.drives import DCMotor, MotorLaw
from rppm_opt.models.joint_limits import JointLimits
from rppm_opt.planning.drive_limits import (
    TAU_MAX,
    _check_pose,
    _drive_voltage,
    _dynamics,
    _plan_limits,
    _saturation,
    _scale,
    voltage_range,
)
from rppm_opt.planning.path import (
    CHORD_M_PER_RAD,
    MAX_GRID_INTERVALS,
    MIN_PATH_LENGTH,
    _count,
    _load,
    _numbers,
    _pose3,
    _real,
)
from rppm_opt.planning.plan import SOLVE_MARGIN, Plan, check_plan, stacked
from rppm_opt.planning.time_optimal import _rescale, _Singular, _unchecked
from rppm_opt.planning.trajectory import start_pose
from rppm_opt.problems.capability import wrench_zonotope
from rppm_opt.problems.limits import TorqueLimits
from rppm_opt.problems.ocp import MotionModel, MoveResult, PointToPoint

__all__ = ["MovePlanner", "plan_move"]

#: Longest fixed duration of a move, s (an hour: beyond it the collocation's time scale is
#: meaningless for the machine, and its squares overflow).
MAX_MOVE_DURATION = 3600.0


# ----------------------------------------------------------------------------- moves
class MovePlanner:
    """Point-to-point moves of one robot, the OCP built once and re-solved warm.

    Args:
        robot: the :class:`rppm_opt.RPPM`.
        objective: ``"time"``, ``"energy"`` (with ``duration`` in :meth:`plan`) or
            ``"weighted"``.
        limits, voltage, motor, params, friction: as in :func:`plan_path`.
        intervals: collocation intervals, 1 to
            :data:`~rppm_opt.planning.path.MAX_GRID_INTERVALS`.
        weight: energy weight of ``"weighted"``, s/J.
        min_branch_sine: lower bound on every branch's ``|sin t2|`` along the move.
        travel: joint travel (:meth:`JointLimits.for_robot` by default; ``None``: free).
        codegen: ``"auto"``, ``True`` or ``False``: the OCP's node derivatives as compiled
            C (cached on disk) or in CasADi's virtual machine
            (:class:`~rppm_opt.problems.ocp.PointToPoint`); the same answers.

    A plan warm from the last one lands on the local optimum continued from it; a cold
    solve from the straight line (``initial="line"``) can land on a neighbouring one of
    the collocation (a torque switch a node earlier or later, ~1e-4 of the duration).
    """

    def __init__(
        self,
        robot,
        objective: str = "time",
        limits: Any = TAU_MAX,
        voltage: Any = None,
        *,
        intervals: int = 20,
        weight: float = 1.0,
        motor: DCMotor | None = None,
        params=None,
        friction: bool = True,
        min_branch_sine: float = 0.1,
        travel: JointLimits | str | None = "default",
        codegen: bool | str = "auto",
    ) -> None:
        intervals = _count(intervals, "intervals", 1, MAX_GRID_INTERVALS)
        min_branch_sine = _real(min_branch_sine, "min_branch_sine")
        if not 0 <= min_branch_sine < 1:
            raise InvalidSettingError(f"min_branch_sine must be in [0, 1), got {min_branch_sine!r}")
        if not (codegen == "auto" or isinstance(codegen, bool)):
            raise InvalidSettingError(f"codegen must be 'auto', True or False, got {codegen!r}")
        self.robot = robot
        self.params = params
        dyn = _dynamics(robot, params)
        self._dyn = dyn
        self.limits, self.fc = _plan_limits(robot, limits, dyn, friction)
        vr = _drive_voltage(voltage_range(robot, voltage, motor), dyn, friction)
        self.voltage = vr
        self.viscous = dyn.drive_viscous if friction and np.any(dyn.drive_viscous) else None
        # the motor law's voltages of a plan without a voltage range (for its report)
        self._law_v = vr or _drive_voltage(
            voltage_range(robot, True), dyn, self.viscous is not None
        )
        self.friction = bool(friction)
        self.travel = JointLimits.for_robot(robot) if travel == "default" else travel
        self.min_branch_sine = float(min_branch_sine)
        law = MotorLaw.of(motor or DCMotor.regular())
        motor_ = motor or DCMotor.regular()
        copper = law.volts_per_nm**2 / motor_.resistance  # R / (N K_T)^2, W/(N m)^2
        f = dyn.functions
        self._model = MotionModel(
            f.mass_matrix, f.velocity_terms, f.wrench_matrix, f.actuated_rates,
            *self._path_constraints(), friction_wrench=f.friction_wrench if friction else None,
        )  # fmt: skip
        self._settings = dict(
            intervals=intervals, objective=objective, weight=weight, voltage=vr,
            copper_loss=copper, viscous=self.viscous, codegen=codegen,
        )  # fmt: skip
        self._problem: PointToPoint | None = None

    @property
    def problem(self) -> PointToPoint:
        """The OCP, built on first use (after the first start and goal have been checked)."""
        if self._problem is None:
            self._problem = PointToPoint(self._model, self.limits, **self._settings)
        return self._problem

    def _path_constraints(self):
        robot = self.robot
        k = robot.dof
        x = ca.SX.sym("pose", k)
        pose3 = ca.vertcat(x, 0.0) if k == 2 else x
        q, cos2 = robot.functions.ik.function(pose3)
        cons, names = [], []
        for b, j in enumerate(robot.branches):
            cons.append(1.0 - self.min_branch_sine**2 - cos2[b] ** 2)
            names.append(f"branch {j} |sin t2| >= {self.min_branch_sine:g}")
            if self.travel is None:
                continue
            for kk, kind in enumerate("sew"):
                name = f"{kind}{j}"
                iv = self.travel.interval(name)
                if iv is None or name not in robot.joints:
                    continue
                cons.append(np.cos(0.5 * iv.width) - ca.cos(q[3 * b + kk] - iv.centre))
                names.append(f"travel of {name}")
        return ca.Function("path_constraints", [x], [ca.vertcat(*cons)]), tuple(names)

    def plan(
        self,
        start,
        goal,
        *,
        v_start=None,
        v_goal=None,
        load=None,
        duration: float | None = None,
        initial=None,
        check: bool = True,
        margin_iterations: int = 3,
    ) -> Plan:
        """The optimal move from ``start`` to ``goal`` (poses), warm from the last one.

        Raises:
            the errors of :func:`plan_move`; PlanningError: a start and goal that coincide
            (no move to plan); InvalidSettingError: a ``duration`` that is not positive or
            above :data:`MAX_MOVE_DURATION`, a negative ``margin_iterations``.
        """
        t0 = time.perf_counter()
        robot = self.robot
        k = robot.dof
        if duration is not None:
            duration = _real(duration, "duration (s)")
            if not 0 < duration <= MAX_MOVE_DURATION:
                raise InvalidSettingError(
                    f"a move's duration must be positive and at most {MAX_MOVE_DURATION:g} s, "
                    f"got {duration!r} s"
                )
        margin_iterations = _count(margin_iterations, "margin_iterations", 0, 100)
        w = _load(load, k)
        _check_pose(robot, start, "start", self.min_branch_sine, self.travel)
        _check_pose(robot, goal, "goal", self.min_branch_sine, self.travel)
        x0, x1 = _pose3(start, "start")[:k], _pose3(goal, "goal")[:k]
        d = x1 - x0
        chord = float(np.hypot(np.linalg.norm(d[:2]), CHORD_M_PER_RAD * d[2] if k == 3 else 0.0))
        moving = any(v is not None and np.any(_numbers(v, name) != 0)
                     for v, name in ((v_start, "v_start"), (v_goal, "v_goal")))  # fmt: skip
        if chord < MIN_PATH_LENGTH and not moving:
            raise PlanningError(
                f"the start {x0.tolist()} and goal {x1.tolist()} coincide ({chord:.3g} m of chord "
                f"< {MIN_PATH_LENGTH:g} m), at rest: there is no move to plan"
            )
        # the limits must hold the load at rest at both ends, or no move exists
        for what, p in (("start", x0), ("goal", x1)):
            if w is not None:
                Z = wrench_zonotope(
                    robot.wrench_matrix(p if k == 3 else np.append(p, 0)), self.limits
                )
                if not Z.contains(w):
                    return self._failed(
                        "infeasible", f"the torque limits cannot hold the load {w.tolist()} at "
                        f"the {what} pose {tuple(np.round(p, 4).tolist())} (min-max ratio "
                        f"{Z.gauge(w)[0]:.3g})", 0.0 if what == "start" else None, t0,
                    )  # fmt: skip
        scale, vscale = 1.0, 1.0
        plan = None
        guess = initial
        for _ in range(margin_iterations + 1):
            res = self.problem.solve(
                x0, x1, v_start, v_goal, w, duration, guess,
                limit_scale=scale * (1 - SOLVE_MARGIN), voltage_scale=vscale * (1 - SOLVE_MARGIN),
            )  # fmt: skip
            plan = self._move_plan(res, w, _scale(self.limits, scale))
            if not plan.ok or not check:
                break
            chk = check_plan(plan, start=start, goal=goal)
            plan = replace(plan, check=chk, margin=min(scale, vscale))
            if chk.ok:
                break
            try:
                scale, vscale = _rescale(chk, scale, vscale)
            except _Singular:
                break
            guess = res
        return replace(_unchecked(plan), solve_time=time.perf_counter() - t0)

    def _failed(self, status, message, where, t0) -> Plan:
        k, n = self.robot.dof, len(self.robot.actuated)
        nan = np.full((1, k), np.nan)
        return Plan(status, message, "move", np.inf, np.zeros(1), nan, nan, nan,
                    np.full((1, n), np.nan), None, self.limits, self.voltage, ((),),
                    np.full(1, np.nan), self.robot, infeasible_at=where,
                    solve_time=time.perf_counter() - t0, params=self.params)  # fmt: skip

    def _move_plan(self, res: MoveResult, w, solved: TorqueLimits) -> Plan:
        lim, vr = self.limits, self.voltage
        robot = self.robot
        if not res.ok:
            return Plan(res.status.value, res.message, "move", np.inf, res.t, res.x, res.v,
                        res.u, res.tau, res.voltages, lim, vr, ((),) * res.t.size,
                        np.full(res.t.size, np.nan), robot, w, infeasible_at=res.infeasible_at,
                        stats=res.stats, params=self.params)  # fmt: skip
        dyn = self._dyn
        N1 = res.t.size
        A = stacked(dyn.functions.wrench_matrix.map(N1)(res.x.T), N1)
        rates = np.asarray(dyn.functions.actuated_rates.map(N1)(res.x.T, res.v.T)).T
        tau_v = 0.0 if self.viscous is None else self.viscous * rates
        W = np.einsum("nij,nj->ni", A, res.tau + tau_v)  # shifted by the viscous torques
        ratios, sat = _saturation(robot, A, W, lim)
        if not (np.array_equal(solved.lo, lim.lo) and np.array_equal(solved.hi, lim.hi)):
            _, sat = _saturation(robot, A, W, solved)
        law_v = self._law_v
        volts = law_v.voltage(rates, res.tau + self.fc * np.sign(rates))
        return Plan("optimal", "", "move", res.duration, res.t, res.x, res.v, res.u, res.tau,
                    volts, lim, vr, sat, ratios, robot, w, stats=res.stats, energy=res.energy,
                    params=self.params, viscous=self.viscous,
                    friction=self.friction)  # fmt: skip


_PLANNERS: dict = {}


def plan_move(robot, start, goal, objective: str = "time", limits: Any = TAU_MAX,
              voltage: Any = None, **options) -> Plan:  # fmt: skip
    """The optimal point-to-point move from ``start`` to ``goal``.

    A :class:`MovePlanner` is built on the first call for a robot and these settings and
    kept, so later calls re-solve the same problem warm. Options of
    :class:`MovePlanner` (``intervals``, ``weight``, ``min_branch_sine``, ``travel``,
    ``params``, ``motor``, ``friction``, ``codegen``) and of :meth:`MovePlanner.plan` (``v_start``,
    ``v_goal``, ``load``, ``duration``, ``check``) are passed on.

    Raises:
        ShapeError, NonFiniteInputError: ``start`` or ``goal`` is not a finite pose, or
            ``v_start``, ``v_goal`` or ``load`` has too few or non-finite values.
        UnreachablePoseError, SingularPoseError, PlanningError: a start or goal outside the
            workspace, at a singularity or outside the joint travel.
        PlanningError: ``limits`` that do not exceed a drive's Coulomb friction.
        TorqueLimitError: invalid ``limits``.
        InvalidSettingError: an unknown ``objective``, a voltage range that is not
            positive.
        InvalidInputError: the ``"energy"`` objective without a ``duration``.
        NotNumericError, InvalidSettingError: text where a number is expected, ``intervals``
            not an integer from 1 to :data:`~rppm_opt.planning.path.MAX_GRID_INTERVALS`, a
            ``duration`` not in ``(0, MAX_MOVE_DURATION]``.
        PlanningError: a start and goal that coincide, at rest.

    Returns:
        A :class:`~rppm_opt.planning.plan.Plan`: limits that cannot hold the load at the
        start or goal, an infeasible or failed solve are its ``status``, not errors.
    """
    plan_keys = {"v_start", "v_goal", "load", "duration", "initial", "check", "margin_iterations"}
    plan_opts = {k: options.pop(k) for k in list(options) if k in plan_keys}
    key = (id(robot), objective, repr(limits), repr(voltage), repr(sorted(options.items())))
    planner = _PLANNERS.get(key)
    if planner is None or planner.robot is not robot:
        planner = MovePlanner(robot, objective, limits, voltage, **options)
        _PLANNERS[key] = planner
    return planner.plan(start, goal, **plan_opts)


def default_moves(robot, step: float = 0.04, turn: float = 0.2) -> list[tuple[Pose, Pose]]:
    """Point-to-point moves around the mechanism's start pose (for studies).

    Candidates: ``step`` either side of the start pose along x, along y and diagonally, and
    a turn of ``turn`` either side (not for the 5-bar); a candidate whose start or goal is
    out of reach, near a singularity (branch ``|sin t2| < 0.1``) or outside the joint travel
    is left out, and so is one whose end is a parallel singularity of the layout (the
    all-elbow 8-bar at phi = 0).
    """
    x0 = start_pose(robot)
    d = step
    cands = [
        (Pose(x0.x - d, x0.y, x0.phi), Pose(x0.x + d, x0.y, x0.phi)),
        (Pose(x0.x, x0.y - d, x0.phi), Pose(x0.x, x0.y + d, x0.phi)),
        (Pose(x0.x - d, x0.y - d, x0.phi), Pose(x0.x + d, x0.y + d, x0.phi)),
    ]
    if robot.mechanism != "5bar":
        cands.append((Pose(x0.x, x0.y, x0.phi - turn), Pose(x0.x, x0.y, x0.phi + turn)))
    travel = JointLimits.for_robot(robot)
    out = []
    for a, b in cands:
        try:
            _check_pose(robot, a, "start", 0.1, travel)
            _check_pose(robot, b, "goal", 0.1, travel)
        except RPPMError:
            continue
        out.append((a, b))
    return out
