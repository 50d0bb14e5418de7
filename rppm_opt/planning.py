"""Motion plans for a robot: time-optimal path following and point-to-point moves.

The robot-aware layer above :mod:`rppm_opt.models` and the robot-agnostic optimal control
problems of :mod:`rppm_opt.problems.topp` and :mod:`rppm_opt.problems.ocp`:

- :class:`Path`: a geometric path of poses ``x(s)``, ``s`` in ``[0, 1]``, with exact first
  and second derivatives: a line, an arc, a C2 spline through waypoints, or the path of the
  thesis's test trajectory without its pauses (:meth:`Path.thesis`).
- :func:`plan_path`: the fastest motion along a path under the torque limits (an SOCP,
  globally optimal) and, with ``voltage``, the amplifiers' range (IPOPT from the SOCP).
- :func:`plan_move`: a free-time point-to-point move (direct collocation, IPOPT), with the
  joint travel and a distance from the singularities as path constraints; the problem is
  built once per :class:`MovePlanner` and re-solved warm.
- :func:`check_plan`: an independent check of a plan between its grid points: on a fine
  re-sampling of the motion, the min-max distribution of the required wrench within the
  torque limits, the voltages within range, the boundary poses met.

A :class:`Plan` is a runtime trajectory with exact twists and accelerations, so
``simulate(robot, trajectory=plan, feedforward="model")`` runs it on the simulated machine
with the model's feed-forward torques.

Torque convention and friction: a torque limit bounds what a drive is commanded,
``(tau + tau_f(qdot)) / eta`` (:meth:`~rppm_opt.models.dynamics.Dynamics.drive_torque`, the
same convention as the model's feed-forward): the distributed torques ``tau`` plus the drive's
Coulomb and viscous friction, through its gear efficiency ``eta``. The planners keep
``eta lo + F_c <= tau + b qdot <= eta hi - F_c`` (Coulomb at its worst sign): viscous friction
exactly in the IPOPT problems (``solve_topp_nlp``, the move OCP), conservatively in the
convex TOPP (tangent bounds on ``sdot``, :func:`~rppm_opt.problems.topp.solve_topp`); its
voltage is part of the motor law's rate term. The bearings' friction is left to the margin
(plan at 90 % of the limits for a run).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np
from scipy.interpolate import CubicSpline

from rppm_opt.errors import (
    NonFiniteInputError,
    PlanningError,
    RPPMError,
    SingularPoseError,
    UnreachablePoseError,
)
from rppm_opt.models import RPPM, Pose
from rppm_opt.models.limits import JointLimits
from rppm_opt.problems.capability import wrench_zonotope, zonotope_batch
from rppm_opt.problems.distribution import distribute
from rppm_opt.problems.limits import TorqueLimits, torque_limits
from rppm_opt.problems.ocp import MotionModel, MoveResult, PointToPoint
from rppm_opt.problems.topp import (
    PathDynamics,
    SolverStats,
    TOPPResult,
    VoltageRange,
    limit_curve,
    solve_topp,
    solve_topp_nlp,
)
from rppm_opt.runtime.motor import DCMotor, MotorLaw
from rppm_opt.runtime.trajectory import ThesisTrajectory, Trajectory, start_pose

__all__ = [
    "MovePlanner",
    "Path",
    "Plan",
    "PlanCheck",
    "check_plan",
    "compare_layouts",
    "path_dynamics",
    "phase_plane_figure",
    "plan_move",
    "plan_path",
    "toppra_parametrisation",
    "torque_figure",
    "voltage_range",
]

#: The thesis's torque limit, N m (Chapter 5).
TAU_MAX = 4.2
#: Smallest inverse condition of the wrench matrix at a move's start and goal.
PARALLEL_MARGIN = 1e-3
#: A plan passes :func:`check_plan` when its ratios stay below 1 + this.
CHECK_TOL = 1e-6


# ----------------------------------------------------------------------------- paths
class Path:
    """A geometric path of poses ``x(s)``, ``s`` in ``[0, 1]``, with exact derivatives.

    Args:
        evaluate: ``s (N,) -> (x, dx/ds, d2x/ds2)``, each ``(N, 3)``.
        name: label.
    """

    def __init__(self, evaluate, name: str = "path", breakpoints=()) -> None:
        self._evaluate = evaluate
        self.name = name
        self.breakpoints = tuple(float(b) for b in breakpoints if 0.0 < b < 1.0)

    def grid(self, intervals: int) -> np.ndarray:
        """About ``intervals`` uniform intervals, with a grid point on every breakpoint.

        A breakpoint is where the second derivative jumps (a junction of two segments);
        the dynamics are imposed on both sides of it only if it is a grid point.
        """
        s = np.linspace(0.0, 1.0, int(intervals) + 1)
        points = [*self.breakpoints, *self.reversals()]
        if not points:
            return s
        b = np.asarray(points)
        near = np.min(np.abs(s[:, None] - b[None, :]), axis=1) < 0.5 / intervals
        near[[0, -1]] = False
        return np.unique(np.concatenate([s[~near], b]))

    def reversals(self, samples: int = 4001) -> tuple[float, ...]:
        """Where the path stops and turns back inside a segment (``x'(s)`` passes zero).

        There the passive bearings' (and the drives') friction changes sign with the
        direction of motion, so the planners put a grid point on each (:meth:`grid`);
        breakpoints are left out (they are grid points already).
        Found on ``samples`` points (``x'`` of consecutive points pointing apart) and
        refined by bisection to 1e-12 in ``s``.
        """
        cached = getattr(self, "_reversals", None)
        if cached is not None:
            return cached
        s = np.linspace(0.0, 1.0, samples)
        _, dx, _ = self(s)
        turn = np.flatnonzero(np.einsum("ij,ij->i", dx[:-1], dx[1:]) < 0)
        out = []
        for i in turn:
            lo, hi, ref = s[i], s[i + 1], dx[i]
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if float(self(mid)[1][0] @ ref) > 0:
                    lo = mid
                else:
                    hi = mid
                if hi - lo < 1e-12:
                    break
            out.append(0.5 * (lo + hi))
        known = np.asarray([0.0, 1.0, *self.breakpoints])
        out = tuple(float(q) for q in out if np.min(np.abs(known - q)) > 1e-9)
        object.__setattr__(self, "_reversals", out)
        return out

    def __call__(self, s, side: str = "right") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Poses and their first and second derivatives at ``s``, each ``(N, 3)``.

        At a breakpoint ``side="left"`` gives the limits from below (the segment that
        ends there), ``"right"`` those from above.
        """
        s = np.atleast_1d(np.asarray(s, dtype=float))
        if not np.all(np.isfinite(s)) or np.any(s < -1e-12) or np.any(s > 1 + 1e-12):
            raise ValueError(f"the path parameter must lie in [0, 1], got {s.min()}..{s.max()}")
        if self.breakpoints:
            x, dx, ddx = self._evaluate(np.clip(s, 0.0, 1.0), side)
        else:
            x, dx, ddx = self._evaluate(np.clip(s, 0.0, 1.0))
        return np.asarray(x, float), np.asarray(dx, float), np.asarray(ddx, float)

    def poses(self, s) -> np.ndarray:
        """``(N, 3)`` poses at ``s``."""
        return self(s)[0]

    def __repr__(self) -> str:
        return f"Path({self.name!r})"

    @classmethod
    def line(cls, start, end) -> Path:
        """The straight line from ``start`` to ``end`` (orientation linear too)."""
        a, b = _pose3(start, "start"), _pose3(end, "end")
        d = b - a

        def ev(s):
            one = np.ones_like(s)[:, None]
            return a + s[:, None] * d, one * d, 0 * one * d

        return cls(ev, "line")

    @classmethod
    def arc(cls, centre, radius: float, angles: tuple[float, float], phi=(0.0, 0.0)) -> Path:
        """A circular arc of the platform centre, orientation linear from ``phi[0]``.

        Args:
            centre: ``(x, y)`` of the circle.
            radius: m.
            angles: start and end angle of the centre on the circle, rad.
            phi: platform orientation at the start and the end, rad.
        """
        c = np.asarray(centre, float).ravel()[:2]
        r = float(radius)
        if not r > 0:
            raise ValueError(f"the arc radius must be positive, got {radius}")
        t0, t1 = map(float, angles)
        p0, p1 = map(float, phi)
        dt, dp = t1 - t0, p1 - p0

        def ev(s):
            th = t0 + dt * s
            cs, sn = np.cos(th), np.sin(th)
            x = np.stack([c[0] + r * cs, c[1] + r * sn, p0 + dp * s], axis=1)
            dx = np.stack([-r * sn * dt, r * cs * dt, np.full_like(s, dp)], axis=1)
            ddx = np.stack([-r * cs * dt**2, -r * sn * dt**2, np.zeros_like(s)], axis=1)
            return x, dx, ddx

        return cls(ev, "arc")

    @classmethod
    def waypoints(cls, poses: Sequence, length: float = 0.1) -> Path:
        """A C2 cubic spline through poses, parametrised by chord length.

        Args:
            poses: two or more poses.
            length: metres per radian of orientation in the chord length.
        """
        pts = np.array([_pose3(p, f"waypoint {k}") for k, p in enumerate(poses)])
        if len(pts) < 2:
            raise ValueError("a path needs at least two waypoints")
        steps = np.hypot(np.linalg.norm(np.diff(pts[:, :2], axis=0), axis=1),
                         length * np.diff(pts[:, 2]))  # fmt: skip
        if np.any(steps <= 0):
            k = int(np.flatnonzero(steps <= 0)[0])
            raise ValueError(f"waypoints {k} and {k + 1} coincide: {pts[k].tolist()}")
        knots = np.concatenate([[0.0], np.cumsum(steps)]) / steps.sum()
        if len(pts) == 2:
            return cls.line(pts[0], pts[1])
        spline = CubicSpline(knots, pts, axis=0, bc_type="natural")
        d1, d2 = spline.derivative(1), spline.derivative(2)
        return cls(lambda s: (spline(s), d1(s), d2(s)), "waypoints")

    @classmethod
    def thesis(cls, robot, start=None) -> Path:
        """The thesis test trajectory's path without its pauses (``runtime.trajectory``).

        ``s`` is the moving time of :class:`~rppm_opt.runtime.trajectory.ThesisTrajectory`
        (35 s: 8 + 8 + 16 + 3) divided by its total; its own timing is one feasible
        parametrisation of this path. The 5-bar has no rotation segment.
        """
        traj = ThesisTrajectory.for_robot(robot, start)
        segs = traj.segments
        spans = np.array([seg.period * seg.repeats for seg in segs])
        total = float(spans.sum())
        edges = np.concatenate([[0.0], np.cumsum(spans)])
        x0 = traj.start

        def ev(s, side="right"):
            tm = s * total
            k = np.clip(np.searchsorted(edges, tm, side=side) - 1, 0, len(segs) - 1)
            x = np.tile(x0, (s.size, 1))
            dx = np.zeros((s.size, 3))
            ddx = np.zeros((s.size, 3))
            for j, seg in enumerate(segs):
                m = k == j
                if not m.any():
                    continue
                tau = tm[m] - edges[j]
                # within a segment the motion repeats every period (the end of a period is
                # its own end, not the start of the next)
                tau = np.where(tau >= seg.period * seg.repeats, seg.period, np.mod(tau, seg.period))
                w = 2 * np.pi / seg.period
                d = np.asarray(seg.direction)
                x[m] += (seg.peak / w * (1 - np.cos(w * tau)))[:, None] * d
                dx[m] = (total * seg.peak * np.sin(w * tau))[:, None] * d
                ddx[m] = (total**2 * seg.peak * w * np.cos(w * tau))[:, None] * d
            return x, dx, ddx

        path = cls(ev, "thesis", breakpoints=edges[1:-1] / total)
        path.thesis_moving_time = total
        return path


def _pose3(p, name: str) -> np.ndarray:
    arr = np.array([p.x, p.y, p.phi]) if hasattr(p, "x") else np.asarray(p, float).ravel()
    if arr.size == 2:
        arr = np.append(arr, 0.0)
    if arr.size != 3:
        raise ValueError(f"{name} must be a pose (x, y, phi), got {arr.tolist()}")
    if not np.all(np.isfinite(arr)):
        raise NonFiniteInputError(f"{name} is not finite: {arr.tolist()}")
    return arr.astype(float)


# ----------------------------------------------------------------------------- plans
@dataclass(frozen=True, eq=False)
class PlanCheck:
    """:func:`check_plan`'s findings on a fine re-sampling of a plan.

    Attributes:
        samples: number of instants checked.
        max_torque_ratio: largest min-max torque ratio of the required wrench (<= 1 within
            the limits).
        worst_time: when it occurs, s.
        voltage_ok: every sample's wrench reachable with torques whose voltages are in range
            (True without a voltage range).
        max_voltage_ratio: largest voltage range the samples need (the smallest ``V`` with
            the wrench reachable by torques within the limits and ``|V_j| <= V``), over the
            range planned with (<= 1 within range; 0 without a range).
        boundary_error: largest pose / twist error at the start and goal.
    """

    samples: int
    max_torque_ratio: float
    worst_time: float
    voltage_ok: bool
    max_voltage_ratio: float
    boundary_error: float

    @property
    def ok(self) -> bool:
        return (
            self.max_torque_ratio <= 1 + CHECK_TOL
            and self.voltage_ok
            and self.boundary_error <= 1e-6
        )


@dataclass(frozen=True, eq=False)
class Plan(Trajectory):
    """A planned motion of a robot, and a runtime trajectory that follows it.

    ``simulate(robot, trajectory=plan, feedforward="model")`` runs it on the simulated
    machine with the model's feed-forward torques.

    Attributes:
        status: ``"optimal"``, ``"infeasible"``, ``"iteration_limit"`` or ``"solver_error"``.
        message: what went wrong and where (empty when optimal).
        kind: ``"path"`` or ``"move"``.
        duration: s (``inf`` unless optimal).
        t: ``(N + 1,)`` time grid.
        poses, twists, accels: ``(N + 1, k)`` motion at the grid (``k`` = DOF).
        torques: ``(N + 1, n)`` joint torques (``robot.actuated`` order), N m, without the
            drives' friction.
        voltages: ``(N + 1, n)`` motor law voltages of ``torques`` (with the Coulomb
            friction they compensate), V.
        limits: the torque limits the plan keeps (the requested ones less the drives'
            Coulomb friction); the solver saw them scaled by ``margin``.
        voltage: the voltage range the plan keeps (``None``: none), likewise.
        saturated: ``(N + 1,)`` per grid point, the joints at their limit in the min-max
            distribution of the required wrench (at the limits the solver saw; empty where
            the ratio is below 0.999 of them).
        torque_ratio: ``(N + 1,)`` min-max torque ratio of the required wrench.
        s, sdot, a: path parameter, speed and interval accelerations (paths only).
        limit_sdot: the limit curve (largest ``sdot`` the torque limits allow; paths only).
        infeasible_at: where (``s`` for paths, ``t`` for moves) it is infeasible.
        stats: solver statistics (the last solve).
        solve_time: wall time of every solve and check, s.
        check: :func:`check_plan`'s findings (optimal plans).
        margin: factor the limits were scaled by so that the plan passes the check.
        energy: copper loss, J (moves).
    """

    status: str
    message: str
    kind: str
    duration: float
    t: np.ndarray
    poses: np.ndarray
    twists: np.ndarray
    accels: np.ndarray
    torques: np.ndarray
    voltages: np.ndarray | None
    limits: TorqueLimits
    voltage: VoltageRange | None
    saturated: tuple[tuple[str, ...], ...]
    torque_ratio: np.ndarray
    robot: Any = field(repr=False, default=None)
    load: np.ndarray | None = None
    s: np.ndarray | None = None
    sdot: np.ndarray | None = None
    a: np.ndarray | None = None
    limit_sdot: np.ndarray | None = None
    infeasible_at: float | None = None
    stats: SolverStats | None = None
    solve_time: float = 0.0
    check: PlanCheck | None = None
    margin: float = 1.0
    energy: float = float("nan")
    path: Path | None = field(repr=False, default=None)
    params: Any = field(repr=False, default=None)
    viscous: np.ndarray | None = field(repr=False, default=None)
    friction: bool = False

    @property
    def ok(self) -> bool:
        return self.status == "optimal"

    def saturation_summary(self) -> list[tuple[str, float, float]]:
        """Runs of grid points where each joint saturates: ``(joint, t_from, t_to)``."""
        out = []
        names = sorted({q for sat in self.saturated for q in sat})
        for q in names:
            on = np.array([q in sat for sat in self.saturated])
            edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
            for a, b in zip(edges[::2], edges[1::2], strict=True):
                out.append((q, float(self.t[a]), float(self.t[b - 1])))
        return sorted(out, key=lambda r: r[1])

    # ------------------------------------------------------------------ sampling
    def state(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact pose, twist and acceleration of the planned motion at times ``t``.

        Paths: ``s`` is piecewise quadratic in time (constant ``sddot`` per interval);
        moves: the pose is the C2 cubic spline of the collocation.
        """
        t = np.clip(np.atleast_1d(np.asarray(t, float)), 0.0, self.duration)
        i = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.size - 2)
        tau = t - self.t[i]
        if self.kind == "path":
            sd0 = self.sdot[i]
            a = self.a[i]
            s = np.clip(self.s[i] + sd0 * tau + 0.5 * a * tau**2, 0.0, 1.0)
            sd = np.maximum(sd0 + a * tau, 0.0)
            x, dx, ddx = self.path(s)
            k = self.poses.shape[1]
            x, dx, ddx = x[:, :k], dx[:, :k], ddx[:, :k]
            return x, dx * sd[:, None], dx * a[:, None] + ddx * (sd**2)[:, None]
        h = (self.t[i + 1] - self.t[i])[:, None]
        tt = tau[:, None]
        x0, v0, u0, u1 = self.poses[i], self.twists[i], self.accels[i], self.accels[i + 1]
        jerk = (u1 - u0) / h
        x = x0 + v0 * tt + u0 * tt**2 / 2 + jerk * tt**3 / 6
        v = v0 + u0 * tt + jerk * tt**2 / 2
        u = u0 + jerk * tt
        return x, v, u

    # ------------------------------------------------------------------ trajectory
    # A plan is a runtime trajectory: the loop samples it, and the model's feed-forward
    # (``simulate(..., feedforward="model")``) tabulates its exact twist and acceleration.
    def sample(self, t: float) -> np.ndarray:
        """Desired ``(x, y, phi)`` at ``t`` (held at the ends)."""
        self._require_ok()
        return _full_pose(self.state(t)[0])[0]

    def velocity(self, t: float) -> np.ndarray:
        """Desired twist at ``t`` (exact; the boundary twists outside the motion)."""
        self._require_ok()
        return _full_pose(self.state(t)[1])[0]

    def acceleration(self, t: float) -> np.ndarray:
        """Desired acceleration at ``t`` (exact)."""
        self._require_ok()
        return _full_pose(self.state(t)[2])[0]

    def samples(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pose, twist and acceleration at every time of ``t``, ``(K, 3)`` each (exact).

        What :meth:`sample`, :meth:`velocity` and :meth:`acceleration` give per instant, on
        a whole grid at once (the feed-forward table calls it).
        """
        self._require_ok()
        return tuple(_full_pose(z) for z in self.state(t))

    def trajectory(self) -> Plan:
        """The plan as a runtime trajectory (itself; raises unless it is optimal)."""
        self._require_ok()
        return self

    def _require_ok(self) -> None:
        if not self.ok:
            raise PlanningError(f"a {self.status} plan has no motion: {self.message}")


def stacked(out, N: int) -> np.ndarray:
    """``(N, r, c)`` matrices from a mapped CasADi function's ``(r, c N)`` output."""
    arr = np.asarray(out)
    r, cn = arr.shape
    return arr.reshape(r, cn // N, N, order="F").transpose(2, 0, 1)


def _full_pose(x: np.ndarray) -> np.ndarray:
    if x.shape[1] == 3:
        return x
    return np.hstack([x, np.zeros((x.shape[0], 3 - x.shape[1]))])


# ----------------------------------------------------------------------------- helpers
def _dynamics(robot, params=None):
    """The robot's dynamics with ``params`` (built once per parameter set by the robot)."""
    return robot.dynamics(params)


def voltage_range(robot, voltage, motor: DCMotor | None = None) -> VoltageRange | None:
    """The amplifiers' range: ``None``, a limit in volts (motor law of ``motor``, the
    regular 3557 by default) or a :class:`VoltageRange`."""
    if voltage is None or voltage is False:
        return None
    if isinstance(voltage, VoltageRange):
        return voltage
    law = MotorLaw.of(motor or DCMotor.regular())
    limit = 12.0 if voltage is True else float(voltage)
    if not limit > 0:
        raise ValueError(f"the voltage range must be positive, got {voltage}")
    return VoltageRange.uniform(law.volts_per_rad_s, law.volts_per_nm, limit, len(robot.actuated))


def _plan_limits(robot, limits, dyn, friction: bool) -> tuple[TorqueLimits, np.ndarray]:
    """Limits on the distributed torques: the drive convention of the dynamics.

    ``Dynamics.drive_limits``: the command ``(tau + tau_f) / eta`` within ``limits`` with
    the Coulomb friction at its worst sign (viscous friction enters the solvers, which know
    the rates); without ``friction`` an ideal drive (``tau`` within ``limits``).
    """
    lim = torque_limits(limits, len(robot.actuated))
    if not friction:
        return lim, np.zeros(lim.n)
    fc = dyn.drive_coulomb
    lo, hi = dyn.drive_limits(lim.lo, lim.hi)
    if np.any(lo > 0) or np.any(hi < 0):
        i = int(np.flatnonzero((lo > 0) | (hi < 0))[0])
        raise PlanningError(
            f"the torque limits of {robot.actuated[i]} ({lim.lo[i]}, {lim.hi[i]}) N m, times "
            f"the gear efficiency {dyn.efficiency[i]:g}, do not exceed its drive's Coulomb "
            f"friction {fc[i]} N m"
        )
    return TorqueLimits(lo, hi), fc


def _drive_voltage(vr: VoltageRange | None, dyn, friction: bool) -> VoltageRange | None:
    """The voltage range on the distributed torques under the drive convention.

    ``V = k_v qdot + k_t (tau + F_c sgn(qdot) + b qdot) / eta``: the viscous share is
    linear in the rate (folded into ``k_v``), the Coulomb share is taken off the range.
    """
    if vr is None or not friction:
        return vr
    eta, fc, bv = dyn.efficiency, dyn.drive_coulomb, dyn.drive_viscous
    kt = vr.volts_per_nm / eta
    return VoltageRange(vr.volts_per_rad_s + kt * bv, kt, vr.limit - float(np.max(kt * fc)))


def _scale(lim: TorqueLimits, f: float) -> TorqueLimits:
    c = lim.centre
    return TorqueLimits(c + (lim.lo - c) * f, c + (lim.hi - c) * f)


def _check_pose(robot, pose, what: str, min_sine: float, travel: JointLimits | None) -> None:
    """Reach, singularity and joint travel of a boundary pose, as named errors."""
    p = _pose3(pose, what)
    try:
        robot.wrench_matrix(p)
        cond = robot.conditioning(p)
    except (UnreachablePoseError, SingularPoseError) as exc:
        raise type(exc)(f"{what}: {exc}") from None
    if cond.branch_sine < min_sine:
        raise SingularPoseError(
            f"{what} {tuple(np.round(p, 4).tolist())} is within the singularity margin: "
            f"smallest branch |sin t2| = {cond.branch_sine:.3g} < {min_sine:g}"
        )
    if cond.inverse_condition < PARALLEL_MARGIN:
        raise SingularPoseError(
            f"{what} {tuple(np.round(p, 4).tolist())} is at a parallel singularity of this "
            f"layout: the wrench matrix's inverse condition is {cond.inverse_condition:.3g} "
            f"< {PARALLEL_MARGIN:g}"
        )
    if travel is not None:
        bad = travel.first_violation(robot.ik(p))
        if bad:
            raise PlanningError(
                f"{what} {tuple(np.round(p, 4).tolist())} is outside the joint travel: {bad}"
            )


def min_max_ratio(A: np.ndarray, W: np.ndarray, lim: TorqueLimits):
    """Min-max torque ratio of each wrench ``W[k]`` on ``A[k]`` and the facet attaining it.

    The gauge of the exact wrench zonotope (closed form, batched): equal to the optimum of
    the min-max LP ``min max_i ratio_i(tau)`` s.t. ``A tau = w``. ``inf`` at a degenerate
    (rank-deficient) matrix.
    """
    Z = zonotope_batch(A, lim)
    nw = np.einsum("nkm,nm->nk", Z.normals, W)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(Z.valid & (Z.offsets > 0), nw / Z.offsets, -np.inf)
    facet = np.argmax(r, axis=1)
    ratio = np.maximum(r[np.arange(len(W)), facet], 0.0)
    return np.where(Z.ok, ratio, np.inf), facet, Z


def required_voltage(Z, W, lim: TorqueLimits, voltage: VoltageRange, rates, ratio=None,
                     iterations=40):  # fmt: skip
    """Smallest voltage range at which each wrench ``W[k]`` is reachable (bisection).

    The torques allowed at range ``V`` form the box of :func:`torque_box`; the wrench is
    reachable when it satisfies every facet of that box's zonotope (the facet normals of
    ``Z``, offsets recomputed for the box). Where the torque limits alone fall short (min-max
    ratio ``ratio[k] > 1``) they are widened by that ratio, so that the voltage's own share
    is measured.
    """
    N = len(W)
    widen = np.ones(N) if ratio is None else np.maximum(np.nan_to_num(ratio, posinf=1.0), 1.0)
    c = lim.centre
    lim_lo = c + (lim.lo - c) * widen[:, None]
    lim_hi = c + (lim.hi - c) * widen[:, None]
    proj = Z.normals @ Z.matrices
    nw = np.einsum("nkm,nm->nk", Z.normals, W)
    tol = 1e-9 * np.maximum(np.abs(Z.offsets), 1e-9)

    def inside(vmax):
        lo, hi = _box(vmax)
        empty = np.any(lo > hi, axis=1)
        h = np.sum(np.maximum(hi[:, None, :] * proj, lo[:, None, :] * proj), axis=-1)
        ok = np.all(~Z.valid | (nw <= h + tol), axis=1)
        return ok & ~empty

    def _box(vmax):
        v = vmax[:, None]
        emf = voltage.volts_per_rad_s * rates
        lo = np.maximum(lim_lo, (-v - emf) / voltage.volts_per_nm)
        hi = np.minimum(lim_hi, (v - emf) / voltage.volts_per_nm)
        return lo, hi

    hi_v = np.full(N, 1e4)
    lo_v = np.zeros(N)
    reach = inside(hi_v)
    for _ in range(iterations):
        mid = 0.5 * (lo_v + hi_v)
        ok = inside(mid)
        hi_v = np.where(ok, mid, hi_v)
        lo_v = np.where(ok, lo_v, mid)
    return np.where(reach, hi_v, np.inf)


def _saturation(robot, A: np.ndarray, W: np.ndarray, lim: TorqueLimits):
    """Min-max torque ratio and the joints at their limit, per grid point."""
    ratios, facet, Z = min_max_ratio(A, W, lim)
    N = len(W)
    normal = Z.normals[np.arange(N), facet]
    proj = np.einsum("nm,nmj->nj", normal, Z.matrices)
    tol = 1e-10 * np.linalg.norm(Z.matrices, axis=1)
    at = (np.abs(proj) > tol) & (ratios >= 0.999)[:, None] & np.isfinite(ratios)[:, None]
    sat = tuple(tuple(robot.actuated[j] for j in np.flatnonzero(row)) for row in at)
    return ratios, sat


# ----------------------------------------------------------------------------- paths
def path_dynamics(robot, path: Path, grid, load=None, params=None,
                  friction: bool = False) -> PathDynamics:  # fmt: skip
    """The path's dynamics on ``grid`` (see :class:`~rppm_opt.problems.topp.PathDynamics`).

    With ``friction`` the passive bearings' Coulomb friction is in the constant term ``g``:
    along a path travelled forwards (``sdot >= 0``) each bearing turns with the sign of its
    ``dq/ds``, so that wrench (``Dynamics.bearing_coulomb_wrench`` along ``x'``) does not
    depend on the speed.

    Raises:
        UnreachablePoseError, SingularPoseError: the path leaves the workspace or passes a
            singularity; the message says at which ``s``.
    """
    s = np.asarray(grid, float)
    dyn = _dynamics(robot, params)
    k = robot.dof
    x, dx, ddx = path(s)
    A = np.empty((s.size, k, len(robot.actuated)))
    for i, p in enumerate(x):
        try:
            A[i] = robot.wrench_matrix(p)
        except (UnreachablePoseError, SingularPoseError) as exc:
            raise type(exc)(f"the path at s = {s[i]:.4g}: {exc}") from None
    f = dyn.functions
    N1 = s.size
    m, c = f.path_terms.map(N1)(x[:, :k].T, dx[:, :k].T, ddx[:, :k].T)
    J = stacked(f.actuated_jacobian.map(N1)(x[:, :k].T), N1)
    rate = np.einsum("njk,nk->nj", J, dx[:, :k])
    base = np.zeros((N1, k)) if load is None else np.tile(np.asarray(load, float).ravel()[:k],
                                                             (N1, 1))  # fmt: skip
    g = g_left = base
    m_left = c_left = None
    if friction:  # at a reversal (x' = 0) the direction on either side is -+ x''
        g = base + dyn.bearing_coulomb_wrench(x[:, :k], (dx + 1e-6 * ddx)[:, :k])
    if path.breakpoints:
        xl, dxl, ddxl = path(s, side="left")
        ml, cl = f.path_terms.map(N1)(xl[:, :k].T, dxl[:, :k].T, ddxl[:, :k].T)
        m_left, c_left = np.asarray(ml).T, np.asarray(cl).T
    else:
        xl, dxl, ddxl = x, dx, ddx
    if friction:  # the direction from below (at a breakpoint: of the path's left side)
        g_left = base + dyn.bearing_coulomb_wrench(xl[:, :k], (dxl - 1e-6 * ddxl)[:, :k])
    return PathDynamics(s, np.asarray(m).T, np.asarray(c).T, g, A, rate, m_left, c_left,
                        g_left)  # fmt: skip


def plan_path(
    robot,
    path: Path | Sequence,
    objective: str = "time",
    limits: Any = TAU_MAX,
    voltage: Any = None,
    *,
    grid: int = 200,
    sdot_start: float = 0.0,
    sdot_end: float = 0.0,
    load=None,
    params=None,
    motor: DCMotor | None = None,
    friction: bool = True,
    min_branch_sine: float = 0.05,
    check: bool = True,
    margin_iterations: int = 6,
) -> Plan:
    """The fastest motion along ``path`` within the torque limits (and voltage range).

    Args:
        robot: the :class:`rppm_opt.RPPM`.
        path: a :class:`Path` or a list of poses (a spline through them).
        objective: ``"time"`` (the only objective along a fixed path).
        limits: torque limits, N m (the thesis's 4.2 by default).
        voltage: ``None`` (torque limits only), a range in volts (``12``), ``True`` (12 V)
            or a :class:`~rppm_opt.problems.topp.VoltageRange`; the motor law of ``motor``.
        grid: number of grid intervals ``N`` (about: the path's breakpoints are added).
        sdot_start, sdot_end: boundary path speeds (1/s).
        load: constant wrench the platform exerts on a payload, ``(fx, fy, mz)``.
        params: :class:`~rppm_opt.models.dynamics.MassParams` (the thesis's by default).
        motor: the DC motor of the voltage range (the regular 3557 by default).
        friction: plan with the drives' friction and gear efficiency (the drive convention,
            module docstring); False: ideal drives, ``tau`` within ``limits``.
        min_branch_sine: every branch's ``|sin t2|`` must stay above this along the path.
        check: re-check the plan between grid points (:func:`check_plan`) and, where the
            discretisation oversteps a limit, re-solve with the limits scaled down.
        margin_iterations: most re-solves of that loop; a plan that still fails the check
            after them has status ``"iteration_limit"``.

    Returns:
        A :class:`Plan` (``status`` says whether it is optimal, and where it is not).

    Raises:
        UnreachablePoseError, SingularPoseError: the path leaves the workspace, passes a
            singularity or comes closer to one than ``min_branch_sine`` (the message names
            ``s``).
    """
    if objective != "time":
        raise ValueError(f"a path has only the 'time' objective, got {objective!r}")
    if not isinstance(path, Path):
        path = Path.waypoints(path)
    t0 = time.perf_counter()
    s = path.grid(int(grid))
    dyn_model = _dynamics(robot, params)
    x = path.poses(np.linspace(0, 1, 4 * int(grid) + 1))
    for si, p in zip(np.linspace(0, 1, 4 * int(grid) + 1), x, strict=True):
        _check_path_pose(robot, p, si, min_branch_sine)
    pd = path_dynamics(robot, path, s, load, params, friction)
    lim, fc = _plan_limits(robot, limits, dyn_model, friction)
    vr = _drive_voltage(voltage_range(robot, voltage, motor), dyn_model, friction)
    bv = dyn_model.drive_viscous if friction else None
    scale, vscale = 1.0, 1.0
    previous = None
    plan = None
    for _ in range(margin_iterations + 1):
        lim_k = _scale(lim, scale)
        vr_k = vr.scaled(vscale) if vr is not None else None
        res = solve_topp(pd, lim_k, sdot_start, sdot_end, viscous=bv)
        if vr_k is not None and res.ok:
            res = solve_topp_nlp(pd, lim_k, vr_k, sdot_start, sdot_end, initial=res, viscous=bv)
        plan = _path_plan(robot, path, pd, res, lim, vr, load, params, fc, lim_k, bv)
        if not plan.ok or not check:
            break
        chk = check_plan(plan)
        plan = replace(plan, check=chk, margin=min(scale, vscale))
        if chk.ok:
            break
        try:
            before = (vscale, chk.max_voltage_ratio)
            scale, vscale = _rescale(chk, scale, vscale, previous)
            previous = before
        except _Singular:
            break
    return replace(_unchecked(plan), solve_time=time.perf_counter() - t0)


class _Singular(Exception):
    """The fine check met a singular pose: scaling the limits cannot help."""


def _unchecked(plan: Plan) -> Plan:
    """A plan whose fine check still fails after the margin re-solves is not optimal."""
    if not plan.ok or plan.check is None or plan.check.ok:
        return plan
    c = plan.check
    if not np.isfinite(c.max_torque_ratio):
        return replace(
            plan,
            status="infeasible",
            message=(
                f"between grid points, at t = {c.worst_time:.4g} s, the motion passes a pose "
                "where the layout's wrench matrix is rank deficient (a parallel singularity): "
                "no torques produce the required wrench there"
            ),
            duration=np.inf,
            infeasible_at=c.worst_time,
        )
    return replace(
        plan,
        status="iteration_limit",
        message=(
            f"after the margin re-solves the fine check still oversteps the limits (torque "
            f"ratio {c.max_torque_ratio:.4g}, voltage ratio {c.max_voltage_ratio:.4g} at "
            f"t = {c.worst_time:.3g} s); use a finer grid"
        ),
        duration=np.inf,
        infeasible_at=c.worst_time,
    )


def _rescale(chk: PlanCheck, scale: float, vscale: float,
             previous: tuple[float, float] | None = None) -> tuple[float, float]:  # fmt: skip
    """Scale the torque limits and the voltage range by what the check found overstepped.

    ``previous``: the voltage scale and voltage ratio of the re-solve before; the ratio's
    response to the scale measured between the two (scaling ``V_max`` takes off only part
    of the check's ratio, the back-EMF and Coulomb shares stay) sets the next step.

    Raises:
        _Singular: the check found a rank-deficient wrench matrix (no scale helps).
    """
    if not (np.isfinite(chk.max_torque_ratio) and np.isfinite(chk.max_voltage_ratio)):
        raise _Singular
    if chk.max_torque_ratio > 1 + CHECK_TOL:
        scale /= chk.max_torque_ratio * (1 + 1e-4)
    r = chk.max_voltage_ratio
    if r > 1 + CHECK_TOL:
        k = 1.0  # d ln(ratio) / d ln(scale)
        if previous is not None and previous[0] > vscale and previous[1] > r:
            k = float(np.clip(np.log(previous[1] / r) / np.log(previous[0] / vscale), 0.2, 1.0))
        vscale *= float(np.exp(-np.log(r * (1 + 1e-4)) / k))
    return scale, vscale


def _check_path_pose(robot, p, s, min_sine):
    try:
        cond = robot.conditioning(p)
    except UnreachablePoseError as exc:
        raise UnreachablePoseError(f"the path at s = {s:.4g}: {exc}") from None
    if cond.branch_sine < min_sine:
        raise SingularPoseError(
            f"the path at s = {s:.4g} (pose {tuple(np.round(p, 4).tolist())}) comes within "
            f"the singularity margin: smallest branch |sin t2| = {cond.branch_sine:.3g} "
            f"< {min_sine:g}"
        )


def _path_plan(robot, path, pd: PathDynamics, res: TOPPResult, lim, vr, load, params, fc,
               solved, viscous=None) -> Plan:  # fmt: skip
    k = robot.dof
    curve = limit_curve(pd, lim)
    if not res.ok:
        N1 = pd.size
        return Plan(
            res.status.value, res.message, "path", np.inf, res.t, np.full((N1, k), np.nan),
            np.full((N1, k), np.nan), np.full((N1, k), np.nan), res.tau, None, lim, vr,
            ((),) * N1, np.full(N1, np.nan), robot, load, pd.s, None, None, curve.sdot_max,
            res.infeasible_at, res.stats, path=path, params=params,
        )  # fmt: skip
    x, dx, ddx = path(pd.s)
    x, dx, ddx = x[:, :k], dx[:, :k], ddx[:, :k]
    sd = res.sdot
    a_pt = np.append(res.a, res.a[-1])
    W = pd.wrench(a_pt, res.b)
    rates = pd.rate * sd[:, None]
    # viscous torques tau_v at the planned rates: tau within lim - tau_v is the shifted
    # problem A (tau + tau_v) = W + A tau_v with tau + tau_v within lim
    tau_v = np.zeros_like(rates) if viscous is None else viscous * rates
    W_v = W + np.einsum("nkj,nj->nk", pd.A, tau_v)
    ratios, _ = _saturation(robot, pd.A, W_v, lim)
    _, sat = _saturation(robot, pd.A, W_v, solved)  # at the limits the solver saw
    if vr is None:
        tau = np.array([distribute(pd.A[i], W_v[i], lim).tau for i in range(pd.size)]) - tau_v
    else:
        tau = res.tau
    law_v = vr or _drive_voltage(voltage_range(robot, True), _dynamics(robot, params),
                                 viscous is not None)  # fmt: skip
    volts = law_v.voltage(rates, tau + fc * np.sign(rates))
    return Plan(
        "optimal", "", "path", res.duration, res.t, x, dx * sd[:, None],
        dx * a_pt[:, None] + ddx * res.b[:, None], tau, volts, lim, vr, sat, ratios, robot,
        None if load is None else np.asarray(load, float)[:k], pd.s, sd, res.a,
        curve.sdot_max, None, res.stats, path=path, params=params, viscous=viscous,
        friction=viscous is not None,
    )  # fmt: skip


# ----------------------------------------------------------------------------- checks
def check_plan(plan: Plan, samples_per_interval: int = 8, start=None, goal=None) -> PlanCheck:
    """Check a plan independently on a fine re-sampling of its motion.

    At ``samples_per_interval`` instants in every grid interval (and the grid points), the
    required wrench of the sampled motion (the model's inverse dynamics) must have a min-max
    torque ratio within 1 (computed as the gauge of the exact wrench zonotope, which equals
    the optimum of the min-max LP of :func:`~rppm_opt.problems.distribute`). With a voltage
    range, the smallest range at which the wrench is reachable by torques within the limits
    (bisection on the voltage-cut torque box) must not exceed the plan's. The start and goal
    (the plan's own first and last pose by default) must be met at the planned speeds.
    """
    if not plan.ok:
        raise PlanningError(f"only an optimal plan can be checked; this one is {plan.status}")
    robot = plan.robot
    dyn = _dynamics(robot, plan.params)
    f = dyn.functions
    sub = np.linspace(0.0, 1.0, samples_per_interval + 1)[:-1]
    t = (plan.t[:-1, None] + np.diff(plan.t)[:, None] * sub[None, :]).ravel()
    t = np.append(t, plan.duration)
    x, v, u = plan.state(t)
    N = t.size
    W = np.asarray(f.rigid_wrench.map(N)(x.T, v.T, u.T)).T
    if plan.load is not None:
        W = W + plan.load
    A = stacked(f.wrench_matrix.map(N)(x.T), N)
    rates = np.asarray(f.actuated_rates.map(N)(x.T, v.T)).T
    vr = plan.voltage
    if plan.friction:  # the bearings' Coulomb friction, at the sampled motion's signs
        W = W + dyn.bearing_coulomb_wrench(x, v)
    if plan.viscous is not None:  # the drives' viscous torques, shifted into the wrench
        W = W + np.einsum("nkj,nj->nk", A, plan.viscous * rates)
        if vr is not None:  # the range then acts on tau + tau_v: unfold its viscous share
            vr = VoltageRange(vr.volts_per_rad_s - vr.volts_per_nm * plan.viscous,
                              vr.volts_per_nm, vr.limit)  # fmt: skip
    ratios, _, Z = min_max_ratio(A, W, plan.limits)
    worst = int(np.argmax(ratios))
    v_ratio = 0.0
    if vr is not None:
        need = required_voltage(Z, W, plan.limits, vr, rates, ratios)
        v_ratio = float(np.max(need) / vr.limit)
    v_ok = v_ratio <= 1 + CHECK_TOL
    k = robot.dof
    x0 = plan.poses[0] if start is None else _pose3(start, "start")[:k]
    x1 = plan.poses[-1] if goal is None else _pose3(goal, "goal")[:k]
    xs, vs, _ = plan.state([0.0, plan.duration])
    berr = max(
        float(np.abs(xs[0] - x0).max()),
        float(np.abs(xs[1] - x1).max()),
        float(np.abs(vs[0] - plan.twists[0]).max()),
        float(np.abs(vs[1] - plan.twists[-1]).max()),
    )
    return PlanCheck(N, float(ratios[worst]), float(t[worst]), v_ok, v_ratio, berr)


# ----------------------------------------------------------------------------- moves
class MovePlanner:
    """Point-to-point moves of one robot, the OCP built once and re-solved warm.

    Args:
        robot: the :class:`rppm_opt.RPPM`.
        objective: ``"time"``, ``"energy"`` (with ``duration`` in :meth:`plan`) or
            ``"weighted"``.
        limits, voltage, motor, params, friction: as in :func:`plan_path`.
        intervals: collocation intervals.
        weight: energy weight of ``"weighted"``, s/J.
        min_branch_sine: lower bound on every branch's ``|sin t2|`` along the move.
        travel: joint travel (:meth:`JointLimits.for_robot` by default; ``None``: free).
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
    ) -> None:
        self.robot = robot
        self.params = params
        dyn = _dynamics(robot, params)
        self.limits, self.fc = _plan_limits(robot, limits, dyn, friction)
        vr = _drive_voltage(voltage_range(robot, voltage, motor), dyn, friction)
        self.voltage = vr
        self.viscous = dyn.drive_viscous if friction and np.any(dyn.drive_viscous) else None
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
            copper_loss=copper, viscous=self.viscous,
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
        """The optimal move from ``start`` to ``goal`` (poses), warm from the last one."""
        t0 = time.perf_counter()
        robot = self.robot
        k = robot.dof
        _check_pose(robot, start, "start", self.min_branch_sine, self.travel)
        _check_pose(robot, goal, "goal", self.min_branch_sine, self.travel)
        x0, x1 = _pose3(start, "start")[:k], _pose3(goal, "goal")[:k]
        w = None if load is None else np.asarray(load, float).ravel()[:k]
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
                x0, x1, v_start, v_goal, w, duration, guess, limit_scale=scale,
                voltage_scale=vscale,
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
        dyn = _dynamics(robot, self.params)
        N1 = res.t.size
        A = stacked(dyn.functions.wrench_matrix.map(N1)(res.x.T), N1)
        rates = np.asarray(dyn.functions.actuated_rates.map(N1)(res.x.T, res.v.T)).T
        tau_v = 0.0 if self.viscous is None else self.viscous * rates
        W = np.einsum("nij,nj->ni", A, res.tau + tau_v)  # shifted by the viscous torques
        ratios, _ = _saturation(robot, A, W, lim)
        _, sat = _saturation(robot, A, W, solved)
        law_v = vr or _drive_voltage(voltage_range(robot, True), dyn, self.viscous is not None)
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
    ``params``, ``motor``, ``friction``) and of :meth:`MovePlanner.plan` (``v_start``,
    ``v_goal``, ``load``, ``duration``, ``check``) are passed on.

    Raises:
        UnreachablePoseError, SingularPoseError, PlanningError: a start or goal outside the
            workspace, at a singularity or outside the joint travel.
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


# ----------------------------------------------------------------------------- peer
def toppra_parametrisation(robot, path: Path, grid, limits: Any = TAU_MAX, *, load=None,
                           params=None, friction: bool = True,
                           sdot_start: float = 0.0, sdot_end: float = 0.0):  # fmt: skip
    """The same time-optimal problem solved by toppra (the peer reference; a dev dependency).

    toppra (Pham and Pham, "A new approach to time-optimal path parameterization based on
    reachability analysis", IEEE T-RO 34(3), 2018) gets the task-space inverse dynamics
    ``M(x) xdd + h(x, xd)`` as a ``SecondOrderConstraint`` with the wrench zonotope's facets
    as ``F(x) w <= g(x)`` (:func:`~rppm_opt.problems.wrench_zonotope`), the path as a
    geometric path of poses, the same grid and toppra's interpolation discretisation. Its
    path has one value per ``s``, so at a breakpoint both intervals see the right-hand
    values.

    Returns:
        ``(duration, sdot)`` on ``grid`` (``duration`` is ``inf`` when toppra fails).
    """
    import toppra
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    dyn = _dynamics(robot, params)
    lim, _ = _plan_limits(robot, limits, dyn, friction)
    k = robot.dof
    n = len(robot.actuated)
    rows = n * (n - 1) if k == 3 else 2 * n
    f = dyn.functions.rigid_wrench
    w_load = np.zeros(k) if load is None else np.asarray(load, float).ravel()[:k]

    class _Geometric(toppra.interpolator.AbstractGeometricPath):
        def __call__(self, ss, order=0):
            scalar = np.ndim(ss) == 0
            out = path(np.atleast_1d(ss))[order][:, :k]
            return out[0] if scalar else out

        @property
        def dof(self):
            return k

        @property
        def path_interval(self):
            return np.array([0.0, 1.0])

    def inv_dyn(q, qd, qdd):
        return np.asarray(f(q, qd, qdd)).ravel() + w_load

    def facets(q):
        F = np.zeros((rows, k))
        g = np.ones(rows)
        try:
            Z = wrench_zonotope(robot.wrench_matrix(q if k == 3 else np.append(q, 0.0)), lim)
        except RPPMError:  # toppra probes the shapes at a dummy pose
            return F, g
        F[: len(Z.normals)] = Z.normals
        g[: len(Z.normals)] = Z.offsets
        return F, g

    cons = constraint.SecondOrderConstraint(
        inv_dyn, lambda q: facets(q)[0], lambda q: facets(q)[1], dof=k,
        discretization_scheme=constraint.DiscretizationType.Interpolation,
    )  # fmt: skip
    inst = algo.TOPPRA([cons], _Geometric(), gridpoints=np.asarray(grid, float),
                       parametrizer="ParametrizeConstAccel")  # fmt: skip
    _sdd, sd, _, _ = inst.compute_parameterization(sdot_start, sdot_end, return_data=True)
    if sd is None:
        return np.inf, None
    s = np.asarray(grid, float)
    root = np.asarray(sd, float)
    dt = 2.0 * np.diff(s) / np.maximum(root[:-1] + root[1:], 1e-300)
    return float(np.sum(dt)), root


# ----------------------------------------------------------------------------- figures
def phase_plane_figure(plan: Plan):
    """``sdot`` against ``s`` with the limit curve of the torque limits (a path plan)."""
    import matplotlib.pyplot as plt

    if plan.kind != "path":
        raise PlanningError("the phase plane belongs to a path plan (plan_path)")
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(plan.s, plan.limit_sdot, color="0.6", lw=1, label="limit curve (torque limits)")
    if plan.ok:
        ax.plot(plan.s, plan.sdot, color="C0", lw=1.5, label=f"plan, {plan.duration:.3f} s")
    top = np.nanmax(plan.sdot) if plan.ok else np.nanmax(plan.limit_sdot)
    ax.set_ylim(0, 1.3 * top if np.isfinite(top) and top > 0 else 1.0)
    ax.set_xlabel("path parameter s")
    ax.set_ylabel("path speed ds/dt (1/s)")
    ax.set_title(f"{getattr(plan.path, 'name', 'path')}: time-optimal phase plane")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return fig


def torque_figure(plan: Plan):
    """Joint torques (and voltages, with a range) against time, with their limits."""
    import matplotlib.pyplot as plt

    robot = plan.robot
    rows = 2 if plan.voltages is not None else 1
    fig, axes = plt.subplots(rows, 1, figsize=(7, 2.8 * rows), sharex=True, squeeze=False)
    ax = axes[0, 0]
    for j, q in enumerate(robot.actuated):
        ax.plot(plan.t, plan.torques[:, j], lw=1, label=q)
    ax.axhline(float(plan.limits.hi.max()), color="k", lw=0.8, ls="--")
    ax.axhline(float(plan.limits.lo.min()), color="k", lw=0.8, ls="--")
    ax.set_ylabel("torque (N m)")
    ax.legend(ncol=len(robot.actuated), fontsize=7, loc="upper right")
    ax.set_title(f"{plan.kind} plan: {plan.duration:.3f} s, limits dashed")
    if plan.voltages is not None:
        ax = axes[1, 0]
        for j, q in enumerate(robot.actuated):
            ax.plot(plan.t, plan.voltages[:, j], lw=1, label=q)
        if plan.voltage is not None:
            ax.axhline(plan.voltage.limit, color="k", lw=0.8, ls="--")
            ax.axhline(-plan.voltage.limit, color="k", lw=0.8, ls="--")
        ax.set_ylabel("motor law voltage (V)")
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    return fig


# ----------------------------------------------------------------------------- studies
def compare_layouts(
    presets: Sequence[str],
    *,
    grid: int = 200,
    moves: bool = True,
    limits: Any = TAU_MAX,
    voltage: Any = None,
    intervals: int = 16,
):
    """What redundancy buys: the minimum times of each layout, and which joints saturate.

    For every preset: the time-optimal traversal of the thesis path (without its pauses)
    and, with ``moves``, the minimum-time point-to-point moves of :func:`default_moves`.

    Returns:
        A :class:`pandas.DataFrame`, one row per preset: ``preset``, ``mechanism``,
        ``actuators``, ``dor``, ``path_s`` (thesis path time), ``path_saturating`` (joints
        at their limit, by share of the time they are), ``moves`` (how many),
        ``moves_s`` (total of the moves),
        ``move_saturating``, ``status``.
    """
    import pandas as pd

    rows = []
    for name in presets:
        robot = RPPM.preset(name)
        plan = plan_path(robot, Path.thesis(robot), grid=grid, limits=limits, voltage=voltage)
        row = {
            "preset": name,
            "mechanism": robot.mechanism,
            "actuators": " ".join(robot.actuated),
            "dor": robot.dor,
            "path_s": plan.duration,
            "path_saturating": _share(plan),
            "status": plan.status,
        }
        if moves:
            planner = MovePlanner(robot, limits=limits, voltage=voltage, intervals=intervals)
            total, sat = 0.0, []
            for a, b in default_moves(robot):
                try:
                    mp = planner.plan(a, b)
                except RPPMError as exc:
                    row["status"] = f"move not posed: {exc}"
                    continue
                total += mp.duration
                sat.append(_share(mp))
                if not mp.ok:
                    row["status"] = f"move {mp.status}"
            row["moves"] = len(sat)
            row["moves_s"] = total
            row["move_saturating"] = "; ".join(sat)
        rows.append(row)
    return pd.DataFrame(rows)


def _share(plan: Plan) -> str:
    """The joints at their limit, with the share of grid points where each is."""
    if not plan.ok:
        return ""
    counts: dict[str, int] = {}
    for sat in plan.saturated:
        for q in sat:
            counts[q] = counts.get(q, 0) + 1
    n = max(len(plan.saturated), 1)
    return ", ".join(
        f"{q} {100 * c / n:.0f}%" for q, c in sorted(counts.items(), key=lambda kv: -kv[1])
    )
