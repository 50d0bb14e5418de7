"""A hybrid law whose force loop acts only on the internal forces: ``"hybrid-internal"``.

The thesis's hybrid law (:mod:`rppm_opt.runtime.control.hybrid`) integrates the error of
every joint torque, ``K_F sum (tau_des - tau_sensed)``. On a redundant machine only the
null space of the wrench matrix ``A`` (the internal forces, which squeeze the platform
without moving it) can be held by force alone: along the directions the free platform
moves in, a torque error moves the platform, the position loop pushes back and the two
integrate against each other until the clamp (the thesis law's failure mode; measured in
:mod:`rppm_opt.studies.controllers`). Here the two parts are split by ``A``:

- motion and wrench from the model: the computed-torque wrench of
  :class:`~rppm_opt.runtime.control.ctc.CTCController` (``M (xdd_d + Kd edot + Kp e) + h +
  w_f``) plus the desired platform wrench ``F`` (a
  :class:`~rppm_opt.runtime.control.wrench_profile.WrenchProfile`; ``-W_ext`` holds an
  external load ``W_ext``), distributed by the pseudo-inverse, ``tau_w = A^+ (w + F)``,
  which has no internal part of its own;
- the internal force: the requested ``tau_int`` (joint torques; only its null-space part
  ``P tau_int``, ``P = I - A^+ A``, is applied) fed forward, and an integral of the
  internal part of the cells' error, ``I <- P (I + k_i T P (tau_int - tau_sensed))``
  (re-projected every cycle, so ``A I = 0`` holds as ``A`` changes along the path),
  clamped to ``|I| <= integral_limit_nm``;

``tau = tau_w + P tau_int + I``, then the drives' friction, the gear efficiency, the clip
into the limits and the motor law (the CTC's ``law``). The integral never has a component
the platform can move along, so it has nothing to wind up against. ``tau_sensed`` are the
joint torques that hold the cells' forces (tared at :meth:`reset`, as the thesis law does;
:func:`~rppm_opt.runtime.control.hybrid.sensed_joint_torques`).

The whole law is one CasADi function (``law``), which both :meth:`compute` and the fused
cycle evaluate (the fused cycle needs no Python part). What the thesis law has and this one
leaves out: the load-cell dropout detection and its fault policy
(:class:`~rppm_opt.runtime.control.hybrid.FaultPolicy`).
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from rppm_opt.errors import InvalidSettingError, ShapeError
from rppm_opt.models.drives import DCMotor
from rppm_opt.models.mass_params import MassParams
from rppm_opt.runtime.control.base import (
    ALL_JOINTS,
    FEEDFORWARDS,
    Command,
    Controller,
    ControlState,
    CycleLayout,
    CycleSymbols,
    Desired,
    FusedIO,
    NamedArrays,
    SymbolicLaw,
)
from rppm_opt.runtime.control.ctc import CTCController, CTCGains, DesiredMemory
from rppm_opt.runtime.control.wrench_profile import ConstantWrench, WrenchProfile
from rppm_opt.runtime.log import nanmax, percentiles

__all__ = ["HybridInternalController"]

_SCALARS = (
    "hi_us",
    "internal_err_nm",
    "wrench_d_fx",
    "wrench_d_fy",
    "wrench_d_mz",
    "wrench_m_fx",
    "wrench_m_fy",
    "wrench_m_mz",
)
_PER_JOINT = ("tau_sensed", "tau_internal", "tau_dist")
X = {name: k for k, name in enumerate(_SCALARS)}


class HybridInternalController(Controller):
    """Hybrid position/force control with the force loop on the internal forces only.

    Args:
        gains: the motion part's bandwidth rule (:class:`CTCGains`).
        wrench: the desired platform wrench (a :class:`WrenchProfile`, a constant
            (fx, fy, mz) or None: zero).
        internal: the requested internal force as joint torques (``robot.actuated``
            order; its null-space part is applied), N m. None: zero.
        ki: the internal-force integral's gain, 1/s (the error's time constant ``1/ki``
            where the cells see the joints at once).
        integral_limit_nm: clamp of the integral per joint, N m.
        mass, limits, feedforward, rate_cutoff_hz, passive_friction_rate: the motion
            part's, as :class:`~rppm_opt.runtime.control.ctc.CTCController`.
        tare: the cells' reading at :meth:`reset` is their zero (as the thesis law).

    Raises:
        InvalidSettingError: non-positive gains or limits; an unknown feed-forward.
    """

    name = "hybrid_internal"
    log_fields = _SCALARS + tuple(f"{k}_{j}" for k in _PER_JOINT for j in ALL_JOINTS)

    def __init__(
        self,
        gains: CTCGains | None = None,
        wrench: WrenchProfile | np.ndarray | None = None,
        internal: np.ndarray | None = None,
        ki: float = 100.0,
        integral_limit_nm: float = 2.0,
        mass: MassParams | None = None,
        limits=4.2,
        feedforward: str = "desired",
        rate_cutoff_hz: float = 50.0,
        passive_friction_rate: float | None = None,
        tare: bool = True,
    ) -> None:
        if feedforward not in FEEDFORWARDS:
            raise InvalidSettingError(
                f"feedforward must be one of {FEEDFORWARDS}, not {feedforward!r}"
            )
        for what, v in (("ki", ki), ("integral_limit_nm", integral_limit_nm)):
            if not (np.isfinite(v) and v > 0.0):
                raise InvalidSettingError(f"{what} must be positive and finite, got {v!r}")
        kw = {}
        if passive_friction_rate is not None:
            kw["passive_friction_rate"] = passive_friction_rate
        self.ctc = CTCController(gains, None, mass, limits, feedforward, rate_cutoff_hz, **kw)
        self.gains = self.ctc.gains
        self.feedforward = feedforward
        if wrench is not None and not isinstance(wrench, WrenchProfile):
            wrench = ConstantWrench(wrench)
        self.profile = wrench
        self.internal = None if internal is None else np.asarray(internal, dtype=float)
        self.ki = float(ki)
        self.integral_limit_nm = float(integral_limit_nm)
        self.tare = tare

    # -- building (once) ---------------------------------------------------------------
    def configure(self, robot, period: float, motor: DCMotor) -> None:
        if robot.mechanism == "5bar":
            raise InvalidSettingError(
                "hybrid-internal needs a platform with orientation (6- or 8-bar), not the 5-bar"
            )
        ctc = self.ctc
        ctc.configure(robot, period, motor)
        self.robot, self.period = robot, float(period)
        self.n, self.m = ctc.n, ctc.m
        n, nb = self.n, len(robot.branches)
        self.nb = nb
        self._profile = self.profile or ConstantWrench(np.zeros(self.m))
        if self._profile.wrench_size != self.m:
            raise ShapeError(
                f"the wrench profile has {self._profile.wrench_size} components; need {self.m}"
            )
        t_int = np.zeros(n) if self.internal is None else self.internal
        if t_int.shape != (n,):
            raise ShapeError(f"internal torques need shape ({n},), got {t_int.shape}")
        self._t_int = t_int
        slot = {j: k for k, j in enumerate(ALL_JOINTS)}
        cols = np.array([slot[j] for j in robot.actuated])
        base = len(_SCALARS)
        self._cols = {k: base + i * len(ALL_JOINTS) + cols for i, k in enumerate(_PER_JOINT)}
        self.law_fn = self._law_function()
        self.integral = np.zeros(n)
        self.cell_zero = np.zeros(2 * nb)
        self._wrench = np.zeros(self.m)
        self.memory = DesiredMemory(self.m)
        self._extras = np.full(len(self.log_fields), np.nan)

    def _law_function(self) -> ca.Function:
        """The whole law: ``(p, qdot, qdotd, pd, pd1, pd2, vdf, hist, wrench, f, cell_zero,
        integral) -> (tau, volts, integral_new, vdf_new, extras)``."""
        ctc, robot = self.ctc, self.robot
        n, m, nb = self.n, self.m, self.nb
        nc = 2 * nb
        sym = ca.SX.sym
        p, qdot, qdotd = sym("p", 3), sym("qdot", n), sym("qdotd", n)
        pd, pd1, pd2, pd3 = sym("pd", 3), sym("pd1", 3), sym("pd2", 3), sym("pd3", 3)
        vdf, hist, wrench = sym("vdf", m), sym("hist"), sym("wrench", m)
        f, cell_zero, integral = sym("f", nc), sym("cell_zero", nc), sym("integral", n)
        rate = sym("rate", n)
        w, _, A_v, vdf_new, _, tau_f, _ = ctc.terms(p, qdot, qdotd, pd, pd1, pd2, pd3, vdf, hist)
        A = ca.reshape(A_v, m, n)
        pinv = A.T @ ca.inv(A @ A.T)
        P = ca.DM.eye(n) - pinv @ A
        tau_w = pinv @ (w + wrench)
        # the cells, tared in the platform frame, on global axes
        cph, sph = ca.cos(p[2]), ca.sin(p[2])
        rot = ca.blockcat([[cph, sph], [-sph, cph]])  # rows: R(phi) f
        f_rows = ca.reshape(f, 2, nb).T - ca.reshape(cell_zero, 2, nb).T @ rot
        Mt, _ = robot.functions.torque_map.function(p)
        tau_sensed = (Mt @ ca.reshape(f_rows.T, nc, 1))[list(robot.actuated_columns)]
        t_int = P @ ca.DM(self._t_int)
        err = P @ (t_int - tau_sensed)
        lim = self.integral_limit_nm
        i_new = ca.fmin(ca.fmax(P @ (integral + self.ki * self.period * err), -lim), lim)
        tau_dist = tau_w + t_int + i_new
        _, tau, volts = ctc.law_fn(tau_dist, tau_f, rate)
        w_m = A @ tau_sensed
        nan = ca.SX(np.nan)
        x = [nan] * len(self.log_fields)
        x[X["internal_err_nm"]] = ca.mmax(ca.fabs(err))
        for k in range(m):
            x[X["wrench_d_fx"] + k] = wrench[k]
            x[X["wrench_m_fx"] + k] = w_m[k]
        for name, v in (("tau_sensed", tau_sensed), ("tau_internal", t_int + i_new),
                        ("tau_dist", tau_dist)):  # fmt: skip
            for j, col in enumerate(self._cols[name].tolist()):
                x[col] = v[j]
        ins = [p, qdot, qdotd, pd, pd1, pd2, pd3, vdf, hist, wrench, f, cell_zero, integral, rate]
        names = ["p", "qdot", "qdotd", "pd", "pd1", "pd2", "pd3", "vdf", "hist", "wrench", "f",
                 "cell_zero", "integral", "rate"]  # fmt: skip
        outs = [tau, volts, i_new, vdf_new, ca.vertcat(*x)]
        return ca.Function(
            f"rppm_law_{self.name}", ins, ca.cse([ca.densify(o) for o in outs]), names,
            ["tau", "volts", "integral_new", "vdf_new", "extras"],
        )  # fmt: skip

    def _platform_frame(self, state: ControlState) -> np.ndarray:
        c, s = np.cos(state.pose.phi), np.sin(state.pose.phi)
        return state.wrist_forces @ np.array([[c, -s], [s, c]])

    def reset(self, state: ControlState) -> None:
        self.ctc.reset(state)
        self.integral[:] = 0.0
        self.memory.reset()
        self.cell_zero[:] = self._platform_frame(state).ravel() if self.tare else 0.0

    # -- the cycle -----------------------------------------------------------------------
    def compute(self, state: ControlState, desired: Desired) -> Command:
        t0 = time.perf_counter()
        pose, pd = state.pose, desired.pose
        p = np.array([pose.x, pose.y, pose.phi])
        pdv = np.array([pd.x, pd.y, pd.phi])
        wrench = desired.wrench
        if wrench is None:
            wrench = self._profile.sample(state.t, self._wrench)
        rate = state.qdot if self.feedforward == "measured" else desired.qdot
        mem = self.memory
        out = self.law_fn(
            p, state.qdot, desired.qdot, pdv, mem.pd1, mem.pd2, mem.pd3, mem.vdf,
            float(mem.hist), wrench, state.wrist_forces.ravel(), self.cell_zero,
            self.integral, rate,
        )  # fmt: skip
        tau, volts, i_new, vdf_new, x = (np.asarray(o, dtype=float).ravel() for o in out)
        self.integral[:] = i_new
        mem.push(pdv, vdf_new)
        x[X["hi_us"]] = (time.perf_counter() - t0) * 1e6
        return Command(tau, volts, x)

    # -- the law in the fused cycle -----------------------------------------------------------
    def cycle_layout(self, robot) -> CycleLayout:
        n, m = len(robot.actuated), robot.dof
        return CycleLayout(
            state=(*DesiredMemory(m).layout(), ("integral", n)),
            desired=(("wrench", m),),
            params=(("cell_zero", 2 * len(robot.branches)),),
        )

    def symbolic_law(self, c: CycleSymbols) -> SymbolicLaw:
        S = c.state
        rate = c.qdot if self.feedforward == "measured" else c.qdotd
        tau, volts, i_new, vdf_new, x = self.law_fn(
            c.p, c.qdot, c.qdotd, c.desired["pose_d"], S["pd1"], S["pd2"], S["pd3"], S["vdf"],
            S["hist"], c.desired["wrench"], ca.reshape(c.wrist_forces.T, 2 * self.nb, 1),
            c.params["cell_zero"], S["integral"], rate,
        )  # fmt: skip
        state = {"pd1": c.desired["pose_d"], "pd2": S["pd1"], "pd3": S["pd2"], "vdf": vdf_new,
                 "hist": ca.fmin(S["hist"] + 1, 3), "integral": i_new}  # fmt: skip
        return SymbolicLaw(outputs={"tau": tau, "volts": volts, "extras": x}, state=state)

    def fused_key(self) -> tuple:
        return (*self.ctc.fused_key(), type(self).__qualname__, self.name, self.ki,
                self.integral_limit_nm, tuple(self._t_int.tolist()), self.feedforward)  # fmt: skip

    def fused_start(self, io: FusedIO) -> None:
        st = io.state
        self.memory.write(st)
        st.integral[:] = self.integral
        io.params.cell_zero[:] = self.cell_zero

    def fused_desired(self, t: float, wrench_ff, out: NamedArrays) -> None:
        out.wrench[:] = self._profile.sample(t, self._wrench)

    def fused_finish(self, io: FusedIO, t: float, t_law: float) -> tuple:
        o = io.outputs
        x = o.extras
        x[X["hi_us"]] = (time.perf_counter() - t_law) * 1e6
        return o.tau, o.volts, x

    def fused_end(self, io: FusedIO) -> None:
        st = io.state
        self.memory.read(st)
        self.integral[:] = st.integral

    # -- after the run -------------------------------------------------------------------
    def run_summary(self, log) -> dict:
        """The internal-force and wrench figures of the run."""
        if log.rows == 0 or "hi_us" not in log.columns:
            return {}
        us = log.column("hi_us")
        err = log.column("internal_err_nm")
        wd = np.column_stack([log.column(f"wrench_d_{a}") for a in ("fx", "fy", "mz")])
        wm = np.column_stack([log.column(f"wrench_m_{a}") for a in ("fx", "fy", "mz")])
        return {
            "hybrid_internal_us": percentiles(us[np.isfinite(us)]),
            "max_internal_force_error_nm": nanmax(err[1:]),
            "max_wrench_error": nanmax(np.abs(wm - wd)[1:], axis=0),
            "internal_ki": self.ki,
        }
