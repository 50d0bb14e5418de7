"""Jerk-limited time-optimal path following: :func:`plan_path_jerk`.

A second stage on :func:`~rppm_opt.planning.time_optimal.plan_path`'s time-optimal motion:
the fastest motion along the same path, on the same grid (refined at both ends), within the
same torque limits (and voltage range), with a bound on the path jerk
``|d^3 s / dt^3| <= J`` and/or on the rate of each joint's torque ``|d tau_j / dt| <= R``.

What is bounded, and how: the time-optimal plan has a constant path acceleration
``sddot`` on each grid interval, so its acceleration steps at every grid point, an
unbounded jerk. Here the motion is piecewise cubic in time instead: on interval ``i``
(from ``s_i`` to ``s_{i+1}``, lasting ``h_i``) the path acceleration is linear in time,
from ``a_i`` to ``a_{i+1}`` (continuous across the grid points), so the path jerk is the
constant ``j_i = (a_{i+1} - a_i) / h_i`` there, and::

    sdot_{i+1} = sdot_i + h_i (a_i + a_{i+1}) / 2,
    s_{i+1} - s_i = h_i sdot_i + h_i^2 (2 a_i + a_{i+1}) / 6.

The jerk bound ``|a_{i+1} - a_i| <= J h_i`` is therefore the exact jerk of the motion at
every instant, not a discrete proxy (the bound of a piecewise-linear ``sddot(t)``), and
the motion starts and ends with ``sddot = 0`` (from and to rest a step in acceleration is
an unbounded jerk). The variables are ``h``, ``sdot`` and ``sddot`` at the grid points,
the fraction ``lam_i`` of each interval's duration at which the motion reaches the middle
of its ``s`` span, and (in a redundant layout) the torques. The dynamics and the limits
(and the voltage range with ``voltage``) are imposed at both ends of each interval with the
path's one-sided coefficients, as in :func:`~rppm_opt.problems.topp.solve_topp_nlp`, and
at that middle point, exactly (``s``, ``sdot``, ``sddot`` there are polynomials in the
variables); the objective is ``sum h_i``, solved by IPOPT from the time-optimal plan. From
rest ``s`` grows like ``J t^3 / 6``, so the first and last intervals get ``end_points``
more grid points, halving towards the ends. The jerk-limited duration converges as the
grid refines (``tests/planning/test_jerk.py``; ``benchmarks/jerk.py``'s ``convergence``),
and for a jerk bound far below what the torque limits allow it tends, at second order in
the grid step, to the closed form of a pure jerk limit, ``T = (32 / J)^(1/3)`` (jerk
``+J, -J, +J`` for ``T/4, T/2, T/4``: :func:`min_jerk_duration`).

The torque rate bounds the joint torques of the plan
(:attr:`~rppm_opt.planning.plan.Plan.torques`) less their Coulomb share: the rigid-body
dynamics, the payload and the bearings' viscous friction, the part that is continuous in
time (the bearings' and the drives' Coulomb friction step where a joint's rate changes sign,
whatever the speed). Over each half of an interval (grid point to middle point) the change
of those torques is bounded by ``R`` times its duration (a chord of ``tau(t)``);
:func:`measure_motion` then takes their derivative at 17 instants of each interval (its ends
included) and bounds it between them, and where that exceeds ``R`` (by the chord's ``O(h)``)
the interval's bound is scaled down and the problem solved again. At a path breakpoint (a
jump of the curvature) the torques are also held continuous, which makes the motion pass it
at rest. The torque rate needs a non-redundant layout (as many actuated joints as degrees of
freedom): with redundancy the torques between grid points are a matter of the distribution,
not of the motion.

Every plan is re-checked between its grid points (:func:`~rppm_opt.planning.check_plan`
on the piecewise-cubic motion, :meth:`JerkPlan.state`); where it oversteps the torque
limits or the voltage range, the limits are scaled down at the overstepped intervals' grid
points (the voltage range uniformly) and the problem solved again, warm, as
:func:`plan_path` does. :func:`measure_motion` measures the jerk and the torque rate of a
plan by finite differences on a fine re-sampling of its motion, independently of the
solver.

The plan's duration is not always above :func:`plan_path`'s on the same grid: both are
feasible between their grid points (both pass the check), each with its own
discretisation error, and for a large bound the piecewise-cubic motion with its middle
points can be the better one. The continuous problem's optimum with a bound is above the
one without.
"""

from __future__ import annotations

import numbers
import time
from dataclasses import dataclass, field, fields
from functools import lru_cache

import casadi as ca
import numpy as np

from rppm_opt.errors import InvalidSettingError, PlanningError
from rppm_opt.planning.drive_limits import (
    TAU_MAX,
    _drive_voltage,
    _dynamics,
    _plan_limits,
    _saturation,
    voltage_range,
)
from rppm_opt.planning.path import Path, _count
from rppm_opt.planning.plan import CHECK_TOL, SOLVE_MARGIN, Plan, check_plan, stacked
from rppm_opt.planning.time_optimal import path_dynamics, plan_path
from rppm_opt.problems.limits import TorqueLimits
from rppm_opt.problems.topp import (
    IPOPT_OPTIONS,
    MotionStatus,
    SolverStats,
    ipopt_status,
    limit_curve,
)

__all__ = ["JerkPlan", "MotionRates", "measure_motion", "min_jerk_duration", "plan_path_jerk"]

#: Relative margin inside the jerk and torque-rate bounds at which the problem is solved
#: (above IPOPT's tolerance), so that the plans land within the bounds.
RATE_MARGIN = 1e-5
#: Instants per grid interval at which the torque rate is measured (and tightened by).
RATE_SAMPLES = 16


def min_jerk_duration(jerk: float, length: float = 1.0) -> float:
    """The least time to travel ``length`` of path rest to rest (zero acceleration at both
    ends) with ``|d^3 s / dt^3| <= jerk`` and nothing else: ``(32 length / jerk)^(1/3)``.

    The optimum is bang-bang: jerk ``+J`` for ``T/4``, ``-J`` for ``T/2``, ``+J`` for
    ``T/4``, which covers ``J T^3 / 32``. Any jerk-limited plan of a unit path takes at
    least this long, whatever its torque limits.
    """
    return float((32.0 * length / jerk) ** (1.0 / 3.0))


@dataclass(frozen=True, eq=False)
class MotionRates:
    """:func:`measure_motion`'s findings on a fine re-sampling of a plan's motion.

    Attributes:
        samples: instants sampled.
        max_jerk: largest ``|d^3 s / dt^3|`` by third differences of ``s(t)``, 1/s^3.
        max_torque_rate: largest ``|d tau_j / dt|`` (the torques less their Coulomb share),
            N m/s, per joint: second-order differences at the samples, bounded between them
            (NaN in a redundant layout).
        interval_torque_rates: ``(N,)`` the largest rate inside each grid interval.
        worst_time: where the torque rate is largest, s.
        accel_jump: largest change of the platform acceleration between consecutive
            uniform samples of the intervals (a step at a grid point shows here, whatever
            the sampling; a continuous acceleration's shrinks with it), m/s^2 or rad/s^2.
    """

    samples: int
    max_jerk: float
    max_torque_rate: np.ndarray
    interval_torque_rates: np.ndarray = field(repr=False)
    worst_time: float
    accel_jump: float


@dataclass(frozen=True, eq=False)
class JerkPlan(Plan):
    """A path :class:`Plan` whose path acceleration is linear in time on each interval.

    ``a`` holds each interval's mean path acceleration (as :class:`Plan`'s); the motion
    itself is ``sddot`` at the grid points and the constant ``jerk`` on each interval.

    Attributes:
        sddot: ``(N + 1,)`` path acceleration at the grid points, 1/s^2.
        jerk: ``(N,)`` path jerk ``d^3 s / dt^3`` on each interval, 1/s^3.
        jerk_bound: the bound on ``|jerk|`` (``None``: none), 1/s^3.
        torque_rate_bound: the bound on each joint's ``|d tau / dt|`` (``None``: none).
        unlimited_duration: the time-optimal plan's duration without the bounds, s.
        unlimited_solve_time: the wall time of that first stage, s (``solve_time`` has
            both).
        rates: :func:`measure_motion`'s findings on the plan returned.
    """

    sddot: np.ndarray | None = None
    jerk: np.ndarray | None = None
    jerk_bound: float | None = None
    torque_rate_bound: float | None = None
    unlimited_duration: float = float("nan")
    unlimited_solve_time: float = float("nan")
    rates: MotionRates | None = None

    def path_state(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``s``, ``sdot`` and ``sddot`` at times ``t`` (exact, piecewise cubic ``s``)."""
        t = np.clip(np.atleast_1d(np.asarray(t, float)), 0.0, self.duration)
        i = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.size - 2)
        tau = t - self.t[i]
        v0, a0, j = self.sdot[i], self.sddot[i], self.jerk[i]
        s = self.s[i] + v0 * tau + a0 * tau**2 / 2 + j * tau**3 / 6
        return np.clip(s, 0.0, 1.0), np.maximum(v0 + a0 * tau + j * tau**2 / 2, 0.0), a0 + j * tau

    def state(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact pose, twist and acceleration of the planned motion at times ``t``."""
        s, sd, a = self.path_state(t)
        x, dx, ddx = self.path(s)
        k = self.poses.shape[1]
        x, dx, ddx = x[:, :k], dx[:, :k], ddx[:, :k]
        return x, dx * sd[:, None], dx * a[:, None] + ddx * (sd**2)[:, None]


# ----------------------------------------------------------------------------- settings
def _bound(value, name: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InvalidSettingError(f"the {name} bound must be a positive number, got {value!r}")
    v = float(value)
    if not (np.isfinite(v) and v > 0):
        raise InvalidSettingError(f"the {name} bound must be positive and finite, got {value!r}")
    return v


# ----------------------------------------------------------------------------- measurement
def _smooth_torques(plan: Plan, x, v, u) -> np.ndarray:
    """``(K, n)`` joint torques of the sampled motion less their Coulomb share."""
    dyn = _dynamics(plan.robot, plan.params)
    f = dyn.functions
    K = x.shape[0]
    W = np.asarray(f.rigid_wrench.map(K)(x.T, v.T, u.T)).T
    if plan.load is not None:
        W = W + plan.load
    if plan.friction:
        W = W + dyn.bearing_viscous_wrench(x, v)
    A = stacked(f.wrench_matrix.map(K)(x.T), K)
    return np.linalg.solve(A, W[:, :, None])[:, :, 0]


def measure_motion(plan: JerkPlan | Plan, samples_per_interval: int = RATE_SAMPLES,
                   jerk_steps: int = 4000) -> MotionRates:  # fmt: skip
    """The path jerk and the torque rate of a plan, by finite differences of its motion.

    Independent of the solver: the jerk from third differences of ``s(t)`` (a
    :class:`JerkPlan`'s :meth:`~JerkPlan.path_state`) on ``jerk_steps`` uniform steps of the
    duration; the torque rate from the motion of :meth:`Plan.state` through the model's
    rigid dynamics and wrench matrix (``A tau = M xddot + h + load + w_viscous``: the
    torques less their Coulomb share), differentiated in time by second-order differences
    of step ``1e-4`` of the interval at ``samples_per_interval + 1`` uniform instants of
    each grid interval, its ends included (one-sided, from inside it), and bounded between
    those instants by an eighth of the rate's concave second difference (exact for a
    quadratic rate); NaN in a redundant layout, whose torques between grid points are a
    matter of the distribution, not of the motion. For a plain :class:`Plan` (constant
    ``sddot`` on each interval) the jerk is ``inf`` and the torque rate is that inside the
    intervals (its torques step at the grid points: ``accel_jump``).

    Raises:
        PlanningError: ``plan`` is not optimal.
        InvalidSettingError, NotNumericError: sample counts that are not integers in range.
    """
    if not plan.ok:
        raise PlanningError(f"a {plan.status} plan has no motion to measure: {plan.message}")
    K = _count(samples_per_interval, "samples_per_interval", 2, 1000)
    steps = _count(jerk_steps, "jerk_steps", 10, 10**6)
    h = np.diff(plan.t)
    N = h.size
    sub = np.arange(K + 1) / K
    t = plan.t[:-1, None] + h[:, None] * sub[None, :]  # (N, K + 1)
    d = 1e-4 * h[:, None] * np.ones((1, K + 1))
    # three instants per sample, all inside the interval: centred, or one-sided at its ends
    off = np.stack([-d, np.zeros_like(d), d], axis=-1)
    off[:, 0] = np.stack([np.zeros(N), d[:, 0], 2 * d[:, 0]], axis=-1)
    off[:, -1] = np.stack([-2 * d[:, -1], -d[:, -1], np.zeros(N)], axis=-1)
    tt = (t[:, :, None] + off).ravel()
    n = len(plan.robot.actuated)
    if n == plan.robot.dof:
        x, v, u = plan.state(tt)
        tau = _smooth_torques(plan, x, v, u).reshape(N, K + 1, 3, n)
    else:  # the torques between grid points are the distribution's, not the motion's
        tau = np.full((N, K + 1, 3, n), np.nan)
    w = np.zeros((K + 1, 3))
    w[:] = (-0.5, 0.0, 0.5)
    w[0] = w[-1] = (-1.5, 2.0, -0.5)
    w[-1] = (0.5, -2.0, 1.5)
    rate = np.einsum("nkjq,kj->nkq", tau, w) / d[:, :, None]  # (N, K + 1, n) d tau / dt
    between = np.zeros((N, K, n))
    for sign in (1.0, -1.0):
        r = sign * rate
        ends = np.maximum(r[:, :-1], r[:, 1:])
        c = np.zeros_like(ends)
        d2 = np.maximum(-(r[:, :-2] - 2 * r[:, 1:-1] + r[:, 2:]), 0.0)
        c[:, 1:] = np.maximum(c[:, 1:], d2)
        c[:, :-1] = np.maximum(c[:, :-1], d2)
        between = np.maximum(between, ends + c / 8)
    per_joint = between.max(axis=(0, 1))
    per_interval = between.max(axis=(1, 2))
    i, j = np.unravel_index(int(np.argmax(between.max(axis=2))), (N, K))
    worst = float(t[i, j])
    tu = np.append(t[:, :-1].ravel(), plan.duration)
    jump = float(np.abs(np.diff(plan.state(tu)[2], axis=0)).max())
    if isinstance(plan, JerkPlan):
        tj = np.linspace(0.0, plan.duration, steps + 1)
        s = plan.path_state(tj)[0]
        d3 = np.diff(s, 3) / (tj[1] - tj[0]) ** 3
        max_jerk = float(np.abs(d3).max())
    else:
        max_jerk = float("inf")
    return MotionRates(int(tt.size), max_jerk, per_joint, per_interval, worst, jump)


# ----------------------------------------------------------------------------- problem
@lru_cache(maxsize=8)
def _jerk_nlp(N: int, k: int, n: int, voltage: bool, jerk: bool, rate: bool, joined: bool):
    """The Opti problem of one grid size and set of bounds, built once; data are parameters.

    Ends 0 and 1 of each interval are its grid points, end 2 the middle of its ``s`` span,
    reached at the fraction ``lam`` of its duration (a variable: ``s(t)`` is cubic). In a
    non-redundant layout (``n == k``) the torques are no variables: the coefficients are
    then ``A^-1 m`` etc. and ``tau = m a + c sdot^2 + d sdot + g``.
    """
    direct = n == k
    opti = ca.Opti()
    v = opti.variable(N + 1)
    a = opti.variable(N + 1)
    h = opti.variable(N)
    lam = opti.variable(N)
    tau = [None] * 3 if direct else [opti.variable(n, N) for _ in range(3)]
    P = {name: opti.parameter(N) for name in ("ds", "J", "dsm")}
    P.update({name: opti.parameter() for name in ("v0", "vN", "vmax")})
    for name in ("kv", "kt", "bv"):
        P[name] = opti.parameter(n)
    for end in (0, 1, 2):
        for name in ("m", "c", "g", "d"):
            P[f"{name}{end}"] = opti.parameter(k, N)
        P[f"A{end}"] = opti.parameter(k * n, N)
        for name in ("rate", "lo", "hi", "tc"):
            P[f"{name}{end}"] = opti.parameter(n, N)
    P["R"] = opti.parameter(n, N)
    P["join"] = opti.parameter(n, max(N - 1, 1))
    a0, a1, v0, v1 = a[:-1], a[1:], v[:-1], v[1:]
    opti.subject_to(v1 - v0 == h * (a0 + a1) / 2)
    opti.subject_to(P["ds"] == h * v0 + h**2 * (2 * a0 + a1) / 6)
    opti.subject_to(v[0] == P["v0"])
    opti.subject_to(v[-1] == P["vN"])
    opti.subject_to(a[0] == 0)
    opti.subject_to(a[-1] == 0)
    opti.subject_to(opti.bounded(0, v, ca.inf))
    opti.subject_to(opti.bounded(1e-9, h, ca.inf))
    opti.subject_to(opti.bounded(0, lam, 1))
    T = lam * h  # the middle of the interval's s span: s, sdot, sddot there
    da = a1 - a0
    opti.subject_to(P["dsm"] == v0 * T + a0 * T**2 / 2 + da * lam * T**2 / 6)
    vm = v0 + a0 * T + da * lam * T / 2
    am = a0 + da * lam
    if jerk:
        opti.subject_to(opti.bounded(-ca.inf, a1 - a0 - P["J"] * h, 0))
        opti.subject_to(opti.bounded(-ca.inf, a0 - a1 - P["J"] * h, 0))
    vv, aa = [v0, v1, vm], [a0, a1, am]
    for end in (0, 1, 2):
        b = vv[end] ** 2
        w = P[f"m{end}"] * ca.repmat(aa[end].T, k, 1) + P[f"c{end}"] * ca.repmat(b.T, k, 1)
        w = w + P[f"g{end}"] + P[f"d{end}"] * ca.repmat(vv[end].T, k, 1)
        if direct:
            tau[end] = w
        else:
            Aw = 0
            for j in range(n):
                Aw = Aw + P[f"A{end}"][j * k : (j + 1) * k, :] * ca.repmat(tau[end][j, :], k, 1)
            opti.subject_to(ca.vec(Aw - w) == 0)
        qd = P[f"rate{end}"] * ca.repmat(vv[end].T, n, 1)
        drive = tau[end] + ca.repmat(P["bv"], 1, N) * qd
        opti.subject_to(opti.bounded(P[f"lo{end}"], drive, P[f"hi{end}"]))
        if voltage:
            volts = ca.repmat(P["kv"], 1, N) * qd + ca.repmat(P["kt"], 1, N) * tau[end]
            vmax = ca.repmat(P["vmax"], n, N)
            opti.subject_to(opti.bounded(-vmax, volts, vmax))
    if rate:
        smooth = [tau[e] - P[f"tc{e}"] for e in (0, 1, 2)]
        for change, dt in ((smooth[2] - smooth[0], T), (smooth[1] - smooth[2], h - T)):
            Rh = P["R"] * ca.repmat(dt.T, n, 1)
            opti.subject_to(opti.bounded(-ca.inf, change - Rh, 0))
            opti.subject_to(opti.bounded(-ca.inf, -change - Rh, 0))
        if joined and N > 1:  # continuous torques across the grid points marked
            step = smooth[0][:, 1:] - smooth[1][:, :-1]
            opti.subject_to(opti.bounded(-P["join"], step, P["join"]))
    duration = ca.sum1(h)
    if direct:
        opti.minimize(duration)
    else:
        reg = 1e-6 * (ca.sumsqr(tau[0]) + ca.sumsqr(tau[1]) + ca.sumsqr(tau[2])) / (N * n)
        opti.minimize(duration + reg)
    # one IPOPT instance per problem shape (expanded to SX, derivatives built once); the
    # Opti only assembles the parameter vector and the bounds that depend on it
    nlp = {"x": opti.x, "p": opti.p, "f": opti.f, "g": opti.g}
    opts = {**IPOPT_OPTIONS, "expand": True, "ipopt.max_iter": 1000}
    warm = {
        **opts,
        "ipopt.warm_start_init_point": "yes",
        "ipopt.mu_init": 1e-6,
        "ipopt.warm_start_bound_push": 1e-9,
        "ipopt.warm_start_mult_bound_push": 1e-9,
    }
    solvers = (ca.nlpsol("jerk_topp", "ipopt", nlp, opts),
               ca.nlpsol("jerk_topp_warm", "ipopt", nlp, warm))  # fmt: skip
    bounds = ca.Function("jerk_bounds", [opti.p], [opti.lbg, opti.ubg])
    unpack = ca.Function("jerk_unpack", [opti.x, opti.p], [v, a, h, lam, *tau])
    return opti, v, a, h, lam, tau, P, solvers, bounds, unpack


def _solve(pd, pm, lim: TorqueLimits, point, vr, bv, jerk, rate_f, rate, joined, v0, vN,
           start):  # fmt: skip
    """One solve (``pm``: the path's dynamics at the intervals' middles); returns
    ``(status, text, values, stats)``."""
    t_build = time.perf_counter()
    N = pd.size - 1
    n, k = pd.n, pd.A.shape[1]
    shape = (vr is not None, jerk is not None, rate is not None, joined is not None)
    opti, v, a, h, lam, tau, P, solvers, bounds, unpack = _jerk_nlp(N, k, n, *shape)
    opti.set_value(P["ds"], np.diff(pd.s))
    opti.set_value(P["dsm"], pm.s - pd.s[:-1])
    opti.set_value(P["v0"], v0)
    opti.set_value(P["vN"], vN)
    opti.set_value(P["J"], np.full(N, 0.0 if jerk is None else jerk * (1 - RATE_MARGIN)))
    c = lim.centre
    for end, pts in ((0, slice(0, N)), (1, slice(1, N + 1))):
        f = point[pts][:, None]
        opti.set_value(P[f"lo{end}"], (c + (lim.lo - c) * f).T)
        opti.set_value(P[f"hi{end}"], (c + (lim.hi - c) * f).T)
        _set_terms(opti, P, end, pd.A[pts], (*pd.coefficients(end, pts), pd.viscous[pts]))
        opti.set_value(P[f"rate{end}"], pd.rate[pts].T)
        opti.set_value(P[f"tc{end}"], start["tc"][end].T)
    f = np.minimum(point[:-1], point[1:])[:, None]
    opti.set_value(P["lo2"], (c + (lim.lo - c) * f).T)
    opti.set_value(P["hi2"], (c + (lim.hi - c) * f).T)
    _set_terms(opti, P, 2, pm.A, (pm.m, pm.c, pm.g, pm.viscous))
    opti.set_value(P["rate2"], pm.rate.T)
    opti.set_value(P["tc2"], start["tc"][2].T)
    opti.set_value(P["bv"], np.zeros(n) if bv is None else bv)
    R = 0.0 if rate is None else rate * (1 - RATE_MARGIN)
    opti.set_value(P["R"], np.tile(R * rate_f, (n, 1)))
    join = np.zeros((n, max(N - 1, 1)))
    if joined is not None:
        join[:, : N - 1] = np.where(joined[1:-1], 0.0, 1e6)[None, :]
    opti.set_value(P["join"], join)
    if vr is None:
        opti.set_value(P["kv"], np.zeros(n))
        opti.set_value(P["kt"], np.zeros(n))
        opti.set_value(P["vmax"], 1.0)
    else:
        opti.set_value(P["kv"], vr.volts_per_rad_s)
        opti.set_value(P["kt"], vr.volts_per_nm)
        opti.set_value(P["vmax"], vr.limit)
    opti.set_initial(v, start["v"])
    opti.set_initial(a, start["a"])
    opti.set_initial(h, start["h"])
    if n != k:
        opti.set_initial(tau[0], start["tau0"].T)
        opti.set_initial(tau[1], start["tau1"].T)
        opti.set_initial(tau[2], start["taum"].T)
    opti.set_initial(lam, start["lam"])
    p = opti.value(opti.p)
    x0 = opti.value(opti.x, opti.initial())
    lbg, ubg = bounds(p)
    build = time.perf_counter() - t_build
    t0 = time.perf_counter()
    duals = start.get("duals")
    if duals is None:
        solver = solvers[0]
        sol = solver(x0=x0, p=p, lbg=lbg, ubg=ubg)
    else:  # a re-solve from the last solution and its multipliers
        solver = solvers[1]
        sol = solver(x0=x0, p=p, lbg=lbg, ubg=ubg, lam_x0=duals[0], lam_g0=duals[1])
    st = solver.stats()
    text = str(st.get("return_status", "unknown"))
    stats = SolverStats("ipopt", int(st.get("iter_count", 0)), time.perf_counter() - t0, build,
                        text)  # fmt: skip
    parts = [np.asarray(z) for z in unpack(sol["x"], p)]
    out = {
        "v": parts[0].ravel(),
        "a": parts[1].ravel(),
        "h": parts[2].ravel(),
        "lam": parts[3].ravel(),
        "tau0": parts[4].reshape(n, N).T,
        "tau1": parts[5].reshape(n, N).T,
        "taum": parts[6].reshape(n, N).T,
        "duals": (sol["lam_x"], sol["lam_g"]),
    }
    return ipopt_status(text), text, out, stats


def _set_terms(opti, P, end: int, A: np.ndarray, terms) -> None:
    """The wrench's coefficients ``m c g d`` and ``A`` at one end of every interval; in a
    non-redundant layout the torques' (``A^-1`` of each)."""
    N, k, n = A.shape
    if n == k:
        terms = [np.linalg.solve(A, z[:, :, None])[:, :, 0] for z in terms]
    for name, val in zip("mcgd", terms, strict=True):
        opti.set_value(P[f"{name}{end}"], val.T)
    opti.set_value(P[f"A{end}"], A.transpose(2, 1, 0).reshape(n * k, N))


# ----------------------------------------------------------------------------- planner
def plan_path_jerk(
    robot,
    path: Path | list,
    jerk: float | None = None,
    torque_rate: float | None = None,
    *,
    max_duration: float | None = None,
    end_points: int = 12,
    margin_iterations: int = 12,
    **plan_path_kwargs,
) -> JerkPlan | Plan:
    """The fastest motion along ``path`` within the torque limits and a jerk / torque-rate bound.

    First :func:`~rppm_opt.planning.time_optimal.plan_path` (with ``plan_path_kwargs``:
    ``limits``, ``voltage``, ``grid``, ``load``, ``friction``, ...), then, on its grid and
    from its solution, the jerk-limited problem of this module's docstring: the path
    acceleration linear in time on each interval (zero at both ends), so the path jerk
    ``d^3 s/dt^3`` is constant per interval and bounded exactly, ``|jerk| <= jerk``; each
    joint's torque (less its Coulomb share) changes by at most ``torque_rate * h`` over an
    interval, tightened until its finely sampled rate keeps ``torque_rate``. The plan is
    re-checked between its grid points (:func:`~rppm_opt.planning.check_plan`) and
    re-solved with the limits scaled down where it oversteps them.

    Args:
        robot: the :class:`rppm_opt.RPPM`.
        path: a :class:`Path` or a list of poses.
        jerk: bound on ``|d^3 s / dt^3|``, 1/s^3 (``None``: none).
        torque_rate: bound on every joint's ``|d tau / dt|``, N m/s (``None``: none); a
            non-redundant layout only.
        max_duration: the longest the motion may take, s (``None``: any); a plan that the
            bounds make longer is ``"infeasible"``.
        end_points: grid points added to the first and last interval of the first stage's
            grid, halving their distance to the end each time: from rest the path
            acceleration ramps up within ``a / J`` of time, where ``s`` is ``~ J t^3 / 6``,
            far inside one interval (without them the ramp takes the whole first interval
            and the duration converges like the square root of the grid step).
        margin_iterations: most re-solves after a check that oversteps a limit or the
            torque rate; a plan that still does has status ``"iteration_limit"``.
        plan_path_kwargs: passed on to :func:`plan_path` (``objective`` is ``"time"``).

    Returns:
        A :class:`JerkPlan` (``rates``: :func:`measure_motion` of it;
        ``unlimited_duration``: :func:`plan_path`'s), or, where that first stage is not
        optimal, its plan. Infeasible bounds, a solver failure or a plan that still
        oversteps after the re-solves are its ``status``, with a message, not errors.

    Raises:
        InvalidSettingError: neither bound given; a bound or ``max_duration`` that is not
            a positive finite number; ``torque_rate`` on a redundant layout; anything
            :func:`plan_path` refuses.
        PlanningError, PathError, UnreachablePoseError, SingularPoseError: what
            :func:`plan_path` raises on its arguments (see there).
    """
    jerk = _bound(jerk, "jerk (1/s^3)")
    torque_rate = _bound(torque_rate, "torque rate (N m/s)")
    if jerk is None and torque_rate is None:
        raise InvalidSettingError("plan_path_jerk needs a jerk or a torque_rate bound; got none")
    max_duration = _bound(max_duration, "max_duration (s)")
    margin_iterations = _count(margin_iterations, "margin_iterations", 0, 100)
    end_points = _count(end_points, "end_points", 0, 40)
    if torque_rate is not None and len(robot.actuated) != robot.dof:
        raise InvalidSettingError(
            f"torque_rate needs a non-redundant layout ({robot.dof} actuated joints); "
            f"this one actuates {len(robot.actuated)}: {', '.join(robot.actuated)}"
        )
    t_start = time.perf_counter()
    if not isinstance(path, Path):
        path = Path.waypoints(path)
    base = plan_path(robot, path, **plan_path_kwargs)
    if not base.ok:
        return base
    # a pure jerk bound alone takes this long: no torque limit makes it faster (the
    # time-optimal plan's duration is no such bound: it carries its grid's error)
    if max_duration is not None and jerk is not None:
        t_min = min_jerk_duration(jerk)
        if t_min > max_duration:
            return _failed(base, "infeasible", (
                f"the jerk bound {jerk:g} 1/s^3 alone needs at least {t_min:.4g} s to cover "
                f"the path (rest to rest, (32 / J)^(1/3)), more than max_duration "
                f"{max_duration:g} s"), t_start)  # fmt: skip
    v0 = float(plan_path_kwargs.get("sdot_start", 0.0))
    vN = float(plan_path_kwargs.get("sdot_end", 0.0))
    dyn = _dynamics(robot, base.params)
    s_grid = _end_refined(base.s, end_points)
    pd = path_dynamics(robot, path, s_grid, base.load, base.params, base.friction)
    lim = base.limits
    fc = _plan_limits(robot, plan_path_kwargs.get("limits", TAU_MAX), dyn, base.friction)[1]
    vr = base.voltage
    bv = base.viscous
    N = pd.size - 1
    n = pd.n
    # the Coulomb share of the torques at both ends of each interval (taken off the rate)
    load = np.zeros(pd.A.shape[1]) if base.load is None else base.load
    pinv = np.linalg.pinv(pd.A)
    tc0 = np.einsum("njk,nk->nj", pinv[:-1], pd.g[:-1] - load)
    tc1 = np.einsum("njk,nk->nj", pinv[1:], pd.g_left[1:] - load)
    # the path at the middle of each interval's s span (limits and torque rate there too)
    pm = path_dynamics(robot, path, 0.5 * (pd.s[:-1] + pd.s[1:]), base.load, base.params,
                       base.friction)  # fmt: skip
    tcm = np.einsum("njk,nk->nj", np.linalg.pinv(pm.A), pm.g - load)
    # the start: the time-optimal plan on the refined grid (b = sdot^2 linear in s inside
    # its intervals, the torques interpolated)
    b = np.interp(s_grid, base.s, base.sdot**2)
    sd0 = np.sqrt(np.maximum(b, 0.0))
    h0 = 2 * np.diff(s_grid) / np.maximum(sd0[:-1] + sd0[1:], 1e-300)
    a_int = np.diff(b) / (2 * np.diff(s_grid))
    a_grid = np.concatenate([[0.0], 0.5 * (a_int[:-1] + a_int[1:]), [0.0]])
    tq = np.stack([np.interp(s_grid, base.s, base.torques[:, j]) for j in range(n)], axis=1)
    start = {"v": sd0, "a": a_grid, "h": np.maximum(h0, 1e-6),
             "tau0": tq[:-1], "tau1": tq[1:], "taum": 0.5 * (tq[:-1] + tq[1:]),
             "lam": np.full(N, 0.5), "tc": (tc0, tc1, tcm)}  # fmt: skip
    joined = None
    if torque_rate is not None and path.breakpoints:
        bp = np.asarray(path.breakpoints)
        joined = np.min(np.abs(pd.s[:, None] - bp[None, :]), axis=1) < 1e-12
        if not joined[1:-1].any():
            joined = None
    limit_sdot = limit_curve(pd, lim).sdot_max
    point = np.ones(N + 1)
    rate_f = np.ones(N)
    vscale = 1.0
    plan = None
    lim_k = TorqueLimits(lim.centre + (lim.lo - lim.centre) * (1 - SOLVE_MARGIN),
                         lim.centre + (lim.hi - lim.centre) * (1 - SOLVE_MARGIN))  # fmt: skip
    if jerk is not None and torque_rate is not None:
        # both bounds: start from the jerk-limited motion (IPOPT finds the joint problem's
        # feasible set from there far more reliably than from the time-optimal one)
        vr_k = None if vr is None else vr.scaled(1 - SOLVE_MARGIN)
        status, _, out, _ = _solve(pd, pm, lim_k, point, vr_k, bv, jerk, rate_f, None, None,
                                   v0, vN, start)  # fmt: skip
        if status is MotionStatus.OPTIMAL:
            start = {**out, "tc": (tc0, tc1, tcm), "duals": None}
    for _ in range(margin_iterations + 1):
        vr_k = None if vr is None else vr.scaled(vscale * (1 - SOLVE_MARGIN))
        status, text, out, stats = _solve(pd, pm, lim_k, point, vr_k, bv, jerk, rate_f,
                                          torque_rate, joined, v0, vN, start)  # fmt: skip
        if status is not MotionStatus.OPTIMAL:
            what = _bounds_text(jerk, torque_rate)
            why = f"IPOPT: {text} on the problem with {what}"
            if status is MotionStatus.INFEASIBLE:
                why = (f"IPOPT found no motion along the path that keeps {what} within the "
                       f"limits ({text}, a local verdict)")  # fmt: skip
            return _failed(base, status.value, why, t_start, stats)
        plan = _jerk_plan(robot, path, pd, base, out, lim, vr, fc, bv, dyn, stats, jerk,
                          torque_rate, limit_sdot)  # fmt: skip
        start = {**out, "tc": (tc0, tc1, tcm)}
        chk = check_plan(plan)
        rates = measure_motion(plan) if torque_rate is not None else None
        rate_over = None
        if rates is not None:
            rate_over = rates.interval_torque_rates > torque_rate * (1 + CHECK_TOL)
        plan = _replace(plan, check=chk, rates=rates, margin=min(float(point.min()), vscale))
        if chk.ok and (rate_over is None or not rate_over.any()):
            break
        if not (np.isfinite(chk.max_torque_ratio) and np.isfinite(chk.max_voltage_ratio)):
            break
        r = np.maximum(chk.interval_ratios, chk.interval_model_ratios)
        over = np.where(r > 1 + CHECK_TOL, r * (1 + 1e-4), 1.0)
        at_point = np.ones(N + 1)
        at_point[:-1] = np.maximum(at_point[:-1], over)
        at_point[1:] = np.maximum(at_point[1:], over)
        point = point / at_point
        if chk.max_voltage_ratio > 1 + CHECK_TOL:
            vscale /= chk.max_voltage_ratio * (1 + 1e-4)
        if rate_over is not None and rate_over.any():
            ratio = rates.interval_torque_rates / torque_rate
            rate_f = np.where(rate_over, rate_f / (ratio * (1 + 1e-3)), rate_f)
    if plan.rates is None:
        plan = _replace(plan, rates=measure_motion(plan))
    done = plan.check.ok and (
        torque_rate is None or np.all(plan.rates.interval_torque_rates <= torque_rate)
    )
    if not done:
        c = plan.check
        return _replace(
            plan,
            status="iteration_limit",
            duration=np.inf,
            solve_time=time.perf_counter() - t_start,
            message=(
                f"after {margin_iterations} re-solves the jerk-limited plan still oversteps "
                f"(torque ratio {c.max_torque_ratio:.4g}, voltage ratio "
                f"{c.max_voltage_ratio:.4g}, torque rate "
                f"{float(plan.rates.max_torque_rate.max()):.4g} N m/s); use a finer grid"
            ),
        )
    if max_duration is not None and plan.duration > max_duration:
        return _failed(base, "infeasible", (
            f"with {_bounds_text(jerk, torque_rate)} the fastest motion along the path takes "
            f"{plan.duration:.4g} s, more than max_duration {max_duration:g} s"), t_start,
            plan.stats)  # fmt: skip
    return _replace(plan, solve_time=time.perf_counter() - t_start)


def _end_refined(s: np.ndarray, count: int) -> np.ndarray:
    """``s`` with ``count`` points in its first and last intervals, halving towards the ends."""
    if count == 0:
        return s
    half = 0.5 ** np.arange(1, count + 1)
    lo = s[0] + (s[1] - s[0]) * half
    hi = s[-1] - (s[-1] - s[-2]) * half
    return np.unique(np.concatenate([s, lo, hi]))


def _bounds_text(jerk, torque_rate) -> str:
    parts = []
    if jerk is not None:
        parts.append(f"the jerk bound {jerk:g} 1/s^3")
    if torque_rate is not None:
        parts.append(f"the torque-rate bound {torque_rate:g} N m/s")
    return " and ".join(parts)


def _replace(plan: JerkPlan, **changes) -> JerkPlan:
    return JerkPlan(**{**{f.name: getattr(plan, f.name) for f in fields(plan)}, **changes})


def _failed(base: Plan, status: str, message: str, t_start: float, stats=None) -> JerkPlan:
    """A plan with no motion: ``status`` and ``message``, the first stage's grid."""
    N1, k = base.s.size, base.poses.shape[1]
    nan = np.full((N1, k), np.nan)
    values = {f.name: getattr(base, f.name) for f in fields(base)}
    values.update(
        status=status, message=message, duration=np.inf, poses=nan, twists=nan.copy(),
        accels=nan.copy(), torques=np.full_like(base.torques, np.nan), voltages=None,
        sdot=np.full(N1, np.nan), a=np.full(N1 - 1, np.nan), check=None, infeasible_at=None,
        stats=stats or base.stats, solve_time=time.perf_counter() - t_start,
        unlimited_duration=base.duration, unlimited_solve_time=base.solve_time,
    )  # fmt: skip
    return JerkPlan(**values)


def _jerk_plan(robot, path, pd, base, out, lim, vr, fc, bv, dyn, stats, jerk, torque_rate,
               limit_sdot) -> JerkPlan:  # fmt: skip
    """The plan of a solution: its motion integrated exactly from ``h`` and ``sddot``."""
    k = robot.dof
    h, a = out["h"], out["a"]
    jk = np.diff(a) / h
    # s, sdot at the grid points from the piecewise-linear acceleration (continuous motion;
    # the solver's own values agree to its tolerance)
    v = np.concatenate([[out["v"][0]], out["v"][0] + np.cumsum(h * (a[:-1] + a[1:]) / 2)])
    s = np.concatenate([[pd.s[0]], pd.s[0] + np.cumsum(h * v[:-1] + h**2 * (2 * a[:-1] + a[1:])
                                                       / 6)])  # fmt: skip
    t = np.concatenate([[0.0], np.cumsum(h)])
    sd = np.maximum(v, 0.0)
    x, dx, ddx = path(np.clip(s, 0.0, 1.0))
    x, dx, ddx = x[:, :k], dx[:, :k], ddx[:, :k]
    tau = np.vstack([out["tau0"], out["tau1"][-1:]])
    rates = pd.rate * sd[:, None]
    tau_v = np.zeros_like(rates) if bv is None else bv * rates
    W = pd.wrench(a, sd**2) + np.einsum("nkj,nj->nk", pd.A, tau_v)
    ratios, sat = _saturation(robot, pd.A, W, lim)
    law = vr or _drive_voltage(voltage_range(robot, True), dyn, bv is not None)
    volts = law.voltage(rates, tau + fc * np.sign(rates))
    return JerkPlan(
        "optimal", "", "path", float(t[-1]), t, x, dx * sd[:, None],
        dx * a[:, None] + ddx * (sd**2)[:, None], tau, volts, lim, vr, sat, ratios, robot,
        base.load, s, sd, np.diff(v) / h, limit_sdot, None, stats, path=path,
        params=base.params, viscous=bv, friction=base.friction, sddot=a, jerk=jk,
        jerk_bound=jerk, torque_rate_bound=torque_rate, unlimited_duration=base.duration,
        unlimited_solve_time=base.solve_time,
    )  # fmt: skip
