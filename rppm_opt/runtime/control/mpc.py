"""Model-predictive control in task space on the exact actuation limits (``"mpc"``).

Formulation (one QP per control cycle, :class:`rppm_opt.problems.mpc.HorizonQP`):

- State: the task-space tracking error ``z = (x - x_d, xdot - xdot_d)`` on the FDS pose and
  the platform twist (``xdot = (A A^T)^-1 A qdot`` from the loop's filtered joint rates; the
  desired twist through the same low-pass, as in the computed-torque law), ``2 m`` values.
- Input: the error's acceleration ``nu = xdd - xdd_d``; the platform wrench of a stage is
  ``w_k = w0_k + M_k nu_k``. The dynamics of ``z`` are then the exact double integrator of
  each axis (zero-order hold over a stage), linear and the same in every cycle.
- Linearisation along the desired motion: stage 0 is the measured state, ``M_0 = M(x)``,
  ``w0_0 = M(x) xdd_d + h(x, xdot) + w_f`` (what the computed-torque law applies at zero
  feedback); stage ``k >= 1`` is the desired motion predicted ``k dt`` ahead from the
  desired poses the loop hands over (the computed-torque law's finite differences,
  extrapolated at constant acceleration), ``M_k = M(x_k)``, ``w0_k = M_k xdd_d +
  h(x_k, xdot_k) + w_f``. The error's own first-order terms (``dw/dx e``, ``dw/dxdot
  edot``) are left out of the stages ``k >= 1``: a stated approximation of the preview,
  which is planned again every cycle from the measured state.
- Constraints: every stage's wrench in the reachable set of the drives at that stage's
  pose, the zonotope ``{w : N_k w <= h_k}`` of the distributed torques' bounds (``eta lo +
  F_c <= tau <= eta hi - F_c``: the drives' command limits after their gear efficiency and
  Coulomb friction, the bounds the computed-torque law distributes on), all ``K`` candidate
  facets of :func:`~rppm_opt.problems.mpc.zonotope_facets` (``n (n - 1)`` for three rows).
- Cost: ``sum_k z_k' Q z_k + nu_k' R nu_k`` plus the discrete LQR's terminal cost;
  ``Q``, ``R`` by the critically damped rule at ``bandwidth_hz``
  (:func:`~rppm_opt.problems.mpc.critically_damped_weights`): without an active constraint
  the first input is the LQR's, which is the computed-torque law's ``Kp = wn^2``,
  ``Kd = 2 wn`` to ``O(wn dt)``.
- Horizon: ``horizon`` = 10 stages of ``step`` = 2 ms (a 20 ms preview), by default, the
  constraints on the first ``constrained_stages`` = 5 (10 ms), where the model is evaluated;
  the later stages add cost only (the error dynamics need no model).
- Solver: DAQP (dual active set, dense) through ``casadi.conic`` by default, warm-started
  from the previous cycle's inputs shifted by one stage; OSQP, qpOASES or QRQP by name. A
  cycle whose unconstrained minimiser (the LQR's inputs, one matrix product) meets every
  row takes it without the solver: it is then the convex QP's optimum.

Per cycle: one CasADi function (built once in :meth:`MPCController.configure`) gives the
stage data, the computed-torque law's wrench and the error state; the QP gives ``nu_0``;
``w_0 = w0_0 + M_0 nu_0`` is distributed by the per-cycle min-max
(:class:`~rppm_opt.problems.DistributionSolver`, on the same bounds, so it is reachable by
construction); the drives' friction at the desired rates and the gear efficiency are added
and the motor law gives the voltages (the computed-torque controller's ``law_fn``).

Fallback: a cycle whose QP does not report success (``not_converged``), whose solve takes
longer than ``budget_us`` (``deadline``; on a real-time target the solver's time limit), or
whose stages are not all feasible (``infeasible_stage``: the first stage whose own
constraints admit no input is named, e.g. a predicted pose out of reach) applies the
computed-torque law's wrench for that cycle instead, distributed the same way (the ``"ctc"``
controller's law, :mod:`rppm_opt.runtime.control.ctc`). Every fallback is counted in the
log (``mpc_fallback``: 0 none, then the reasons in :data:`FALLBACKS` order) and in the run
summary, with the first few reasons in words.

Step by step (:meth:`MPCController.compute`) the stage function is evaluated from Python;
in the fused cycle (:meth:`MPCController.symbolic_law`) it is part of the cycle's one CasADi
function (and of its generated C), and the law's Python part (:meth:`fused_finish`) solves
the QP, distributes and applies the motor law. The QP solver itself is called from Python
in both: CasADi generates C for its DAQP interface, but that C needs DAQP's library at link
time, which the cycle's generated C (:mod:`rppm_opt.runtime.cycle.codegen`) does not link.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from rppm_opt.errors import InvalidSettingError, RPPMError, SafetyTripError
from rppm_opt.models.drives import DCMotor
from rppm_opt.models.mass_params import BEARINGS, MassParams
from rppm_opt.planning.feedforward import PASSIVE_FRICTION_RATE
from rppm_opt.problems import DistributionSolver
from rppm_opt.problems.distribution import Status
from rppm_opt.problems.mpc import (
    HORIZON_SOLVERS,
    HorizonQP,
    critically_damped_weights,
    facet_count,
    zonotope_facets,
)
from rppm_opt.runtime.control.base import (
    ALL_JOINTS,
    FEEDFORWARDS,
    STATUS_CODES,
    Command,
    Controller,
    ControlState,
    CycleLayout,
    CycleSymbols,
    Desired,
    FusedIO,
    SymbolicLaw,
    positive_setting,
)
from rppm_opt.runtime.control.ctc import CTCController, CTCGains, DesiredMemory
from rppm_opt.runtime.log import nanmax, percentiles

__all__ = ["FALLBACKS", "MPCController"]

#: Why a cycle fell back to the computed-torque law (logged as 1, 2, 3 in ``mpc_fallback``).
FALLBACKS = ("deadline", "not_converged", "infeasible_stage")

_SCALARS = (
    "mpc_us",
    "mpc_qp_us",
    "mpc_fallback",
    "mpc_stage",
    "mpc_active",
    "dist_status",
    "dist_ratio",
    "wrench_fx",
    "wrench_fy",
    "wrench_mz",
    "nu_x",
    "nu_y",
    "nu_phi",
    "pose_err_x",
    "pose_err_y",
    "pose_err_phi",
)
X = {name: k for k, name in enumerate(_SCALARS)}
_EVENTS_KEPT = 5


class MPCController(Controller):
    """Task-space MPC on the zonotope of the drives' limits (see the module docstring).

    Args:
        horizon: stages ``N`` (a positive integer; 10 by default).
        step: stage length, s (2 ms by default).
        constrained_stages: the first stages whose wrench is held to the zonotope (5 by
            default: the first 10 ms); the later stages carry cost only, and as the error
            dynamics are the same at every stage they need no model evaluation.
        bandwidth_hz: the critically damped rule of the weights (30 Hz by default: on the
            simulated 6-bar at 3x speed the errors fall from 5 to 30 Hz and no further at
            45 Hz, where the 50 Hz rate filter's lag starts to show in the orientation).
            The fallback's computed-torque gains are at the same bandwidth.
        solver: the QP plug-in of :data:`~rppm_opt.problems.mpc.HORIZON_SOLVERS`.
        budget_us: the solve's deadline, us: a slower solve falls back (400 us, 40 % of the
            1 ms period, by default).
        mass: the model's masses and friction (default :meth:`MassParams.calibrated`).
        limits: the drives' command limits, N m.
        feedforward: the rate in the motor law's back-EMF term (as the computed-torque law).
        rate_cutoff_hz: the loop's low-pass on the measured rates.
        passive_friction_rate: band of the passive bearings' dry friction, rad/s.
        weights: explicit :class:`~rppm_opt.problems.mpc.HorizonWeights` (instead of the
            bandwidth rule).
        friction_rate: the joint rates the drives' friction is compensated at:
            ``"desired"`` (the computed-torque law's) or ``"measured"`` (the loop's
            filtered rates).

    Raises:
        InvalidSettingError: a horizon that is not a positive integer, a non-positive step,
            bandwidth, budget or weight, an unknown solver or feed-forward (naming the value).
    """

    name = "mpc"
    log_fields = _SCALARS + tuple(f"tau_dist_{j}" for j in ALL_JOINTS)

    def __init__(
        self,
        horizon: int = 10,
        step: float = 2e-3,
        constrained_stages: int = 5,
        bandwidth_hz: float = 30.0,
        solver: str = "daqp",
        budget_us: float = 400.0,
        mass: MassParams | None = None,
        limits=4.2,
        feedforward: str = "desired",
        rate_cutoff_hz: float = 50.0,
        passive_friction_rate: float | None = PASSIVE_FRICTION_RATE,
        weights=None,
        friction_rate: str = "desired",
    ) -> None:
        if isinstance(horizon, bool) or not isinstance(horizon, int | np.integer) or horizon < 1:
            raise InvalidSettingError(
                f"the MPC horizon must be a positive number of stages, got {horizon!r}"
            )
        if feedforward not in FEEDFORWARDS:
            raise InvalidSettingError(
                f"feedforward must be one of {FEEDFORWARDS}, not {feedforward!r}"
            )
        if solver not in HORIZON_SOLVERS:
            raise InvalidSettingError(
                f"unknown MPC solver {solver!r}: choose one of {sorted(HORIZON_SOLVERS)}"
            )
        if friction_rate not in ("desired", "measured"):
            raise InvalidSettingError(
                f"friction_rate must be 'desired' or 'measured', not {friction_rate!r}"
            )
        self.friction_rate = friction_rate
        self.horizon = int(horizon)
        nc = constrained_stages
        if isinstance(nc, bool) or not isinstance(nc, int | np.integer) or not 1 <= nc <= horizon:
            raise InvalidSettingError(
                f"constrained_stages must be 1 to the horizon {self.horizon}, got "
                f"{constrained_stages!r}"
            )
        self.constrained_stages = int(constrained_stages)
        self.step = positive_setting(step, "the MPC stage length step (s)")
        self.bandwidth_hz = positive_setting(bandwidth_hz, "the MPC bandwidth_hz")
        self.budget_us = positive_setting(budget_us, "the MPC budget_us")
        self.solver_name = solver
        self.mass = mass
        self.limits_spec = limits
        self.feedforward = feedforward
        self.rate_cutoff_hz = rate_cutoff_hz
        self.passive_friction_rate = passive_friction_rate
        self.weights = weights
        # the fallback law, checked (gains, cut-off) here
        self.ctc = CTCController(
            CTCGains(self.bandwidth_hz), mass=mass, limits=limits, feedforward=feedforward,
            rate_cutoff_hz=rate_cutoff_hz, passive_friction_rate=passive_friction_rate,
        )  # fmt: skip
        self.qp: HorizonQP | None = None

    # -- building (once) ---------------------------------------------------------------
    def configure(self, robot, period: float, motor: DCMotor) -> None:
        ctc = self.ctc
        ctc.configure(robot, period, motor)
        self.robot = robot
        self.period = float(period)
        n, m = len(robot.actuated), robot.dof
        self.n, self.m = n, m
        self.dynamics = ctc.dynamics
        self.K = facet_count(m, n)
        weights = self.weights or critically_damped_weights(self.bandwidth_hz, m)
        self.qp = HorizonQP(m, self.horizon, self.step, self.K, weights, self.solver_name,
                            constrained=self.constrained_stages)  # fmt: skip
        lo, hi = ctc.bounds
        self.solver = DistributionSolver(n, (lo, hi), "minmax", n_rows=m)
        self.stages = self._stage_function()
        self._stage_buf = _Buffers(self.stages)
        self._law = _Buffers(ctc.law_fn)
        self.memory = DesiredMemory(m)
        self._u = np.zeros(n)
        self._w = np.zeros(m)
        self._extras = np.full(len(self.log_fields), np.nan)
        slot = {j: k for k, j in enumerate(ALL_JOINTS)}
        self._cols = len(_SCALARS) + np.array([slot[j] for j in robot.actuated])
        self.fallback_counts = dict.fromkeys(FALLBACKS, 0)
        self.events: list[str] = []
        self._last = self._stage_buf.outputs
        self.last_input = None

    def _passive_friction(self, x, v):
        """The passive bearings' friction wrench at pose ``x`` and twist ``v`` (the
        computed-torque law's band)."""
        dyn = self.dynamics
        if not dyn.passive:
            return ca.SX.zeros(self.m)
        F = dyn.functions
        jp = F.passive_jacobian(x)
        rates = jp @ v
        par = dyn.params
        bc = ca.DM([par.bearing_coulomb[BEARINGS.index(q)] for q in dyn.passive])
        bv = ca.DM([par.bearing_viscous[BEARINGS.index(q)] for q in dyn.passive])
        band = self.passive_friction_rate or par.coulomb_velocity
        return jp.T @ (bc * ca.tanh(rates / band) + bv * rates)

    def _stage_function(self) -> ca.Function:
        """``(p, qdot, qdotd, pd, pd1, pd2, pd3, vdf, hist) -> (z0, G, g, w0, M0, w_ctc, A,
        vdf_new, e, tau_f)``: the error state, the horizon's constraint blocks (as the
        QP's nonzeros) and bounds, stage 0's wrench offset and mass matrix, and the
        computed-torque law's terms (its own function, called inside)."""
        dyn, ctc = self.dynamics, self.ctc
        F = dyn.functions
        n, m, T, N, dt = self.n, self.m, self.period, self.constrained_stages, self.step
        sym = ca.SX.sym
        p, qdot, qdotd = sym("p", 3), sym("qdot", n), sym("qdotd", n)
        pd, pd1, pd2, pd3 = sym("pd", 3), sym("pd1", 3), sym("pd2", 3), sym("pd3", 3)
        vdf, hist = sym("vdf", m), sym("hist")
        terms = ctc.terms(p=p, qdot=qdot, qdotd=qdotd, pd=pd, pd1=pd1, pd2=pd2, pd3=pd3,
                          vdf=vdf, hist=hist)  # fmt: skip
        w_ctc, A_v, vdf_new, e = terms["w"], terms["A"], terms["vdf_new"], terms["e"]
        tau_f, twist = terms["tau_f"], terms["twist"]
        x = p[:m]
        # the desired twist and acceleration as the computed-torque law takes them
        h1, h2, h3 = hist >= 1, hist >= 2, hist >= 3
        xd, xd1, xd2, xd3 = pd[:m], pd1[:m], pd2[:m], pd3[:m]
        v_raw = ca.if_else(h1, (xd - xd1) / T, ca.SX.zeros(m))
        a_d = ca.if_else(
            h3, (2 * xd - 5 * xd1 + 4 * xd2 - xd3) / T**2,
            ca.if_else(h2, (xd - 2 * xd1 + xd2) / T**2, ca.SX.zeros(m)),
        )  # fmt: skip
        v_now = v_raw + 0.5 * T * a_d  # the desired twist at t (v_raw is at t - T/2)
        z0 = ca.vertcat(-e, twist - vdf_new)
        lo, hi = (ca.DM(b) for b in ctc.bounds)
        Gs, gs = [], []
        M0 = w0 = None
        for k in range(N):
            if k == 0:
                xk, vk, vf = x, twist, v_raw
            else:
                tau = k * dt
                xk = xd + v_now * tau + 0.5 * a_d * tau * tau
                vk = vf = v_now + a_d * tau
            Mk = F.mass_matrix(xk)
            wk = Mk @ a_d + F.velocity_terms(xk, vk) + self._passive_friction(xk, vf)
            Nk, hk = zonotope_facets(F.wrench_matrix(xk), lo, hi)
            Gs.append(Nk @ Mk)
            gs.append(hk - Nk @ wk)
            if k == 0:
                M0, w0 = Mk, wk
        G = ca.vertcat(*[ca.vec(Gk) for Gk in Gs])  # stage by stage, each column-major
        g = ca.vertcat(*gs)
        if self.friction_rate == "measured":
            tau_f = F.actuated_friction(qdot)
        outs = [z0, G, g, w0, ca.vec(M0), w_ctc, A_v, vdf_new, e, tau_f]
        names = ["z0", "G", "g", "w0", "M0", "w_ctc", "A", "vdf_new", "e", "tau_f"]
        return ca.Function(
            "rppm_mpc_stages", [p, qdot, qdotd, pd, pd1, pd2, pd3, vdf, hist],
            ca.cse([ca.densify(o) for o in outs]),
            ["p", "qdot", "qdotd", "pd", "pd1", "pd2", "pd3", "vdf", "hist"], names,
        )  # fmt: skip

    def reset(self, state: ControlState) -> None:
        self.ctc.reset(state)
        self.memory.reset()
        self.solver.reset()
        self.qp.solves = 0
        self.fallback_counts = dict.fromkeys(FALLBACKS, 0)
        self.events = []

    # -- the cycle -----------------------------------------------------------------------
    @property
    def stage_values(self) -> dict:
        """The last cycle's stage data by name (``z0``, ``G`` as the QP's nonzeros, ``g``,
        ``w0``, ``M0``, ...), copies; :attr:`last_input` is the ``nu_0`` it applied (None
        on a fallback)."""
        return {k: v.copy() for k, v in self._last.items()}

    def stage_data(self, out: dict) -> None:
        """The stage data of this cycle (``out``: the stage function's outputs, in place);
        tests override it to inject an infeasible stage."""

    def _fallback(self, reason: str, t: float, detail: str) -> None:
        self.fallback_counts[reason] += 1
        if len(self.events) < _EVENTS_KEPT:
            self.events.append(f"t = {t:.4f} s: {reason}: {detail}")

    def compute(self, state: ControlState, desired: Desired) -> Command:
        t0 = time.perf_counter()
        pose, pd = state.pose, desired.pose
        sb = self._stage_buf
        si = sb.inputs
        si["p"][:] = (pose.x, pose.y, pose.phi)
        si["qdot"][:] = state.qdot
        si["qdotd"][:] = desired.qdot
        si["pd"][:] = (pd.x, pd.y, pd.phi)
        mem = self.memory
        si["pd1"][:], si["pd2"][:], si["pd3"][:] = mem.pd1, mem.pd2, mem.pd3
        si["vdf"][:], si["hist"][0] = mem.vdf, mem.hist
        sb()
        rate = state.qdot if self.feedforward == "measured" else desired.qdot
        tau, volts, x = self._finish(sb.outputs, state.t, rate, t0)
        mem.push(si["pd"], sb.outputs["vdf_new"])
        return Command(tau.copy(), volts.copy(), x)

    def _finish(self, so, t: float, rate, t0: float) -> tuple:
        """The QP, the fallback, the distribution and the motor law on the stage function's
        outputs ``so`` (by name): ``(tau, volts, extras)``."""
        x = self._extras
        x[:] = np.nan
        m, qp, K = self.m, self.qp, self.K
        self.stage_data(so)
        self._last = so
        self.last_input = None
        qp.z0[:] = so["z0"]
        qp.inputs["a"][:] = so["G"]
        qp.inputs["uba"][:] = so["g"]
        reason, stage, ans = None, np.nan, None
        if np.all(np.isfinite(so["G"])) and np.all(np.isfinite(so["g"])):
            ans = qp.solve_loaded(warm=True)
        if ans is None or not ans.success:
            Nc = self.constrained_stages
            G = so["G"].reshape(Nc, m, K).transpose(0, 2, 1)
            g = so["g"].reshape(Nc, K)
            k = qp.infeasible_stage(G, g)
            if k is not None:
                reason, stage = "infeasible_stage", k
                detail = f"stage {k} ({k * self.step * 1e3:.0f} ms ahead) admits no wrench"
            else:
                reason = "not_converged"
                detail = f"the QP solver returned {ans.status if ans else 'no answer'!r}"
            qp.solves = 0  # no warm start from a failed solve
        elif ans.solve_s * 1e6 > self.budget_us:
            reason = "deadline"
            detail = f"the QP took {ans.solve_s * 1e6:.0f} us (budget {self.budget_us:.0f} us)"
        w = self._w
        if reason is None:
            nu = ans.nu[0]
            self.last_input = nu.copy()
            w[:] = so["w0"] + so["M0"].reshape(m, m, order="F") @ nu
            x[X["nu_x"] : X["nu_x"] + m] = nu
            g0 = so["g"][:K]
            lhs = so["G"][: K * m].reshape(m, K).T @ nu
            x[X["mpc_active"]] = np.count_nonzero(lhs >= g0 - 1e-9 * (1.0 + np.abs(g0)))
            x[X["mpc_fallback"]] = 0.0
        else:
            self._fallback(reason, t, detail)
            w[:] = so["w_ctc"]
            x[X["mpc_fallback"]] = FALLBACKS.index(reason) + 1
            x[X["mpc_stage"]] = stage
        if ans is not None:
            x[X["mpc_qp_us"]] = ans.solve_s * 1e6
        self._distribute(so["A"].reshape(m, self.n, order="F"), w, x)
        law = self._law
        li = law.inputs
        li["u"][:] = self._u
        li["tau_f"][:] = so["tau_f"]
        li["rate"][:] = rate
        law()
        lo = law.outputs
        x[X["wrench_fx"] : X["wrench_fx"] + m] = w
        x[X["pose_err_x"] : X["pose_err_x"] + m] = so["e"]
        x[self._cols] = lo["tau_dist"]
        x[X["mpc_us"]] = (time.perf_counter() - t0) * 1e6
        if not np.all(np.isfinite(lo["volts"])):
            raise SafetyTripError("nonfinite_command", f"controller voltages {lo['volts']}")
        return lo["tau"], lo["volts"], x

    # -- the law in the fused cycle (the stage data fused, the QP in Python) -------------
    def cycle_layout(self, robot) -> CycleLayout:
        m = robot.dof
        return CycleLayout(state=DesiredMemory(m).layout())

    def symbolic_law(self, c: CycleSymbols) -> SymbolicLaw:
        """The stage function in the cycle's symbols; the command is the Python part's
        (:meth:`fused_finish`: the QP, the distribution, the motor law)."""
        S = c.state
        pd = c.desired["pose_d"]
        outs = self.stages(
            c.p, c.qdot, c.qdotd, pd, S["pd1"], S["pd2"], S["pd3"], S["vdf"], S["hist"]
        )
        named = dict(zip(self.stages.name_out(), outs, strict=True))
        named["rate"] = c.qdot if self.feedforward == "measured" else c.qdotd
        named["tau"] = ca.SX.zeros(self.n)  # the command is fused_finish's
        named["volts"] = ca.SX.zeros(self.n)
        state = {"pd1": pd, "pd2": S["pd1"], "pd3": S["pd2"], "vdf": named["vdf_new"],
                 "hist": ca.fmin(S["hist"] + 1, 3)}  # fmt: skip
        return SymbolicLaw(outputs=named, state=state)

    def fused_key(self) -> tuple:
        return (
            type(self).__qualname__, self.name, self.feedforward, self.period, self.horizon,
            self.step, self.constrained_stages, repr(self.dynamics.params), self.friction_rate,
            tuple(self.ctc.bounds[0].tolist()), tuple(self.ctc.bounds[1].tolist()),
            self.passive_friction_rate,
            repr(self.ctc.gains), float(self.ctc.rate_cutoff_hz),
        )  # fmt: skip

    def fused_start(self, io: FusedIO) -> None:
        self.memory.write(io.state)
        self._fused_out = {name: getattr(io.outputs, name) for name in self.stages.name_out()}
        self._fused_out["rate"] = io.outputs.rate

    def fused_finish(self, io: FusedIO, t: float, t_law: float) -> tuple:
        so = self._fused_out
        tau, volts, x = self._finish(so, t, so["rate"], t_law)
        return tau, volts, x

    def fused_end(self, io: FusedIO) -> None:
        self.memory.read(io.state)

    def _distribute(self, A: np.ndarray, w: np.ndarray, x: np.ndarray) -> None:
        """The min-max of ``w`` into ``self._u`` (scaled into reach where it is beyond)."""
        u = self._u
        try:
            status, ratio, _ = self.solver.solve_into(A, w, u)
        except (RPPMError, np.linalg.LinAlgError, ArithmeticError) as exc:
            self.events.append(f"distribution failed: {type(exc).__name__}: {exc}")
            status, ratio = Status.SOLVER_FAILURE, np.nan
        if status not in (Status.OPTIMAL, Status.INFEASIBLE):
            try:
                u[:] = A.T @ np.linalg.solve(A @ A.T, w)
            except np.linalg.LinAlgError:
                u[:] = 0.0
            r = self.solver.limits.ratio(u)
            if r > 1.0:
                u *= 1.0 / r
        x[X["dist_status"]] = STATUS_CODES[status]
        x[X["dist_ratio"]] = ratio

    # -- after the run -------------------------------------------------------------------
    def run_summary(self, log) -> dict:
        """The QP's solve times, the fallbacks and the formulation (see the keys)."""
        if log.rows == 0 or "mpc_us" not in log.columns:
            return {}
        us = log.column("mpc_us")
        qp_us = log.column("mpc_qp_us")
        fb = log.column("mpc_fallback")
        tau_dist = np.column_stack([log.column(f"tau_dist_{j}") for j in self.robot.actuated])
        status = log.column("dist_status")
        return {
            "mpc_formulation": {
                "state": "task-space error (x - x_d, xdot - xdot_d)",
                "input": "error acceleration nu; wrench w_k = w0_k + M_k nu_k",
                "horizon": self.horizon,
                "step_s": self.step,
                "constrained_stages": self.constrained_stages,
                "facets_per_stage": self.K,
                "solver": self.solver_name,
                "bandwidth_hz": self.bandwidth_hz,
                "budget_us": self.budget_us,
            },
            "mpc_us": percentiles(us[np.isfinite(us)]),
            "mpc_qp_us": percentiles(qp_us[np.isfinite(qp_us)]),
            "mpc_fallback_cycles": {
                name: int(np.sum(fb == k + 1)) for k, name in enumerate(FALLBACKS)
            },
            "mpc_fallback_events": list(self.events),
            "mpc_active_cycles": int(np.sum(log.column("mpc_active") > 0)),
            "mpc_beyond_reach_cycles": int(np.sum(status == STATUS_CODES[Status.INFEASIBLE])),
            "mpc_peak_tau_dist_nm": nanmax(np.abs(tau_dist)),
        }


class _Buffers:
    """A CasADi function evaluated through preallocated numpy buffers (by name)."""

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        self._buffer, self._eval = function.buffer()
        self.inputs: dict[str, np.ndarray] = {}
        self.outputs: dict[str, np.ndarray] = {}
        for i in range(function.n_in()):
            a = np.zeros(function.nnz_in(i))
            self._buffer.set_arg(i, a)
            self.inputs[function.name_in(i)] = a
        for i in range(function.n_out()):
            a = np.zeros(function.nnz_out(i))
            self._buffer.set_res(i, a)
            self.outputs[function.name_out(i)] = a

    def __call__(self) -> None:
        self._eval()
