"""Plans and their check: :class:`Plan`, :class:`PlanCheck` and :func:`check_plan`.

A :class:`Plan` is what the planners return: the times, poses, twists, accelerations,
torques and voltages of a motion on its grid, its status and the solver's statistics; it is
a :class:`~rppm_opt.planning.trajectory.Trajectory` with exact twists and accelerations, so
the loop runs it with the model's feed-forward. :func:`check_plan` checks a plan
independently of the solver that made it, between its grid points: on a fine re-sampling
of the motion, the min-max distribution of the required wrench within the torque limits
(the exact zonotope's gauge), the voltages within range and the boundary poses met; a plan
passes when every ratio stays below ``1 + CHECK_TOL``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rppm_opt.errors import (
    PlanningError,
)
from rppm_opt.planning.drive_limits import _dynamics, min_max_ratio, required_voltage
from rppm_opt.planning.path import Path, _count, _pose3
from rppm_opt.planning.trajectory import Trajectory
from rppm_opt.problems.limits import TorqueLimits
from rppm_opt.problems.topp import (
    SolverStats,
    VoltageRange,
)

__all__ = ["Plan", "PlanCheck", "check_plan"]

#: A plan passes :func:`check_plan` when its ratios stay below 1 + this.
CHECK_TOL = 1e-6
#: Most instants per grid interval :func:`check_plan` takes.
MAX_SAMPLES_PER_INTERVAL = 1000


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

    Returns:
        A :class:`PlanCheck`; a plan that oversteps its limits is a finding (``ok``
        False), not an error.

    Raises:
        PlanningError: ``plan`` is not optimal (it has no motion to check).
        ShapeError, NonFiniteInputError: ``start`` or ``goal`` is not a finite pose.
        InvalidSettingError, NotNumericError: ``samples_per_interval`` is not an integer
            from 1 to :data:`MAX_SAMPLES_PER_INTERVAL`.
    """
    samples_per_interval = _count(
        samples_per_interval, "samples_per_interval", 1, MAX_SAMPLES_PER_INTERVAL
    )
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
