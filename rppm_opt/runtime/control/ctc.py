"""Computed-torque control in task space, with an optional internal preload against backlash.

The law (per cycle, on the FDS pose ``x`` and the platform twist ``xdot``):

.. math::

    w = M(x)\\,(\\ddot x_d + K_d \\dot e + K_p e) + h(x, \\dot x) + w_f(x, \\dot x_d),
    \\qquad A(x)\\,\\tau = w,

    \\tau_{cmd} = (\\tau + \\tau_f(\\dot q_d)) / \\eta,
    \\qquad V = N K_{emf} \\dot q_{ff} + R_A / (N K_T)\\,\\tau_{cmd}.

- ``e = x_d - x`` (the orientation error wrapped to [-pi, pi)), ``edot = xdot_d - xdot``.
- The platform twist comes from the joint rates through the kinematics: the loop's
  filtered actuated rates ``qdot`` (50 Hz low-pass of the encoders' differences) and
  ``J_a = dq_a/dx = A^T``, ``xdot = (A A^T)^-1 A qdot`` (the least-squares twist; exact for
  a consistent redundant reading).
- The desired twist and acceleration are finite differences of the desired poses the loop
  hands over (no access to the trajectory is needed, so the law runs on hardware, fused or
  not): ``xdot_d = (x_d[k] - x_d[k-1]) / T`` passed through the same first-order low-pass
  as the measured rates (so ``edot`` compares like with like, the PID's reasoning under
  model feed-forward), and ``xddot_d = (x_d[k] - 2 x_d[k-1] + x_d[k-2]) / T^2``, the
  acceleration at ``t - T``: first-order in the period, so the law's model error shrinks
  with the step.
- ``M``, ``h`` from :mod:`rppm_opt.models.dynamics` with ``mass`` (the calibrated machine's
  parameters by default, :meth:`MassParams.calibrated`; the feed-forward's are the plant's
  own); ``h`` at the measured twist. The passive bearings' friction ``w_f`` at the desired
  twist with the feed-forward's ramp (:data:`~rppm_opt.planning.feedforward.PASSIVE_FRICTION_RATE`:
  the model's sharp sign squeezes the platform as the wrists stick at a reversal).
- The drives' friction ``tau_f`` at the desired joint rates and the gear efficiency
  ``eta``, as the feed-forward (:meth:`~rppm_opt.models.dynamics.Dynamics.drive_torque`).

Gains: critically damped at a named bandwidth, ``Kp = wn^2``, ``Kd = 2 zeta wn`` with
``wn = 2 pi f_n`` (:class:`CTCGains`; ``f_n = 5 Hz``, ``zeta = 1`` by default, a tenth of the
rate filter's cut-off so its lag costs little phase). The error dynamics
``edd + Kd ed + Kp e = 0`` hold exactly only on an exact model; the rest is the model's
error.

Distribution: the per-cycle min-max (:class:`~rppm_opt.problems.DistributionSolver`, built
in :meth:`CTCController.configure`, warm-started from cycle to cycle) on the bounds that keep
each drive's command within its limit, ``eta lo + F_c <= tau <= eta hi - F_c`` (the drives'
Coulomb friction at its worst for either sign; the viscous part, under 0.01 N m here, is
left to the final clip of the command into the limits). A wrench beyond reach is scaled
along its direction into the reachable set (status INFEASIBLE, ``dist_scale`` < 1 in the
log, counted as ``ctc_beyond_reach_cycles`` in the summary).

Preload (:class:`PreloadSpec`, the registered controller ``"preload"``): each actuated joint's
distributed torque is kept at least ``tau_min`` from zero on the side ``sense`` (``+1``:
``tau >= tau_min``, ``-1``: ``tau <= -tau_min``), so no gearhead crosses its dead zone. The
distribution's bounds are tightened to that side; since the min-max gauge needs zero within
the box, the torques are written ``tau = c + u`` with ``c = sense tau_min`` and the solver
distributes ``w - A c`` over ``u`` within ``[lo - c, hi - c]`` (one-sided at zero): the
min-max of the torques *above* the preload floor, relative to the room left. The internal
part (the null space of ``A``) is what holds the floor, so the platform's wrench is the
same as without preload wherever both are feasible. ``sense="auto"`` takes the sign
pattern of the null-space direction with the widest margin at the mechanism's documented
start pose (the orthant an internal force can reach). :meth:`CTCController.check_run` checks
before the run that the floor can be held within the limits at every sampled instant of the
trajectory's desired motion (:class:`PreloadCheck`; ``simulate`` raises
:class:`~rppm_opt.errors.InfeasibleWrenchError` naming the time and the joint).

Step by step (:meth:`CTCController.compute`) and fused (:meth:`CTCController.symbolic_law`):
the task-space wrench is one CasADi function (``terms``) both evaluate; in the fused cycle
the min-max's warm facet check (:func:`~rppm_opt.problems.minmax.warm_facet_check`) answers
the distribution, and on a miss :meth:`CTCController.fused_finish` runs the solver and the
small ``law`` function (the same one :meth:`compute` calls) finishes the command.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from rppm_opt.errors import InfeasibleWrenchError, InvalidSettingError, RPPMError, ShapeError
from rppm_opt.models.drives import DCMotor, MotorLaw
from rppm_opt.models.mass_params import BEARINGS, MassParams
from rppm_opt.planning.feedforward import PASSIVE_FRICTION_RATE, trajectory_samples
from rppm_opt.planning.trajectory import start_pose
from rppm_opt.problems import DistributionSolver
from rppm_opt.problems.distribution import Status
from rppm_opt.problems.limits import torque_limits
from rppm_opt.problems.minmax import warm_facet_check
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
    NamedArrays,
    SymbolicLaw,
    positive_setting,
)
from rppm_opt.runtime.log import nanmax, percentiles

__all__ = [
    "CTCController",
    "CTCGains",
    "DesiredMemory",
    "PreloadCheck",
    "PreloadController",
    "PreloadSpec",
]

_OPTIMAL = STATUS_CODES[Status.OPTIMAL]
_INFEASIBLE = STATUS_CODES[Status.INFEASIBLE]

_SCALARS = (
    "ctc_us",
    "dist_status",
    "dist_ratio",
    "dist_scale",
    "wrench_fx",
    "wrench_fy",
    "wrench_mz",
    "pose_err_x",
    "pose_err_y",
    "pose_err_phi",
)
_PER_JOINT = ("tau_dist",)
X = {name: k for k, name in enumerate(_SCALARS)}


@dataclass(frozen=True)
class CTCGains:
    """Task-space gains by a stated rule: critically damped at ``bandwidth_hz``.

    ``wn = 2 pi bandwidth_hz``, ``Kp = wn^2`` (1/s^2), ``Kd = 2 damping wn`` (1/s), the same
    for x, y and phi (the mass matrix carries the units). Non-positive values raise
    :class:`~rppm_opt.errors.InvalidSettingError` naming the value.
    """

    bandwidth_hz: float = 30.0
    damping: float = 1.0

    def __post_init__(self) -> None:
        positive_setting(self.bandwidth_hz, "CTCGains.bandwidth_hz")
        positive_setting(self.damping, "CTCGains.damping")

    @property
    def wn(self) -> float:
        return 2.0 * np.pi * float(self.bandwidth_hz)

    @property
    def kp(self) -> float:
        return self.wn**2

    @property
    def kd(self) -> float:
        return 2.0 * float(self.damping) * self.wn


@dataclass(frozen=True)
class PreloadSpec:
    """An internal preload: every actuated joint's torque at least ``tau_min`` from zero.

    Attributes:
        tau_min: the floor, N m (positive), on the distributed torque (what passes the
            gear mesh to the link).
        sense: ``+1`` (``tau >= tau_min``) or ``-1`` (``tau <= -tau_min``), one for all
            joints or one per actuated joint; ``"auto"``: the sign pattern of the internal
            force with the widest margin at the start pose (module docstring).
        play_rad: the gearheads' play (full width at the output, rad; the data sheet's
            <= 1 deg), if known. Held on one flank, each motor leads its output by
            ``sense play / 2``, and the encoders sit on the motor side: the law then tracks
            the output's pose, ``x - (A A^T)^-1 A (sense play / 2)`` (first order in the
            play). 0: not compensated.
    """

    tau_min: float = 0.2
    sense: object = "auto"
    play_rad: float = 0.0

    def __post_init__(self) -> None:
        positive_setting(self.tau_min, "PreloadSpec.tau_min")
        if not (np.isfinite(self.play_rad) and self.play_rad >= 0.0):
            raise InvalidSettingError(
                f"PreloadSpec.play_rad must be >= 0 and finite, got {self.play_rad!r}"
            )
        if isinstance(self.sense, str):
            if self.sense != "auto":
                raise InvalidSettingError(
                    f"PreloadSpec.sense must be +1, -1, one per joint or 'auto', not {self.sense!r}"
                )
            return
        s = np.atleast_1d(np.asarray(self.sense, dtype=float))
        if not np.all(np.isin(s, (1.0, -1.0))):
            raise InvalidSettingError(
                f"PreloadSpec.sense must be +1 or -1 per joint, got {self.sense!r}"
            )

    def senses(self, A: np.ndarray) -> np.ndarray:
        """The per-joint senses for wrench matrix ``A`` (``m x n``) at the start pose."""
        n = A.shape[1]
        if not isinstance(self.sense, str):
            s = np.atleast_1d(np.asarray(self.sense, dtype=float))
            if s.size == 1:
                return np.full(n, s[0])
            if s.shape != (n,):
                raise ShapeError(f"PreloadSpec.sense needs 1 or {n} values, got {s.size}")
            return s
        return _auto_sense(A)


def _auto_sense(A: np.ndarray) -> np.ndarray:
    """The sign pattern whose orthant holds the null-space vector of widest margin.

    For each pattern ``s`` (up to sign) ``max t`` over ``A z = 0``, ``s_i z_i >= t``,
    ``|z| <= 1``: an LP in ``z, t``; the best pattern wins (first joint taken positive).
    """
    from scipy.optimize import linprog

    m, n = A.shape
    if n <= m:
        raise InvalidSettingError(
            f"a preload needs a redundant layout: {n} actuated joints for {m} wrench rows "
            "leave no internal force"
        )
    best, best_t = None, 0.0
    for tail in itertools.product((1.0, -1.0), repeat=n - 1):
        s = np.array((1.0, *tail))
        c = np.zeros(n + 1)
        c[-1] = -1.0
        A_ub = np.hstack([-np.diag(s), np.ones((n, 1))])  # t - s_i z_i <= 0
        A_eq = np.hstack([A, np.zeros((m, 1))])
        res = linprog(c, A_ub, np.zeros(n), A_eq, np.zeros(m),
                      bounds=[(-1, 1)] * n + [(None, None)], method="highs")  # fmt: skip
        if res.status == 0 and -res.fun > best_t + 1e-12:
            best, best_t = s, -res.fun
    if best is None:
        raise InvalidSettingError(
            "no internal force keeps every actuated joint off zero at the start pose: "
            "give PreloadSpec.sense explicitly"
        )
    return best


@dataclass(frozen=True)
class PreloadCheck:
    """Whether a preload can be held within the limits along a trajectory.

    Attributes:
        status: ``"ok"`` or ``"preload_infeasible"``.
        t: first time at which it cannot (None if never), s.
        joint: a joint at its bound there (None if never).
        max_ratio: the largest gauge of the torques above the floor (1: at a limit).
        samples: how many instants were checked.
    """

    status: str
    t: float | None
    joint: str | None
    max_ratio: float
    samples: int

    @property
    def ok(self) -> bool:
        return self.status == "ok"


class DesiredMemory:
    """The desired motion's memory of a task-space law: the last three desired poses (for
    the finite differences of the desired twist and acceleration) and the filtered desired
    twist, carried from cycle to cycle, step by step and as the fused cycle's state
    (:data:`DesiredMemory.layout`)."""

    def __init__(self, m: int) -> None:
        self.m = m
        self.pd1, self.pd2, self.pd3 = np.zeros(3), np.zeros(3), np.zeros(3)
        self.vdf = np.zeros(m)
        self.hist = 0

    def layout(self) -> tuple[tuple[str, int], ...]:
        """The parts of the fused cycle's carried state."""
        return (("pd1", 3), ("pd2", 3), ("pd3", 3), ("vdf", self.m), ("hist", 1))

    def reset(self) -> None:
        self.pd1[:] = self.pd2[:] = self.pd3[:] = 0.0
        self.vdf[:] = 0.0
        self.hist = 0

    def push(self, pd: np.ndarray, vdf_new: np.ndarray) -> None:
        """After a cycle: ``pd`` is the newest desired pose, ``vdf_new`` the filtered twist."""
        self.pd3[:] = self.pd2
        self.pd2[:] = self.pd1
        self.pd1[:] = pd
        self.vdf[:] = vdf_new
        self.hist = min(self.hist + 1, 3)

    def write(self, st) -> None:
        """Into a fused cycle's state buffers (names of :meth:`layout`)."""
        st.pd1[:], st.pd2[:], st.pd3[:], st.vdf[:] = self.pd1, self.pd2, self.pd3, self.vdf
        st.hist[0] = self.hist

    def read(self, st) -> None:
        """Back from a fused cycle's state buffers."""
        self.pd1[:], self.pd2[:], self.pd3[:], self.vdf[:] = st.pd1, st.pd2, st.pd3, st.vdf
        self.hist = int(st.hist[0])


class CTCController(Controller):
    """Computed-torque control in task space (see the module docstring).

    Args:
        gains: the bandwidth rule (:class:`CTCGains`).
        preload: an internal preload (:class:`PreloadSpec`), or None.
        mass: the model's masses and friction (default :meth:`MassParams.calibrated`).
        limits: the drives' command limits, N m (scalar, per joint or (lower, upper)).
        feedforward: the rate in the motor law's back-EMF term: ``"desired"`` (default),
            ``"measured"``; ``"model"`` is ``"desired"`` (the model is the law itself; the
            loop's feed-forward table is not used).
        rate_cutoff_hz: the loop's low-pass on the measured rates, which the desired twist
            goes through too.
        passive_friction_rate: band of the passive bearings' dry friction, rad/s (None: the
            model's own).
        backend: per-cycle back-end of the distribution solver (None: its default).

    Raises:
        InvalidSettingError: a non-positive gain, tau_min or cut-off; an unknown
            feed-forward.
    """

    name = "ctc"
    log_fields = _SCALARS + tuple(f"{k}_{j}" for k in _PER_JOINT for j in ALL_JOINTS)

    def __init__(
        self,
        gains: CTCGains | None = None,
        preload: PreloadSpec | None = None,
        mass: MassParams | None = None,
        limits=4.2,
        feedforward: str = "desired",
        rate_cutoff_hz: float = 50.0,
        passive_friction_rate: float | None = PASSIVE_FRICTION_RATE,
        backend: str | None = None,
    ) -> None:
        if feedforward not in FEEDFORWARDS:
            raise InvalidSettingError(
                f"feedforward must be one of {FEEDFORWARDS}, not {feedforward!r}"
            )
        if gains is not None and not isinstance(gains, CTCGains):
            raise InvalidSettingError(f"gains must be a CTCGains, got {gains!r}")
        if preload is not None and not isinstance(preload, PreloadSpec):
            raise InvalidSettingError(f"preload must be a PreloadSpec or None, got {preload!r}")
        self.gains = gains or CTCGains()
        self.preload = preload
        self.mass = mass
        self.limits_spec = limits
        self.feedforward = feedforward
        self.rate_cutoff_hz = positive_setting(rate_cutoff_hz, "rate_cutoff_hz")
        if passive_friction_rate is not None:
            positive_setting(passive_friction_rate, "passive_friction_rate")
        self.passive_friction_rate = passive_friction_rate
        self.backend = backend
        self.solver = None

    # -- building (once) ---------------------------------------------------------------
    def configure(self, robot, period: float, motor: DCMotor) -> None:
        self.robot = robot
        self.period = float(period)
        self.law = MotorLaw.of(motor)
        n, m = len(robot.actuated), robot.dof
        self.n, self.m = n, m
        mass = self.mass if self.mass is not None else MassParams.calibrated(robot.geometry)
        self.dynamics = dyn = robot.dynamics(mass)
        lim = torque_limits(self.limits_spec, n)
        self.torque_limits = lim
        lo, hi = dyn.drive_limits(lim.lo, lim.hi, None)
        self.sense = np.zeros(n)
        self.offset = np.zeros(n)  # c: tau = c + u
        if self.preload is not None:
            p0 = start_pose(robot)
            A0 = robot.wrench_matrix(p0)
            self.sense = self.preload.senses(A0)
            tmin = float(self.preload.tau_min)
            lo = np.where(self.sense > 0, tmin, lo)
            hi = np.where(self.sense < 0, -tmin, hi)
            bad = np.flatnonzero(lo > hi)
            if bad.size:
                j = robot.actuated[int(bad[0])]
                raise InvalidSettingError(
                    f"preload tau_min {tmin!r} N m is beyond joint {j}'s limit "
                    f"[{lim.lo[bad[0]]}, {lim.hi[bad[0]]}] N m (after its friction and gear "
                    "efficiency)"
                )
            self.offset = self.sense * tmin
        self.bounds = (lo, hi)
        self.shifted = torque_limits((lo - self.offset, hi - self.offset), n)
        self.solver = DistributionSolver(n, self.shifted, "minmax", self.backend, n_rows=m)
        self._alpha = 1.0 - np.exp(-2 * np.pi * self.rate_cutoff_hz * self.period)
        self.terms = self._terms_function()
        self.law_fn = self._law_function()
        self.memory = DesiredMemory(m)  # the previous desired poses, the filtered twist
        self._u = np.zeros(n)
        self._extras = np.full(len(self.log_fields), np.nan)
        slot = {j: k for k, j in enumerate(ALL_JOINTS)}
        self._cols = len(_SCALARS) + np.array([slot[j] for j in robot.actuated])
        self._pinv_cycles = 0

    def _terms_function(self) -> ca.Function:
        """``(p, qdot, qdotd, pd, pd1, pd2, pd3, vdf, hist) -> (w_shift, w, A, vdf_new, e,
        tau_f, twist)``: the law's task-space wrench (module docstring), one function."""
        dyn = self.dynamics
        F = dyn.functions
        n, m, T = self.n, self.m, self.period
        g = self.gains
        sym = ca.SX.sym
        p, qdot, qdotd = sym("p", 3), sym("qdot", n), sym("qdotd", n)
        pd, pd1, pd2, pd3 = sym("pd", 3), sym("pd1", 3), sym("pd2", 3), sym("pd3", 3)
        vdf, hist = sym("vdf", m), sym("hist")
        x = p[:m]
        A = F.wrench_matrix(x)
        if self.preload is not None and self.preload.play_rad > 0.0:
            # the output's pose: each motor leads its output by sense * play / 2
            dq = ca.DM(self.sense * (0.5 * float(self.preload.play_rad)))
            x = x - ca.solve(A @ A.T, A @ dq)
            A = F.wrench_matrix(x)
        twist = ca.solve(A @ A.T, A @ qdot)
        h1, h2, h3 = hist >= 1, hist >= 2, hist >= 3
        xd, xd1, xd2, xd3 = pd[:m], pd1[:m], pd2[:m], pd3[:m]
        v_raw = ca.if_else(h1, (xd - xd1) / T, ca.SX.zeros(m))
        a_d = ca.if_else(
            h3, (2 * xd - 5 * xd1 + 4 * xd2 - xd3) / T**2,
            ca.if_else(h2, (xd - 2 * xd1 + xd2) / T**2, ca.SX.zeros(m)),
        )  # fmt: skip
        vdf_new = vdf + self._alpha * (v_raw - vdf)
        e = xd - x
        if m == 3:
            d = e[2]
            e = ca.vertcat(e[0], e[1], ca.atan2(ca.sin(d), ca.cos(d)))
        edot = vdf_new - twist
        acc = a_d + g.kd * edot + g.kp * e
        w = F.mass_matrix(x) @ acc + F.velocity_terms(x, twist)
        if dyn.passive:
            jp = F.passive_jacobian(x)
            rates_p = jp @ v_raw
            par = dyn.params
            bc = ca.DM([par.bearing_coulomb[BEARINGS.index(q)] for q in dyn.passive])
            bv = ca.DM([par.bearing_viscous[BEARINGS.index(q)] for q in dyn.passive])
            band = self.passive_friction_rate or par.coulomb_velocity
            w = w + jp.T @ (bc * ca.tanh(rates_p / band) + bv * rates_p)
        tau_f = F.actuated_friction(qdotd)
        w_shift = w - A @ ca.DM(self.offset)
        outs = [w_shift, w, ca.reshape(A, m * n, 1), vdf_new, e, tau_f, twist]
        return ca.Function(
            f"rppm_ctc_terms_{self.name}", [p, qdot, qdotd, pd, pd1, pd2, pd3, vdf, hist],
            ca.cse([ca.densify(o) for o in outs]),
            ["p", "qdot", "qdotd", "pd", "pd1", "pd2", "pd3", "vdf", "hist"],
            ["w_shift", "w", "A", "vdf_new", "e", "tau_f", "twist"],
        )  # fmt: skip

    def _law_function(self) -> ca.Function:
        """``(u, tau_f, rate) -> (tau_dist, tau, volts)``: the preload offset added, the
        drives' friction and efficiency, the clip into the limits, the motor law."""
        n = self.n
        sym = ca.SX.sym
        u, tau_f, rate = sym("u", n), sym("tau_f", n), sym("rate", n)
        tau_dist = u + ca.DM(self.offset)
        eta = ca.DM(self.dynamics.efficiency)
        lim = self.torque_limits
        tau = ca.fmin(ca.fmax((tau_dist + tau_f) / eta, ca.DM(lim.lo)), ca.DM(lim.hi))
        volts = self.law.voltage_symbolic(rate, tau)
        return ca.Function(
            f"rppm_ctc_law_{self.name}", [u, tau_f, rate], [tau_dist, tau, volts],
            ["u", "tau_f", "rate"], ["tau_dist", "tau", "volts"],
        )  # fmt: skip

    def reset(self, state: ControlState) -> None:
        self.memory.reset()
        self.solver.reset()

    # -- before the run ------------------------------------------------------------------
    def check_run(self, trajectory, duration: float | None = None, step: float = 0.01):
        """Can the preload be held within the limits along ``trajectory``? (PreloadCheck)

        The desired motion's required wrench (the model's inverse dynamics, exact
        derivatives of the trajectory) at every ``step`` seconds, distributed with the
        preload's bounds; the first instant beyond reach is named with a joint at its bound.
        Call after :meth:`configure`. Without a preload: ``"ok"``.
        """
        if self.preload is None:
            return PreloadCheck("ok", None, None, 0.0, 0)
        dur = trajectory.duration if duration is None else duration
        if not np.isfinite(dur):
            dur = 60.0
        t = np.arange(0.0, dur + 0.5 * step, step)
        x, v, a = trajectory_samples(trajectory, t)
        m = self.m
        x, v, a = x[:, :m], v[:, :m], a[:, :m]
        dyn = self.dynamics
        solver = DistributionSolver(self.n, self.shifted, "minmax", n_rows=m)
        u = np.zeros(self.n)
        worst = 0.0
        for k in range(t.size):
            w = dyn.required_wrench(x[k], v[k], a[k])
            A = self.robot.wrench_matrix(x[k] if m == 3 else np.append(x[k], 0.0))
            status, ratio, scale = solver.solve_into(A, w - A @ self.offset, u)
            worst = max(worst, ratio if status is Status.OPTIMAL else 1.0 / max(scale, 1e-300))
            if status is not Status.OPTIMAL:
                idx = self.shifted.at_limit(u, 1.0, rtol=1e-6)
                i = int(idx[0]) if idx.size else int(np.argmax(self.shifted.ratios(u)))
                return PreloadCheck(
                    "preload_infeasible", float(t[k]), self.robot.actuated[i], worst, k + 1
                )
        return PreloadCheck("ok", None, None, float(worst), int(t.size))

    def require_run(
        self, robot, period: float, motor: DCMotor, trajectory, duration: float | None = None
    ) -> PreloadCheck:
        """Before a run (``simulate`` calls it): configure for ``robot`` and :meth:`check_run`,
        raising :class:`~rppm_opt.errors.InfeasibleWrenchError` (status
        ``preload_infeasible``, the time and the joint) when it fails. Nothing to check
        without a preload."""
        if self.preload is None:
            return PreloadCheck("ok", None, None, 0.0, 0)
        self.configure(robot, period, motor)
        chk = self.check_run(trajectory, duration)
        if not chk.ok:
            raise InfeasibleWrenchError(
                f"preload_infeasible: a preload of {self.preload.tau_min!r} N m (senses "
                f"{self.sense.astype(int).tolist()}) cannot be held within the limits at "
                f"t = {chk.t:.3f} s: joint {chk.joint} is at its bound"
            )
        return chk

    # -- the cycle -----------------------------------------------------------------------
    def _distribute(self, A: np.ndarray, w_shift: np.ndarray, x: np.ndarray) -> None:
        """The min-max of ``w_shift`` into ``self._u``; statuses into the extras ``x``."""
        u = self._u
        try:
            status, ratio, scale = self.solver.solve_into(A, w_shift, u)
        except (RPPMError, np.linalg.LinAlgError, ArithmeticError) as exc:
            self._last_error = f"{type(exc).__name__}: {exc}"
            status, ratio, scale = Status.SOLVER_FAILURE, np.nan, np.nan
        if status not in (Status.OPTIMAL, Status.INFEASIBLE):
            # no answer: the least-squares torques scaled into the shifted bounds
            try:
                u[:] = A.T @ np.linalg.solve(A @ A.T, w_shift)
            except np.linalg.LinAlgError:
                u[:] = 0.0
            r = self.shifted.ratio(u)
            if r > 1.0:
                u *= 1.0 / r
            self._pinv_cycles += 1
        x[X["dist_status"]] = STATUS_CODES[status]
        x[X["dist_ratio"]] = ratio
        x[X["dist_scale"]] = scale

    def _rate(self, state: ControlState, desired: Desired) -> np.ndarray:
        return state.qdot if self.feedforward == "measured" else desired.qdot

    def compute(self, state: ControlState, desired: Desired) -> Command:
        t0 = time.perf_counter()
        x = self._extras
        x[:] = np.nan
        pose, pd = state.pose, desired.pose
        p = np.array([pose.x, pose.y, pose.phi])
        pdv = np.array([pd.x, pd.y, pd.phi])
        mem = self.memory
        out = self.terms(p, state.qdot, desired.qdot, pdv, mem.pd1, mem.pd2, mem.pd3, mem.vdf,
                         float(mem.hist))  # fmt: skip
        w_shift, w, A, vdf_new, e = (np.asarray(o, dtype=float).ravel() for o in out[:5])
        tau_f = np.asarray(out[5], dtype=float).ravel()
        A = A.reshape(self.m, self.n, order="F")
        self._distribute(A, w_shift, x)
        tau_dist, tau, volts = (
            np.asarray(o, dtype=float).ravel()
            for o in self.law_fn(self._u, tau_f, self._rate(state, desired))
        )
        mem.push(pdv, vdf_new)
        x[X["wrench_fx"] : X["wrench_fx"] + self.m] = w
        x[X["pose_err_x"] : X["pose_err_x"] + self.m] = e
        x[self._cols] = tau_dist
        x[X["ctc_us"]] = (time.perf_counter() - t0) * 1e6
        return Command(tau, volts, x)

    # -- the law in the fused cycle -----------------------------------------------------------
    def cycle_layout(self, robot) -> CycleLayout:
        n, m = len(robot.actuated), robot.dof
        return CycleLayout(
            state=DesiredMemory(m).layout(),
            inputs=(("facet", 2 * n + 1),),
        )

    def symbolic_law(self, c: CycleSymbols) -> SymbolicLaw:
        n, m = self.n, self.m
        S = c.state
        pd = c.desired["pose_d"]
        w_shift, w, A_v, vdf_new, e, tau_f, _ = self.terms(
            c.p, c.qdot, c.qdotd, pd, S["pd1"], S["pd2"], S["pd3"], S["vdf"], S["hist"]
        )
        A = ca.reshape(A_v, m, n)
        facet = c.inputs["facet"]
        e_i, e_j, has_pair = facet[:n], facet[n : 2 * n], facet[2 * n]
        sh = self.shifted
        tau_facet, s_facet, ok_facet = warm_facet_check(
            A, w_shift, e_i, e_j, sh.lo.tolist(), sh.hi.tolist()
        )
        w_zero = 1
        for k in range(m):
            w_zero = w_zero * (w_shift[k] == 0)
        u = ca.if_else(w_zero, ca.SX.zeros(n), tau_facet)
        hit = ca.fmax(w_zero, has_pair * ok_facet)
        rate = c.qdot if self.feedforward == "measured" else c.qdotd
        tau_dist, tau, volts = self.law_fn(u, tau_f, rate)
        nan = ca.SX(np.nan)
        x = [nan] * len(self.log_fields)
        x[X["dist_status"]], x[X["dist_scale"]] = ca.SX(_OPTIMAL), ca.SX(1.0)
        x[X["dist_ratio"]] = ca.if_else(w_zero, 0.0, s_facet)
        for k in range(m):
            x[X["wrench_fx"] + k] = w[k]
            x[X["pose_err_x"] + k] = e[k]
        for j, col in enumerate(self._cols.tolist()):
            x[col] = tau_dist[j]
        state = {"pd1": pd, "pd2": S["pd1"], "pd3": S["pd2"], "vdf": vdf_new,
                 "hist": ca.fmin(S["hist"] + 1, 3)}  # fmt: skip
        finite = ca.mmin(ca.fabs(A_v) < ca.inf) * ca.mmin(ca.fabs(w_shift) < ca.inf)
        outputs = {
            "tau": tau, "volts": volts, "A": A_v, "w_shift": w_shift, "tau_f": tau_f,
            "rate": rate, "w_nonzero": 1 - w_zero, "extras": ca.vertcat(*x),
        }  # fmt: skip
        return SymbolicLaw(
            outputs=outputs, state=state, ok=hit * finite, functions={"law": self.law_fn}
        )

    def fused_key(self) -> tuple:
        return (
            type(self).__qualname__, self.name, self.feedforward, repr(self.law),
            float(self._alpha), repr(self.gains), self.period, repr(self.dynamics.params),
            tuple(self.offset.tolist()), tuple(self.shifted.lo.tolist()),
            tuple(self.shifted.hi.tolist()), tuple(self.torque_limits.lo.tolist()),
            tuple(self.torque_limits.hi.tolist()), self.passive_friction_rate,
            repr(self.preload), tuple(self.sense.tolist()), self.backend,
        )  # fmt: skip

    def fused_start(self, io: FusedIO) -> None:
        self.memory.write(io.state)
        self._io = io
        self._law_io = io.functions["law"]
        self._law_out = NamedArrays(self._law_io.outputs)
        self._ok_name = f"{self.name}_ok"
        self._pair_seen = ()
        self._set_pair()

    def fused_finish(self, io: FusedIO, t: float, t_law: float) -> tuple:
        o = io.outputs
        if getattr(o, self._ok_name)[0] == 1.0:
            if o.w_nonzero[0] != 0.0:
                self.solver.warm_hits += 1
            x = o.extras
            x[X["ctc_us"]] = (time.perf_counter() - t_law) * 1e6
            return o.tau, o.volts, x
        x = self._extras
        x[:] = o.extras
        A = o.A.reshape(self.m, self.n, order="F").copy()
        self._distribute(A, o.w_shift.copy(), x)
        self._set_pair()
        li = self._law_io.inputs
        li["u"][:] = self._u
        li["tau_f"][:] = o.tau_f
        li["rate"][:] = o.rate
        self._law_io()
        out = self._law_out
        x[self._cols] = out.tau_dist
        x[X["ctc_us"]] = (time.perf_counter() - t_law) * 1e6
        return out.tau, out.volts, x

    def _set_pair(self) -> None:
        """The solver's warm facet (its spanning joints) as the cycle function's input."""
        pair = self.solver.warm_span if self.solver.backend == "zonotope" else None
        if pair == self._pair_seen:
            return
        n = self.n
        facet = self._io.inputs.facet
        facet[:] = 0.0
        if pair is not None:
            facet[pair[0]] = 1.0
            if len(pair) > 1:
                facet[n + pair[1]] = 1.0
            facet[2 * n] = 1.0
        self._pair_seen = pair

    def fused_end(self, io: FusedIO) -> None:
        self.memory.read(io.state)

    # -- after the run -------------------------------------------------------------------
    def run_summary(self, log) -> dict:
        """Distribution and preload figures of the run (see the keys)."""
        if log.rows == 0 or "ctc_us" not in log.columns:
            return {}
        us = log.column("ctc_us")
        status = log.column("dist_status")
        tau_dist = np.column_stack([log.column(f"tau_dist_{j}") for j in self.robot.actuated])
        out = {
            "ctc_gains": {
                "bandwidth_hz": self.gains.bandwidth_hz,
                "damping": self.gains.damping,
                "kp": self.gains.kp,
                "kd": self.gains.kd,
            },
            "ctc_us": percentiles(us[np.isfinite(us)]),
            "ctc_beyond_reach_cycles": int(np.sum(status == _INFEASIBLE)),
            "ctc_solver_failure_cycles": int(self._pinv_cycles),
            "ctc_peak_tau_dist_nm": nanmax(np.abs(tau_dist)),
            "dist_warm_hits": int(self.solver.warm_hits),
            "dist_cold_solves": int(self.solver.cold_solves),
        }
        if self.preload is not None:
            margin = np.nanmin(self.sense * tau_dist, axis=0) if tau_dist.size else np.array([])
            out["preload_tau_min_nm"] = float(self.preload.tau_min)
            out["preload_sense"] = self.sense.astype(int).tolist()
            out["preload_min_margin_nm"] = dict(
                zip(self.robot.actuated, np.round(margin, 9).tolist(), strict=True)
            )
        return out


class PreloadController(CTCController):
    """:class:`CTCController` with an internal preload by default (the name ``"preload"``):
    ``PreloadSpec(tau_min=0.2, sense="auto")`` unless given."""

    name = "preload"

    def __init__(self, gains=None, preload: PreloadSpec | None = None, **kw) -> None:
        super().__init__(gains, preload or PreloadSpec(), **kw)
