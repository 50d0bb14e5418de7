"""Free-time point-to-point motion: a direct collocation OCP solved by IPOPT, cold or warm.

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
:class:`PointToPoint` as one NLP (:func:`casadi.nlpsol`, IPOPT, exact Hessian) whose data
(start and goal, twists, torque and voltage limits, load, duration) are all bounds, so every
:meth:`PointToPoint.solve` reuses it. The node constraints are one function of a node's
``(x, v, u, tau)``; their Jacobian and Lagrangian Hessian are taken per node and mapped
(block-diagonal), as generated C compiled once and cached on disk when a compiler is
present (CasADi's virtual machine otherwise: the same numbers, ~4x slower). A solve from
the last solution (the default) starts IPOPT from its primal and dual values with
:data:`WARM_START_OPTIONS`: a goal a few mm or mrad away takes a handful of iterations
rather than the ~30 of a cold solve from the straight line. The collocation has
neighbouring local optima (a torque switch a node earlier or later, ~1e-4 of the
duration); a warm re-solve follows the one of the last solution.

Reference: Kelly, "An introduction to trajectory optimization: how to do your own direct
collocation", SIAM Review 59(4), 2017 (trapezoidal collocation); Andersson et al.,
"CasADi", Math. Prog. Comp. 11, 2019; Waechter and Biegler, "On the implementation of an
interior-point filter line-search algorithm", Math. Prog. 106, 2006 (IPOPT, warm starts).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from rppm_opt.errors import InvalidInputError, InvalidSettingError, NonFiniteInputError, ShapeError
from rppm_opt.problems import _checks
from rppm_opt.problems.kernels import PURE_PYTHON_ENV, c_compiler, cache_root
from rppm_opt.problems.limits import torque_limits
from rppm_opt.problems.topp import (
    IPOPT_OPTIONS,
    MotionStatus,
    SolverStats,
    VoltageRange,
    ipopt_status,
)

__all__ = ["MotionModel", "MoveResult", "PointToPoint"]

OBJECTIVES = ("time", "energy", "weighted")

#: IPOPT's options for a re-solve from the last solution's primal and dual values: the
#: barrier parameter starts near its final value and the start is barely pushed off the
#: bounds, so the interior point stays where the last solution was (a nearby goal then
#: takes a handful of iterations instead of the ~30 of a cold solve).
WARM_START_OPTIONS = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.mu_init": 1e-9,
    "ipopt.warm_start_bound_push": 1e-9,
    "ipopt.warm_start_bound_frac": 1e-9,
    "ipopt.warm_start_slack_bound_push": 1e-9,
    "ipopt.warm_start_slack_bound_frac": 1e-9,
    "ipopt.warm_start_mult_bound_push": 1e-9,
    # the linear solver's analysis is redone every solve: without MC64 scaling and with
    # AMD ordering it costs less (~20 % of a warm solve of the 6-bar's move)
    "ipopt.mumps_pivot_order": 0,
    "ipopt.mumps_permuting_scaling": 0,
    "ipopt.mumps_scaling": 0,
}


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
        stats: solver statistics (``solver`` ``"ipopt (warm)"`` for a warm start).
        extras: the solver's multipliers ``lam_x`` and ``lam_g`` (a later warm start's
            duals).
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
        codegen: ``"auto"`` (the node functions' derivatives as generated C, compiled
            once and cached on disk, when a C compiler is present and
            ``RPPM_OPT_PURE_PYTHON`` is not set; CasADi's virtual machine otherwise),
            ``True`` (the same) or ``False`` (always the virtual machine). The answers are
            the same; the compiled ones ~4x faster.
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
        codegen: bool | str = "auto",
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
        self.k, self.n = model.k, model.n
        n = model.n
        r = np.ones(n) if copper_loss is None else np.broadcast_to(copper_loss, (n,)).astype(float)
        self.copper_loss = r
        self.duration_bounds = (float(duration_bounds[0]), float(duration_bounds[1]))
        self.codegen = _codegen_setting(codegen)
        t0 = time.perf_counter()
        self._build(r, weight, options)
        self.build_time = time.perf_counter() - t0
        self._last: MoveResult | None = None

    # ------------------------------------------------------------------------- the NLP
    def _node_constraints(self, z):
        """The constraints at one node of ``z = (x, v, u, tau)``: dynamics, drive, voltage,
        path (in this order; their bounds are set per solve)."""
        m, k = self.model, self.k
        x, v, u, tau = z[:k], z[k : 2 * k], z[2 * k : 3 * k], z[3 * k :]
        h = m.velocity_terms(x, v)
        if m.friction_wrench is not None:
            h = h + m.friction_wrench(x, v)
        parts = [m.mass_matrix(x) @ u + h - m.wrench_matrix(x) @ tau]
        drive = tau
        if self.viscous is not None:
            drive = tau + ca.DM(self.viscous) * m.joint_rates(x, v)
        parts.append(drive)
        if self.voltage is not None:
            q = m.joint_rates(x, v)
            parts.append(ca.DM(self.voltage.volts_per_rad_s) * q
                         + ca.DM(self.voltage.volts_per_nm) * tau)  # fmt: skip
        if m.path_constraints is not None:
            parts.append(m.path_constraints(x))
        return ca.vertcat(*parts)

    def _build(self, r, weight, options) -> None:
        """The NLP in node-major order ``(z_0, ..., z_N, T)``, ``z_i = (x_i, v_i, u_i, tau_i)``:
        the node constraints (the model: dynamics, limits, path) and their exact first and
        second derivatives as functions of one node, mapped over the nodes (generated C
        when asked and a compiler is present); collocation and objective over the whole
        vector. Every datum of a solve (boundary values, limits, load, duration) enters as a
        bound, so one solver serves every start and goal."""
        k, n, N = self.k, self.n, self.intervals
        N1, nz = N + 1, 3 * k + n
        self._nz = nz
        z = ca.SX.sym("z", nz)
        c = self._node_constraints(z)
        nc = c.numel()
        self._nc = nc
        lam = ca.SX.sym("lam", nc)
        node = ca.Function("rppm_ocp_node", [z], [c])
        # common subexpressions: 38 % fewer instructions in the Jacobian for 70 ms of build;
        # in the Hessian only 19 % for 320 ms (the 6-bar), so not there
        node_jac = ca.Function("rppm_ocp_node_jac", [z], [ca.cse(ca.jacobian(c, z))])
        node_hess = ca.Function("rppm_ocp_node_hess", [z, lam],
                                [ca.triu(ca.hessian(ca.dot(lam, c), z)[0])])  # fmt: skip
        self.compiled = False
        if self.codegen:
            loaded = _compiled([node_jac, node_hess])
            if loaded is not None:
                node_jac, node_hess = loaded
                self.compiled = True
        # collocation and objective: cheap, in SX over the whole vector
        xs = ca.SX.sym("x", nz * N1 + 1)
        Zs, Ts = ca.reshape(xs[:-1], nz, N1), xs[-1]
        X, V, U, TAU = Zs[:k, :], Zs[k : 2 * k, :], Zs[2 * k : 3 * k, :], Zs[3 * k :, :]
        h = Ts / N
        cv = V[:, 1:] - V[:, :-1] - h / 2 * (U[:, :-1] + U[:, 1:])
        cx = X[:, 1:] - X[:, :-1] - h * V[:, :-1] - h**2 / 6 * (2 * U[:, :-1] + U[:, 1:])
        coll = ca.vec(ca.vertcat(cv, cx))
        wq = np.ones(N1)
        wq[[0, -1]] = 0.5
        energy = h * ca.sum2(ca.DM(wq).T * ca.sum1(ca.repmat(ca.DM(r), 1, N1) * TAU**2))
        if self.objective == "energy":
            f = energy
        elif self.objective == "time":
            # a tiny torque regulariser makes the redundant distribution unique
            f = Ts + 1e-6 * h * ca.sumsqr(TAU)
        else:
            f = Ts + weight * energy
        self._energy = ca.Function("energy", [xs], [energy])
        lc, sg = ca.SX.sym("lc", coll.numel()), ca.SX.sym("sigma")
        rest = ca.Function("rest", [xs], [f, coll])
        rest_jac = ca.Function("rest_jac", [xs], [ca.jacobian(coll, xs)])
        rest_grad = ca.Function("rest_grad", [xs], [f, ca.gradient(f, xs)])
        rest_h = ca.triu(ca.hessian(sg * f + ca.dot(lc, coll), xs)[0])
        rest_hess = ca.Function("rest_hess", [xs, sg, lc], [rest_h])
        # the NLP's functions in MX: the node functions mapped, block-diagonal derivatives
        x = ca.MX.sym("x", nz * N1 + 1)
        Z = ca.reshape(x[:-1], nz, N1)
        f_mx, coll_mx = rest(x)
        g = ca.vertcat(ca.vec(node.map(N1)(Z)), coll_mx)
        p, lam_f, lam_g = ca.MX.sym("p", 0), ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.numel())
        # the mapped blocks side by side hold the block-diagonal matrix's nonzeros in its
        # own (column-major) order: a sparsity cast, no copy
        sp_j = ca.horzcat(ca.diagcat(*[node_jac.sparsity_out(0)] * N1),
                                   ca.Sparsity(nc * N1, 1))  # fmt: skip
        sp_h = ca.diagcat(*[node_hess.sparsity_out(0)] * N1, ca.Sparsity(1, 1))
        J = ca.vertcat(ca.sparsity_cast(node_jac.map(N1)(Z), sp_j), rest_jac(x))
        Hn = node_hess.map(N1)(Z, ca.reshape(lam_g[: nc * N1], nc, N1))
        H = ca.sparsity_cast(Hn, sp_h) + rest_hess(x, lam_f, lam_g[nc * N1 :])
        derivatives = {
            "jac_g": ca.Function("nlp_jac_g", [x, p], [g, J], ["x", "p"], ["g", "jac_g_x"]),
            "grad_f": ca.Function("nlp_grad_f", [x, p], list(rest_grad(x)), ["x", "p"],
                                  ["f", "grad_f_x"]),
            "hess_lag": ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [H],
                                    ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
        }  # fmt: skip
        self._nlp = {"x": x, "f": f_mx, "g": g}
        opts = dict(IPOPT_OPTIONS)
        opts.update(derivatives)
        opts.update(options or {})
        self._solver = ca.nlpsol("point_to_point", "ipopt", self._nlp, opts)
        warm = dict(opts)
        warm.update(WARM_START_OPTIONS)
        self._warm_solver = ca.nlpsol("point_to_point_warm", "ipopt", self._nlp, warm)
        self._ng = g.numel()

    @property
    def function(self) -> ca.Function:
        """The cold solver (:func:`casadi.nlpsol`, IPOPT): bounds and guess -> solution."""
        return self._solver

    def _bounds(self, x0, v0, x1, v1, w, lo, hi, vmax, duration):
        """Variable and constraint bounds of one solve (every datum is a bound)."""
        k, N, nz, nc = self.k, self.intervals, self._nz, self._nc
        nx = nz * (N + 1) + 1
        lbx, ubx = np.full(nx, -np.inf), np.full(nx, np.inf)
        for off, val in ((0, x0), (k, v0), (nz * N, x1), (nz * N + k, v1)):
            lbx[off : off + k] = val
            ubx[off : off + k] = val
        if duration is not None:
            lbx[-1] = ubx[-1] = duration
        else:
            lbx[-1], ubx[-1] = self.duration_bounds
        lb = [-w, lo]
        ub = [-w, hi]
        if self.voltage is not None:
            lb.append(np.full(self.n, -vmax))
            ub.append(np.full(self.n, vmax))
        npath = nc - k - self.n - (self.n if self.voltage is not None else 0)
        lb.append(np.zeros(npath))
        ub.append(np.full(npath, np.inf))
        ncoll = self._ng - nc * (N + 1)
        lbg = np.concatenate([np.tile(np.concatenate(lb), N + 1), np.zeros(ncoll)])
        ubg = np.concatenate([np.tile(np.concatenate(ub), N + 1), np.zeros(ncoll)])
        return {"lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}

    def _pack(self, X, V, U, TAU, T) -> np.ndarray:
        N1 = self.intervals + 1
        Z = np.vstack([np.asarray(a, float).reshape(-1, N1) for a in (X, V, U, TAU)])
        return np.concatenate([Z.ravel(order="F"), [float(T)]])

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
                line), ``"line"`` (a straight line) or a :class:`MoveResult` (its primal
                and, from this problem, dual values: a warm start with
                :data:`WARM_START_OPTIONS`; a failed warm solve is repeated cold from the
                straight line, which then decides the result).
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
        warm = None
        if isinstance(guess, MoveResult) and guess.ok:
            X, V, U, TAU = (_resampled(a, self.intervals + 1).T
                            for a in (guess.x, guess.v, guess.u, guess.tau))  # fmt: skip
            T0 = guess.duration
            if not np.allclose(X[:, 0], x0) or not np.allclose(X[:, -1], x1):
                # shift the last motion onto the new boundary values (keep its timing)
                s = np.linspace(0.0, 1.0, self.intervals + 1)
                X = X + (x0 - X[:, 0])[:, None] * (1 - s) + (x1 - X[:, -1])[:, None] * s
            lam_x, lam_g = guess.extras.get("lam_x"), guess.extras.get("lam_g")
            if lam_x is not None and lam_g is not None and lam_g.size == self._ng:
                warm = (lam_x, lam_g)
        else:
            T0 = duration if duration is not None else 0.5
            X, V, U, TAU, T0 = self.initial_guess(x0, x1, T0)
        if duration is not None:
            T0 = duration
        vmax = self.voltage.limit * voltage_scale if self.voltage is not None else 1.0
        c = self.limits.centre
        lo = c + (self.limits.lo - c) * limit_scale
        hi = c + (self.limits.hi - c) * limit_scale
        bounds = self._bounds(x0, v0, x1, v1, w, lo, hi, vmax, duration)
        z0 = self._pack(X, V, U, TAU, T0)
        z0[-1] = np.clip(z0[-1], bounds["lbx"][-1], bounds["ubx"][-1])
        t0 = time.perf_counter()
        if warm is not None:
            # primal and dual start from the last solution, a small barrier parameter
            solver = self._warm_solver
            out = solver(x0=z0, lam_x0=warm[0], lam_g0=warm[1], **bounds)
        else:
            solver = self._solver
            out = solver(x0=z0, **bounds)
        elapsed = time.perf_counter() - t0
        st = solver.stats()
        text = str(st.get("return_status", "unknown"))
        name = "ipopt (warm)" if warm is not None else "ipopt"
        stats = SolverStats(name, int(st.get("iter_count", 0)), elapsed, self.build_time, text)
        zopt = np.asarray(out["x"]).ravel()
        extras = {"lam_x": np.asarray(out["lam_x"]).ravel(),
                  "lam_g": np.asarray(out["lam_g"]).ravel()}  # fmt: skip
        Zs = zopt[:-1].reshape(self._nz, self.intervals + 1, order="F")
        k = self.k
        out = [Zs[:k], Zs[k : 2 * k], Zs[2 * k : 3 * k], Zs[3 * k :], zopt[-1],
               float(self._energy(zopt))]  # fmt: skip
        Xs, Vs, Us, TAUs = (np.asarray(o).reshape(-1, self.intervals + 1) for o in out[:4])
        T = float(out[4])
        energy = float(out[5])
        t = np.linspace(0.0, T, self.intervals + 1)
        volts = None
        if self.voltage is not None:
            rates = np.asarray(self.model.joint_rates.map(self.intervals + 1)(Xs, Vs))
            volts = self.voltage.voltage(rates.T, TAUs.T)
        status = ipopt_status(text)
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
            extras,
        )
        if warm is not None and not res.ok:
            # a warm start that fails (a goal too far from the last one) is not the last
            # word: the cold solve from the straight line decides the status
            again = self.solve(start, goal, v_start, v_goal, wrench, duration, "line",
                               limit_scale, voltage_scale)  # fmt: skip
            s2 = again.stats
            its = int(st.get("iter_count", 0)) + s2.iterations
            total = elapsed + s2.solve_time
            stats = SolverStats(s2.solver, its, total, self.build_time, s2.return_status)
            return replace(again, stats=stats)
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


def _codegen_setting(codegen) -> bool:
    if codegen == "auto":
        return os.environ.get(PURE_PYTHON_ENV, "") in ("", "0")
    if isinstance(codegen, bool | np.bool_):
        return bool(codegen)
    raise InvalidSettingError(f"codegen must be 'auto', True or False, got {codegen!r}")


#: Compiled node functions of this process, by the hash of their C source.
_LOADED: dict[str, list[ca.Function]] = {}


def _compiled(functions: list[ca.Function]) -> list[ca.Function] | None:
    """``functions`` as generated C, compiled once (``-O0``: a node's Hessian is one long
    function, and optimising it costs ~10x the compile for ~10 % of speed) and cached under
    the hash of the source; checked against the originals on one seeded input. None
    without a compiler, when compiling fails or the compiled answers differ."""
    cg = ca.CodeGenerator("rppm_ocp_node.c")
    for f in functions:
        cg.add(f)
    src = cg.dump()
    key = hashlib.sha256((ca.__version__ + src).encode()).hexdigest()[:24]
    if key in _LOADED:
        return _LOADED[key]
    folder = cache_root() / "ocp"
    lib = folder / f"node_{key}.so"
    if not lib.exists():
        cc = c_compiler()
        if cc is None:
            return None
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=folder) as tmp:
                c_file, out = Path(tmp) / "node.c", Path(tmp) / lib.name
                c_file.write_text(src)
                subprocess.run([cc, "-O0", "-fPIC", "-shared", str(c_file), "-o", str(out), "-lm"],
                               check=True, capture_output=True, timeout=300)  # fmt: skip
                os.replace(out, lib)  # atomic: a concurrent build sees all or nothing
        except (OSError, subprocess.SubprocessError):
            return None
    try:
        loaded = [ca.external(f.name(), str(lib)) for f in functions]
    except RuntimeError:
        return None
    rng = np.random.default_rng(0)
    for f, g in zip(functions, loaded, strict=True):
        args = [ca.DM(0.1 * rng.standard_normal(f.size_in(i))) for i in range(f.n_in())]
        for a, b in zip(f.call(args), g.call(args), strict=True):
            if not np.allclose(
                np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-12, equal_nan=True
            ):
                return None
    _LOADED[key] = loaded
    return loaded


def _resampled(a: np.ndarray, N1: int) -> np.ndarray:
    """``(M, c)`` node values on ``N1`` evenly spaced nodes (linear; the same when M = N1)."""
    if a.shape[0] == N1:
        return a
    s, s_new = np.linspace(0.0, 1.0, a.shape[0]), np.linspace(0.0, 1.0, N1)
    return np.column_stack([np.interp(s_new, s, a[:, j]) for j in range(a.shape[1])])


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
