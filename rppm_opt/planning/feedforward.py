"""Model-based feed-forward: the drive torques of the desired motion, computed before the run.

For every control cycle ``t_k = k T`` of a desired trajectory ``x_d(t)`` (pose, twist and
acceleration, exact for the toolkit's profiles) the model's inverse dynamics gives

.. math::

    w_k = M(x_k) \\ddot x_k + h(x_k, \\dot x_k) + w_f(x_k, \\dot x_k), \\qquad
    A(x_k) \\tau_k = w_k,

distributed over the actuators by the warm-started min-max solver where the layout is
redundant (``A^{-1} w`` where it is not), plus the drives' friction at the desired joint
rates, ``tau_f(J_a xdot_k)``. The passive bearings' dry friction in ``w_f`` is ramped in
over :data:`PASSIVE_FRICTION_RATE` instead of the model's near-sign (see there). The motor
law (:class:`~rppm_opt.models.drives.MotorLaw`) assumes a lossless gearhead, so the table
holds ``tau_ff = (tau_k + tau_f) / eta``: the command at the output shaft that delivers
``tau_k + tau_f`` through a gearhead of efficiency ``eta``
(:meth:`~rppm_opt.models.dynamics.Dynamics.drive_torque`). The torque limits bound that
command, the toolkit's one convention, which the planners use too. The platform's own share
``w_p`` of the wrench (what the wrist cells
feel from the motion) is tabulated too, for the hybrid controller's force loop.

The table is built when the loop rebases the trajectory at activation
(:meth:`ModelFeedforward.starting_at`), never inside a cycle; a cycle only looks up row
``k``. A motion that needs more than the torque limits is reported, not clipped silently:
:class:`FeedforwardTable` has ``status = "torque_limit_exceeded"``, the first time and the
joint at which it happens, and the torques of the reachable fraction there.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from rppm_opt.errors import (
    InvalidInputError,
    InvalidSettingError,
    NonFiniteInputError,
    NotNumericError,
)
from rppm_opt.planning.trajectory import (
    Hold,
    ThesisTrajectory,
    TimeScaled,
    Trajectory,
    WaypointTrajectory,
)
from rppm_opt.problems import DistributionSolver, torque_limits

__all__ = [
    "PASSIVE_FRICTION_RATE",
    "FeedforwardTable",
    "ModelFeedforward",
    "feedforward_table",
    "trajectory_samples",
]

#: Rate band (rad/s) over which the feed-forward ramps in the passive bearings' dry friction,
#: ``F_c tanh(qdot_p / band)`` (the model's own term uses ``MassParams.coulomb_velocity``,
#: 0.01 rad/s). A passive joint is not measured and sticks as its rate reverses; compensated
#: with the model's sharp sign, the wrists' 0.3 N m mapped through the chain (about 2.4 N m
#: on s2) flips at each reversal while the wrists still stick, and the step squeezes the
#: platform (PID at 1x: wrist force 11.6 N, drive commands 1.09x the limit). Chosen on the
#: calibrated machine from 0.01, 0.1, 0.3 and 1 rad/s, PID at 1x, 2x and 3x (a controller
#: setting, tuned on the simulator; table in docs/guide/dynamics.md).
PASSIVE_FRICTION_RATE = 0.3

#: Most rows of a feed-forward table (about 2.8 h at 1 kHz).
MAX_ROWS = 10**7

#: Status of a table whose every cycle is within the torque limits.
OK = "ok"
#: Status of a table with at least one cycle beyond the torque limits.
EXCEEDED = "torque_limit_exceeded"


@dataclass(frozen=True)
class FeedforwardTable:
    """The feed-forward of a trajectory, one row per control cycle.

    Attributes:
        t: (K,) cycle times, s.
        tau: (K, n) feed-forward commands at the output shaft, N m (``robot.actuated``).
        tau_dynamic: (K, n) the distributed part (``A tau_dynamic = w``).
        tau_friction: (K, n) the drives' friction at the desired rates.
        wrench: (K, m) required wrench ``M xddot + h + w_f``.
        platform_wrench: (K, m) the platform's own share of it.
        status: ``"ok"`` or ``"torque_limit_exceeded"``.
        exceeded_at: first time at which a drive needs more than its limit (None if never).
        exceeded_joint: that drive's name (None if never).
        max_ratio: largest ``|tau| / limit`` over the table.
    """

    t: np.ndarray
    tau: np.ndarray
    tau_dynamic: np.ndarray
    tau_friction: np.ndarray
    wrench: np.ndarray
    platform_wrench: np.ndarray
    status: str
    exceeded_at: float | None
    exceeded_joint: str | None
    max_ratio: float

    @property
    def ok(self) -> bool:
        return self.status == OK

    def row(self, t: float) -> int:
        """Index of the cycle at time ``t`` (held at the ends)."""
        k = round(t / self.period) if self.period > 0 else 0
        return min(max(k, 0), self.t.size - 1)

    @property
    def period(self) -> float:
        return float(self.t[1] - self.t[0]) if self.t.size > 1 else 0.0


def trajectory_samples(trajectory: Trajectory, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose, twist and acceleration of ``trajectory`` at every time of ``t``, ``(K, 3)`` each.

    The same numbers as ``sample``, ``velocity`` and ``acceleration`` called per instant,
    evaluated on the whole grid at once where the trajectory allows it: a trajectory with
    a ``samples(t) -> (x, v, a)`` method (a :class:`~rppm_opt.planning.plan.Plan`), the thesis
    trajectory, minimum-jerk waypoints, a hold and a time-scaled one of these; any other
    is called per instant.
    """
    t = np.asarray(t, dtype=float)
    fn = getattr(trajectory, "samples", None)
    if callable(fn):
        return fn(t)
    kind = type(trajectory)
    if kind is TimeScaled:
        x, v, a = trajectory_samples(trajectory.inner, trajectory.speed * t)
        k = trajectory.speed
        return x, k * v, k * k * a
    if kind is ThesisTrajectory:
        return _thesis_samples(trajectory, t)
    if kind is WaypointTrajectory:
        return _waypoint_samples(trajectory, t)
    if kind is Hold and trajectory.p is not None:
        x = np.tile(trajectory.p, (t.size, 1))
        return x, np.zeros_like(x), np.zeros_like(x)
    x = np.array([trajectory.sample(tk) for tk in t]).reshape(t.size, -1)
    v = np.array([trajectory.velocity(tk) for tk in t]).reshape(t.size, -1)
    a = np.array([trajectory.acceleration(tk) for tk in t]).reshape(t.size, -1)
    return x, v, a


def _thesis_samples(traj: ThesisTrajectory, t: np.ndarray):
    # Segment.displacement and Segment.rate on the grid, the same operations per sample
    x = np.tile(traj.start, (t.size, 1))
    v = np.zeros((t.size, 3))
    a = np.zeros((t.size, 3))
    for seg in traj.segments:
        inside = (t > seg.t0) & (t < seg.t1)
        if not inside.any():
            continue
        ti = t[inside]
        d = np.asarray(seg.direction)
        tau = (ti - seg.t0) % seg.period
        s = seg.peak * seg.period / (2 * np.pi) * (1 - np.cos(2 * np.pi * tau / seg.period))
        w = 2 * np.pi / seg.period
        arg = w * ((ti - seg.t0) % seg.period)
        x[inside] += s[:, None] * d
        v[inside] += (seg.peak * np.sin(arg))[:, None] * d
        a[inside] += (seg.peak * (w * np.cos(arg)))[:, None] * d
    return x, v, a


def _waypoint_samples(traj: WaypointTrajectory, t: np.ndarray):
    times, pts = traj.times, traj.points
    x = np.where((t <= times[0])[:, None], pts[0], pts[-1])
    v = np.zeros((t.size, 3))
    a = np.zeros((t.size, 3))
    inside = (t > times[0]) & (t < times[-1])
    ti = t[inside]
    k = np.searchsorted(times, ti, side="right") - 1
    dt = times[k + 1] - times[k]
    s = (ti - times[k]) / dt
    step = pts[k + 1] - pts[k]
    x[inside] = pts[k] + step * (s**3 * (10 - 15 * s + 6 * s * s))[:, None]
    v[inside] = step * (30 * s * s * (1 - s) ** 2 / dt)[:, None]
    a[inside] = step * (60 * s * (1 - s) * (1 - 2 * s) / dt**2)[:, None]
    return x, v, a


def _samples(trajectory: Trajectory, t: np.ndarray, m: int):
    x, v, a = (np.asarray(z, dtype=float)[:, :m] for z in trajectory_samples(trajectory, t))
    for name, arr in (("pose", x), ("twist", v), ("acceleration", a)):
        if not np.all(np.isfinite(arr)):
            k = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
            raise NonFiniteInputError(f"the trajectory's {name} is not finite at t = {t[k]:.4f} s")
    return x, v, a


def feedforward_table(
    dynamics,
    trajectory: Trajectory,
    period: float,
    duration: float | None = None,
    method: str = "minmax",
    limits=4.2,
    efficiency: bool = True,
    passive_friction_rate: float | None = PASSIVE_FRICTION_RATE,
) -> FeedforwardTable:
    """The feed-forward of ``trajectory`` at every control cycle (module docstring).

    Args:
        dynamics: the robot's :class:`~rppm_opt.models.dynamics.Dynamics`.
        trajectory: the desired motion (already rebased on the start pose).
        period: control period, s.
        duration: how long to tabulate, s (the trajectory's duration by default).
        method: ``"minmax"`` or ``"qp"`` where the layout is redundant.
        limits: torque limits of the drives, N m (scalar, per joint or (lower, upper)).
        efficiency: tabulate the drive command ``(tau + tau_f) / eta`` and check it against
            the limits (the motor law assumes a lossless head); False: ``tau + tau_f``.
        passive_friction_rate: the passive bearings' dry friction enters as
            ``F_c tanh(qdot_p / rate)`` (:data:`PASSIVE_FRICTION_RATE`); None: the model's
            own smoothing (the exact inverse dynamics of the model).

    Raises:
        UnreachablePoseError, SingularPoseError: a desired pose the model cannot evaluate.
        NonFiniteInputError: a non-finite sample of the trajectory.
    """
    robot = dynamics.robot
    m, n = dynamics.dof, dynamics.n
    if isinstance(period, bool) or not isinstance(period, numbers.Real):
        raise NotNumericError(f"period must be a number of seconds, got {period!r}")
    if not (np.isfinite(period) and period > 0):
        raise InvalidSettingError(f"period must be positive and finite, got {period!r} s")
    if duration is not None and (isinstance(duration, bool)
                                 or not isinstance(duration, numbers.Real)):  # fmt: skip
        raise NotNumericError(f"duration must be a number of seconds, got {duration!r}")
    if duration is not None and duration < 0:
        raise InvalidSettingError(f"duration must be >= 0, got {duration!r} s")
    if passive_friction_rate is not None and not passive_friction_rate > 0:
        raise InvalidSettingError(
            f"passive_friction_rate must be positive or None, got {passive_friction_rate!r} rad/s"
        )
    duration = trajectory.duration if duration is None else duration
    if not np.isfinite(duration):
        raise InvalidInputError(
            f"give a duration for a trajectory without an end: {type(trajectory).__name__} "
            f"has duration {duration!r}"
        )
    rows = duration / period + 1
    if rows > MAX_ROWS:
        raise InvalidSettingError(
            f"a table of {duration!r} s at a period of {period!r} s has {rows:.3g} rows, more "
            f"than {MAX_ROWS:g}"
        )
    t = np.arange(round(duration / period) + 1) * period
    x, v, a = _samples(trajectory, t, m)
    for k in np.unique(np.linspace(0, t.size - 1, min(t.size, 200)).astype(int)):
        robot.ik_array(x[k])  # named error for an unreachable desired pose
    K = t.size
    out = dynamics.motion_terms().map(K)(x.T, v.T, a.T)  # one call over the whole grid
    wrench, w_plat = np.array(out[0]).T, np.array(out[1]).T
    vc = dynamics.params.coulomb_velocity
    if passive_friction_rate is not None and passive_friction_rate != vc and dynamics.passive:
        wrench = (
            wrench
            - dynamics.bearing_coulomb_wrench(x, v, vc)
            + dynamics.bearing_coulomb_wrench(x, v, passive_friction_rate)
        )
    A_all = np.array(out[2])  # (m, n K)
    tau_f = np.array(out[4]).T
    if not (np.all(np.isfinite(wrench)) and np.all(np.isfinite(A_all))):
        k = (
            int(np.flatnonzero(~np.isfinite(wrench).all(axis=1))[0])
            if not np.all(np.isfinite(wrench))
            else 0
        )
        robot.wrench_matrix(np.append(x[k], 0.0) if m == 2 else x[k])  # raises the named error
        raise NonFiniteInputError(f"the model is not finite along the trajectory at t = {t[k]} s")
    lim = torque_limits(limits, n)
    tau_d = np.zeros((K, n))
    scale = np.ones(K)
    stack = A_all.reshape(m, K, n).transpose(1, 0, 2)  # (K, m, n)
    if n == m:  # every A at once: (K, m, m) against (K, m, 1)
        tau_d[:] = np.linalg.solve(stack, wrench[:, :, None])[:, :, 0]
    else:
        todo = np.ones(K, dtype=bool)
        if method == "minmax" and n == m + 1:  # one redundant drive: every cycle at once
            tau_b, scale_b, done = _minmax_one_redundancy(stack, wrench, lim.lo, lim.hi)
            tau_d[done], scale[done], todo = tau_b[done], scale_b[done], ~done
        solver = DistributionSolver(n, lim, method, n_rows=m)
        for k in np.flatnonzero(todo):
            d = solver.solve(stack[k], wrench[k])
            tau_d[k] = d.tau
            scale[k] = d.scale
    rates = np.array(out[3]).T
    # efficiency: the command each drive must get (the toolkit's torque convention)
    total = dynamics.drive_torque(tau_d, rates) if efficiency else tau_d + tau_f
    tol = 1e-9 * np.maximum(np.abs(lim.lo), np.abs(lim.hi))
    over = (total > lim.hi + tol) | (total < lim.lo - tol) | (scale < 1 - 1e-9)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        side = np.where(total >= 0, lim.hi, -lim.lo)
        ratios = np.where(total == 0, 0.0, np.abs(total) / side)
    max_ratio = float(np.max(ratios)) if ratios.size else 0.0
    status, at, joint = OK, None, None
    if over.any():
        k, i = np.argwhere(over)[0]
        status, at, joint = EXCEEDED, float(t[k]), robot.actuated[i]
    return FeedforwardTable(
        t, total, tau_d, tau_f, wrench, w_plat, status, at, joint, float(max_ratio)
    )


def _minmax_one_redundancy(A: np.ndarray, W: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """The min-max distribution of every ``W[k]`` on ``A[k]`` (``m x (m + 1)``) at once.

    With one redundant drive the torques are ``tau(l) = tau_p + l z`` (``z`` spans the null
    space of ``A``) and the ratio to the limits, ``g(l) = max_i max(tau_i / hi_i, tau_i /
    lo_i)``, is the upper envelope of ``2 (m + 1)`` lines in ``l``: its minimum lies where
    two of them cross, so every crossing is a candidate and the best one is the optimum of
    the min-max LP. Beyond the limits (``g > 1``) the torques are scaled by ``1 / g``, the
    reachable fraction, as :class:`~rppm_opt.problems.DistributionSolver` does.

    Returns:
        ``(tau, scale, done)``; ``done`` is False where the answer is not unique or not
        safe here (a zero-width limit, a rank-deficient ``A``, a zero of ``z`` at the top,
        a flat minimum): those cycles go to the per-cycle solver.
    """
    K, m, n = A.shape
    tau = np.zeros((K, n))
    scale = np.ones(K)
    if not (np.all(lo < 0) and np.all(hi > 0)):
        return tau, scale, np.zeros(K, dtype=bool)
    # null vector by cofactors: z_i = (-1)^i det(A without column i), A z = 0
    z = np.stack([(-1) ** i * np.linalg.det(np.delete(A, i, axis=2)) for i in range(n)], axis=1)
    with np.errstate(all="ignore"):
        AAt = A @ A.transpose(0, 2, 1)
        tau_p = (A.transpose(0, 2, 1) @ np.linalg.solve(AAt, W[:, :, None]))[:, :, 0]
        # lines a + b l: tau_i / hi_i and tau_i / lo_i
        a = np.concatenate([tau_p / hi, tau_p / lo], axis=1)  # (K, 2n)
        b = np.concatenate([z / hi, z / lo], axis=1)
        i, j = np.triu_indices(2 * n, 1)
        lam = (a[:, j] - a[:, i]) / (b[:, i] - b[:, j])  # (K, pairs)
        lam = np.where(np.isfinite(lam), lam, 0.0)
        g = np.max(a[:, :, None] + b[:, :, None] * lam[:, None, :], axis=1)  # (K, pairs)
        best = np.argmin(g, axis=1)
        lstar = lam[np.arange(K), best]
        gstar = g[np.arange(K), best]
        tau = tau_p + lstar[:, None] * z
        vals = a + b * lstar[:, None]
        top = vals >= gstar[:, None] - 1e-12 * np.maximum(np.abs(gstar[:, None]), 1e-300)
        # unique minimum: the active lines include a rising and a falling one
        rising = np.any(top & (b > 0), axis=1)
        falling = np.any(top & (b < 0), axis=1)
        zscale = np.max(np.abs(z), axis=1)
    done = (np.all(np.isfinite(tau), axis=1) & np.isfinite(gstar) & rising & falling
            & (zscale > 1e-9 * np.max(np.abs(A), axis=(1, 2)) ** m))  # fmt: skip
    zero = ~np.any(W != 0, axis=1)  # free motion: zero torques, as the solver answers
    tau[zero], gstar[zero], done[zero] = 0.0, 0.0, True
    over = gstar > 1.0 + 1e-9
    scale = np.where(over, 1.0 / np.where(over, gstar, 1.0), 1.0)
    tau = np.where(over[:, None], tau * scale[:, None], tau)
    return tau, scale, done


class ModelFeedforward(Trajectory):
    """A trajectory that carries the model's feed-forward (see the module docstring).

    It moves like ``trajectory``; :meth:`starting_at` (the loop calls it once, at activation)
    rebases the motion and computes the :class:`FeedforwardTable`; :meth:`feedforward`
    then looks up the cycle's row.

    Args:
        trajectory: the desired motion.
        dynamics: ``robot.dynamics(params)``.
        period: control period, s.
        method, limits, efficiency, passive_friction_rate: see :func:`feedforward_table`.
        horizon: how long to tabulate, s (the trajectory's duration by default; past it the
            last row holds).
    """

    def __init__(
        self, trajectory: Trajectory, dynamics, period: float = 1e-3, method: str = "minmax",
        limits=4.2, efficiency: bool = True, horizon: float | None = None,
        passive_friction_rate: float | None = PASSIVE_FRICTION_RATE,
    ) -> None:  # fmt: skip
        self.inner = trajectory
        self.passive_friction_rate = passive_friction_rate
        self.dynamics = dynamics
        self.period = float(period)
        self.method = method
        self.limits = limits
        self.efficiency = efficiency
        self.duration = trajectory.duration
        self.horizon = horizon
        self.table: FeedforwardTable | None = None
        self._planar = dynamics.dof == 3

    def sample(self, t: float) -> np.ndarray:
        return self.inner.sample(t)

    def velocity(self, t: float) -> np.ndarray:
        return self.inner.velocity(t)

    def acceleration(self, t: float) -> np.ndarray:
        return self.inner.acceleration(t)

    def starting_at(self, pose) -> ModelFeedforward:
        out = ModelFeedforward(
            self.inner.starting_at(pose), self.dynamics, self.period, self.method,
            self.limits, self.efficiency, self.horizon, self.passive_friction_rate,
        )  # fmt: skip
        out.build()
        return out

    def build(self, duration: float | None = None) -> FeedforwardTable:
        """Compute the table now (``starting_at`` does it for the loop)."""
        d = duration if duration is not None else self.horizon
        if d is None:
            d = self.duration
        if not np.isfinite(d):
            d = 60.0  # an endless motion (a hold): a minute of table, then the last row
        self.table = feedforward_table(
            self.dynamics, self.inner, self.period, d, self.method, self.limits,
            self.efficiency, self.passive_friction_rate,
        )  # fmt: skip
        return self.table

    def feedforward(self, t: float):
        tab = self.table
        if tab is None:
            return None
        k = tab.row(t)
        return tab.tau[k], tab.platform_wrench[k]
