"""Free-time point-to-point motion: a direct collocation OCP solved by IPOPT.

States are the pose ``x`` and the twist ``v`` (``k`` components each), controls the ``n``
actuator torques. On ``N`` intervals of length ``h = T / N`` (``T`` a decision variable) the
acceleration ``u`` is linear on each interval, so the motion is a C2 cubic spline and the
transcription integrates it exactly::

    v_{i+1} = v_i + h (u_i + u_{i+1}) / 2,
    x_{i+1} = x_i + h v_i + h^2 (2 u_i + u_{i+1}) / 6.

The dynamics are imposed at the nodes in the implicit form
``M(x_i) u_i + h(x_i, v_i) + w_load = A(x_i) tau_i`` (no mass-matrix inverse; ``w_load`` is
a constant wrench the platform must exert on a payload or tool), with

- torque limits ``lo <= tau_i <= hi``;
- the voltage range ``|k_v qdot(x_i, v_i) + k_t tau_i| <= V_max``;
- path constraints ``c(x_i) >= 0`` from the model (joint travel, distance from
  singularities), each named for the diagnostics;
- the start and goal poses and twists.

Objectives: ``"time"`` (``T``), ``"energy"`` (copper loss ``int sum_j r_j tau_j^2 dt`` at a
fixed duration) or ``"weighted"`` (``T + weight * energy``). The problem is built once per
:class:`PointToPoint` and turned into a :class:`casadi.Function` with ``Opti.to_function``;
every :meth:`PointToPoint.solve` calls it with new boundary values and an initial guess
(the last solution by default: a warm start).

Reference: Kelly, "An introduction to trajectory optimization: how to do your own direct
collocation", SIAM Review 59(4), 2017 (trapezoidal collocation); Andersson et al.,
"CasADi", Math. Prog. Comp. 11, 2019 (Opti).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from rppm_opt.errors import InvalidInputError, InvalidSettingError, NonFiniteInputError, ShapeError
from rppm_opt.problems import _checks
from rppm_opt.problems.limits import torque_limits
from rppm_opt.problems.topp import (
    IPOPT_OPTIONS,
    MotionStatus,
    SolverStats,
    VoltageRange,
    _status_of,
)

__all__ = ["MotionModel", "MoveResult", "PointToPoint"]

OBJECTIVES = ("time", "energy", "weighted")


@dataclass(frozen=True)
class MotionModel:
    """The machine as CasADi functions of the pose ``x`` and twist ``v``.

    Attributes:
        mass_matrix: ``x -> M`` (``k x k``).
        velocity_terms: ``(x, v) -> h`` (``k``), quadratic in ``v``.
        wrench_matrix: ``x -> A`` (``k x n``).
        joint_rates: ``(x, v) -> qdot`` of the actuated joints (for the voltage range).
        path_constraints: ``x -> c`` that must stay ``>= 0`` (``None``: none).
        constraint_names: one name per component of ``c``.
        friction_wrench: ``(x, v) -> w_f`` (``k``), the passive joints' friction the drives
            must overcome (``None``: frictionless).
    """

    mass_matrix: ca.Function
    velocity_terms: ca.Function
    wrench_matrix: ca.Function
    joint_rates: ca.Function | None = None
    path_constraints: ca.Function | None = None
    constraint_names: tuple[str, ...] = ()
    friction_wrench: ca.Function | None = None

    @property
    def k(self) -> int:
        return int(self.wrench_matrix.size1_out(0))

    @property
    def n(self) -> int:
        return int(self.wrench_matrix.size2_out(0))


@dataclass(frozen=True, eq=False)
class MoveResult:
    """A point-to-point motion and how it was found.

    Attributes:
        status: :class:`MotionStatus`.
        message: what went wrong and where (empty when optimal).
        t: ``(N + 1,)`` time grid.
        x, v, u: ``(N + 1, k)`` poses, twists and accelerations at the nodes.
        tau: ``(N + 1, n)`` joint torques.
        voltages: ``(N + 1, n)`` motor voltages (``None`` without a voltage range).
        duration: ``T``, s.
        energy: copper loss over the motion, J (with the model's weights).
        infeasible_at: time of the worst violation when not optimal (``None`` otherwise).
        stats: solver statistics.
    """

    status: MotionStatus
    message: str
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    u: np.ndarray
    tau: np.ndarray
    voltages: np.ndarray | None
    duration: float
    energy: float
    infeasible_at: float | None
    stats: SolverStats
    extras: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status is MotionStatus.OPTIMAL


class PointToPoint:
    """A free-time point-to-point OCP, built once and re-solved warm.

    Args:
        model: the machine's functions.
        limits: torque limits.
        intervals: collocation intervals ``N``.
        objective: ``"time"``, ``"energy"`` (needs ``duration`` in :meth:`solve`) or
            ``"weighted"``.
        weight: energy weight of ``"weighted"`` (s/J).
        voltage: the amplifiers' range (``None``: none).
        copper_loss: ``r_j`` per joint, W/(N m)^2 (``R / (N K_T)^2``; 1 by default).
        duration_bounds: bounds of ``T``, s.
        options: extra IPOPT/CasADi options.
        viscous: ``(n,)`` viscous friction of the drives, N m s/rad: the bounds then hold
            ``lo <= tau + b qdot <= hi`` (exact: ``qdot`` is the model's joint rates of the
            state). None: none.
    """

    def __init__(
        self,
        model: MotionModel,
        limits: Any,
        intervals: int = 20,
        objective: str = "time",
        weight: float = 1.0,
        voltage: VoltageRange | None = None,
        copper_loss: Any = None,
        duration_bounds: tuple[float, float] = (0.02, 30.0),
        options: dict | None = None,
        viscous: Any = None,
    ) -> None:
        if objective not in OBJECTIVES:
            raise InvalidSettingError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
        if voltage is not None and model.joint_rates is None:
            raise ShapeError("a voltage range needs the model's joint_rates function")
        visc = None if viscous is None else np.broadcast_to(np.asarray(viscous, float),
                                                               (model.n,)).copy()  # fmt: skip
        if visc is not None and not np.any(visc):
            visc = None
        if visc is not None and model.joint_rates is None:
            raise ShapeError("viscous friction needs the model's joint_rates function")
        self.viscous = visc
        self.model = model
        self.objective = objective
        self.intervals = _checks.count(intervals, "intervals")
        self.voltage = voltage
        self.limits = torque_limits(limits, model.n)
        k, n, N = model.k, model.n, self.intervals
        self.k, self.n = k, n
        r = np.ones(n) if copper_loss is None else np.broadcast_to(copper_loss, (n,)).astype(float)
        self.copper_loss = r
        t0 = time.perf_counter()
        opti = ca.Opti()
        X, V, U = (opti.variable(k, N + 1) for _ in range(3))
        TAU = opti.variable(n, N + 1)
        T = opti.variable()
        p = {
            "x0": opti.parameter(k),
            "v0": opti.parameter(k),
            "x1": opti.parameter(k),
            "v1": opti.parameter(k),
            "w": opti.parameter(k),
            "lo": opti.parameter(n),
            "hi": opti.parameter(n),
            "vmax": opti.parameter(),
            "T": opti.parameter(),
        }
        h = T / N
        opti.subject_to(V[:, 1:] == V[:, :-1] + h / 2 * (U[:, :-1] + U[:, 1:]))
        opti.subject_to(
            X[:, 1:] == X[:, :-1] + h * V[:, :-1] + h**2 / 6 * (2 * U[:, :-1] + U[:, 1:])
        )
        Mm = model.mass_matrix.map(N + 1)(X)
        Hm = model.velocity_terms.map(N + 1)(X, V)
        Am = model.wrench_matrix.map(N + 1)(X)
        if model.friction_wrench is not None:
            Hm = Hm + model.friction_wrench.map(N + 1)(X, V)
        for i in range(N + 1):
            Mi = Mm[:, i * k : (i + 1) * k]
            Ai = Am[:, i * n : (i + 1) * n]
            opti.subject_to(Mi @ U[:, i] + Hm[:, i] + p["w"] == Ai @ TAU[:, i])
        drive = TAU
        if visc is not None:
            Qv = model.joint_rates.map(N + 1)(X, V)
            drive = TAU + ca.repmat(ca.DM(visc), 1, N + 1) * Qv
        opti.subject_to(
            opti.bounded(ca.repmat(p["lo"], 1, N + 1), drive, ca.repmat(p["hi"], 1, N + 1))
        )
        if voltage is not None:
            Q = model.joint_rates.map(N + 1)(X, V)
            volts = ca.repmat(ca.DM(voltage.volts_per_rad_s), 1, N + 1) * Q
            volts = volts + ca.repmat(ca.DM(voltage.volts_per_nm), 1, N + 1) * TAU
            vmax = ca.repmat(p["vmax"], n, N + 1)
            opti.subject_to(opti.bounded(-vmax, volts, vmax))
        if model.path_constraints is not None:
            opti.subject_to(ca.vec(model.path_constraints.map(N + 1)(X)) >= 0)
        opti.subject_to(X[:, 0] == p["x0"])
        opti.subject_to(V[:, 0] == p["v0"])
        opti.subject_to(X[:, -1] == p["x1"])
        opti.subject_to(V[:, -1] == p["v1"])
        lo_T, hi_T = duration_bounds
        wq = np.ones(N + 1)
        wq[[0, -1]] = 0.5
        energy = h * ca.sum2(ca.DM(wq).T * ca.sum1(ca.repmat(ca.DM(r), 1, N + 1) * TAU**2))
        if objective == "energy":
            opti.subject_to(p["T"] == T)
            opti.minimize(energy)
        else:
            opti.subject_to(opti.bounded(lo_T, T, hi_T))
            # a tiny torque regulariser makes the redundant distribution unique
            reg = 1e-6 * h * ca.sumsqr(TAU)
            opti.minimize((T + reg) if objective == "time" else T + weight * energy)
        # a limited-memory Hessian: the model's second derivatives cost more than the
        # extra iterations (measured on the RPPM: ~2x faster per solve)
        opts = dict(IPOPT_OPTIONS)
        opts["ipopt.hessian_approximation"] = "limited-memory"
        opts.update(options or {})
        opti.solver("ipopt", opts)
        # placeholder values: with the parameters' default zeros CasADi would count the
        # torque and voltage bounds as equalities when it builds the solver (and warn)
        opti.set_value(p["lo"], -np.ones(n))
        opti.set_value(p["hi"], np.ones(n))
        opti.set_value(p["vmax"], 1.0)
        opti.set_value(p["T"], 1.0)
        names = ["x0", "v0", "x1", "v1", "w", "lo", "hi", "vmax", "T"]
        self._function = opti.to_function(
            "point_to_point",
            [p[q] for q in names] + [X, V, U, TAU, T],
            [X, V, U, TAU, T, energy],
            [*names, "X", "V", "U", "TAU", "T0"],
            ["X_opt", "V_opt", "U_opt", "TAU_opt", "T_opt", "energy"],
        )
        self.build_time = time.perf_counter() - t0
        self._last: MoveResult | None = None

    @property
    def function(self) -> ca.Function:
        """The solve as a :class:`casadi.Function` (boundary values + guess -> solution)."""
        return self._function

    def initial_guess(self, start, goal, duration: float) -> tuple[np.ndarray, ...]:
        """A minimum-jerk straight line from ``start`` to ``goal`` in ``duration``."""
        N = self.intervals
        s = np.linspace(0.0, 1.0, N + 1)
        blend = s**3 * (10 - 15 * s + 6 * s * s)
        dblend = 30 * s**2 * (1 - s) ** 2 / duration
        ddblend = 60 * s * (1 - s) * (1 - 2 * s) / duration**2
        d = np.asarray(goal, float) - np.asarray(start, float)
        X = np.asarray(start, float)[:, None] + d[:, None] * blend
        # small non-zero torques: from an all-zero guess of a move that leaves some pose
        # components unchanged IPOPT has stopped with Not_Enough_Degrees_Of_Freedom
        tau = np.tile((1e-2 * self.limits.half_range)[:, None], (1, N + 1))
        return X, d[:, None] * dblend, d[:, None] * ddblend, tau, duration

    def solve(
        self,
        start,
        goal,
        v_start=None,
        v_goal=None,
        wrench=None,
        duration: float | None = None,
        initial: MoveResult | str | None = None,
        limit_scale: float = 1.0,
        voltage_scale: float = 1.0,
    ) -> MoveResult:
        """Solve for one start and goal.

        Args:
            start, goal: poses (``k`` values).
            v_start, v_goal: boundary twists (zero by default).
            wrench: constant wrench the platform exerts on a payload (``w_load``), ``k``
                values.
            duration: the fixed ``T`` of ``"energy"``; the initial guess's ``T`` otherwise.
            initial: ``None`` (the last solution when there is one, else a straight
                line), ``"line"`` (a straight line) or a :class:`MoveResult`.
            limit_scale: scale of the torque limits about their centre (1: as given).
            voltage_scale: scale of the voltage range.
        """
        k = self.k
        x0, x1 = _vec(start, k, "start"), _vec(goal, k, "goal")
        v0 = np.zeros(k) if v_start is None else _vec(v_start, k, "v_start")
        v1 = np.zeros(k) if v_goal is None else _vec(v_goal, k, "v_goal")
        w = np.zeros(k) if wrench is None else _vec(wrench, k, "wrench")
        if duration is not None:
            duration = _checks.setting(duration, "duration (s)")
        if self.objective == "energy" and duration is None:
            raise InvalidInputError(
                f"the energy objective needs a fixed duration, got duration={duration!r}"
            )
        guess = initial if initial is not None else self._last
        if isinstance(guess, MoveResult) and guess.ok:
            X, V, U = guess.x.T, guess.v.T, guess.u.T
            TAU, T0 = guess.tau.T, guess.duration
            if not np.allclose(X[:, 0], x0) or not np.allclose(X[:, -1], x1):
                # shift the last motion onto the new boundary values (keep its timing)
                s = np.linspace(0.0, 1.0, self.intervals + 1)
                X = X + (x0 - X[:, 0])[:, None] * (1 - s) + (x1 - X[:, -1])[:, None] * s
        else:
            T0 = duration if duration is not None else 0.5
            X, V, U, TAU, T0 = self.initial_guess(x0, x1, T0)
        if duration is not None:
            T0 = duration
        vmax = self.voltage.limit * voltage_scale if self.voltage is not None else 1.0
        c = self.limits.centre
        lo = c + (self.limits.lo - c) * limit_scale
        hi = c + (self.limits.hi - c) * limit_scale
        t0 = time.perf_counter()
        out = self._function(x0, v0, x1, v1, w, lo, hi, vmax, T0, X, V, U, TAU, T0)
        elapsed = time.perf_counter() - t0
        st = self._function.stats()
        text = str(st.get("return_status", "unknown"))
        stats = SolverStats("ipopt", int(st.get("iter_count", 0)), elapsed, self.build_time, text)
        Xs, Vs, Us, TAUs = (np.asarray(o).reshape(-1, self.intervals + 1) for o in out[:4])
        T = float(out[4])
        energy = float(out[5])
        t = np.linspace(0.0, T, self.intervals + 1)
        volts = None
        if self.voltage is not None:
            rates = np.asarray(self.model.joint_rates.map(self.intervals + 1)(Xs, Vs))
            volts = self.voltage.voltage(rates.T, TAUs.T)
        status = _status_of(text)
        message, where = "", None
        if status is not MotionStatus.OPTIMAL:
            where, message = self._where(Xs, Vs, Us, TAUs, t, w, lo, hi, vmax, x1, v1, text)
        res = MoveResult(
            status,
            message,
            t,
            Xs.T,
            Vs.T,
            Us.T,
            TAUs.T,
            volts,
            T if status is MotionStatus.OPTIMAL else np.inf,
            energy,
            where,
            stats,
        )
        if res.ok:
            self._last = res
        return res

    def _where(self, X, V, U, TAU, t, w, lo, hi, vmax, x1, v1, text):
        """The worst-violated constraint group at the returned point, and when."""
        N1 = self.intervals + 1
        m = self.model
        viol: dict[str, np.ndarray] = {}
        M = _stacked(m.mass_matrix.map(N1)(X), N1)
        A = _stacked(m.wrench_matrix.map(N1)(X), N1)
        H = np.asarray(m.velocity_terms.map(N1)(X, V))
        if m.friction_wrench is not None:
            H = H + np.asarray(m.friction_wrench.map(N1)(X, V))
        dyn = np.einsum("nij,jn->in", M, U) + H + w[:, None] - np.einsum("nij,jn->in", A, TAU)
        viol["dynamics (torque limits too small)"] = np.abs(dyn).max(axis=0)
        drive = TAU
        if self.viscous is not None:
            drive = TAU + self.viscous[:, None] * np.asarray(m.joint_rates.map(N1)(X, V))
        viol["torque limits"] = np.maximum(drive - hi[:, None], lo[:, None] - drive).max(axis=0)
        if self.voltage is not None:
            q = np.asarray(m.joint_rates.map(N1)(X, V))
            volts = self.voltage.voltage(q.T, TAU.T).T
            viol["voltage range"] = (np.abs(volts) - vmax).max(axis=0)
        if m.path_constraints is not None:
            c = np.asarray(m.path_constraints.map(N1)(X))
            for j, name in enumerate(m.constraint_names or range(c.shape[0])):
                viol[str(name)] = -c[j]
        viol["goal"] = np.zeros(N1)
        viol["goal"][-1] = max(np.abs(X[:, -1] - x1).max(), np.abs(V[:, -1] - v1).max())
        name, arr = max(viol.items(), key=lambda kv: float(np.max(kv[1])))
        i = int(np.argmax(arr))
        if float(arr[i]) <= 1e-6:
            return None, f"IPOPT: {text}"
        return float(t[i]), (
            f"IPOPT: {text}; worst violated: {name} by {float(arr[i]):.3g} at t = {t[i]:.3g} s "
            f"(node {i} of {N1 - 1})"
        )


def _stacked(out, N: int) -> np.ndarray:
    arr = np.asarray(out)
    r, cn = arr.shape
    return arr.reshape(r, cn // N, N, order="F").transpose(2, 0, 1)


def _vec(v, k: int, name: str) -> np.ndarray:
    arr = _checks.as_float_array(v, name).ravel()
    if arr.shape != (k,):
        raise ShapeError(f"{name} must have {k} components, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise NonFiniteInputError(f"{name} is not finite: {arr.tolist()}")
    return arr
