"""Hybrid position/force control with the optimal torque distribution in the loop.

The thesis's hybrid law (Chapter 3, Eq. 3.14), per actuated joint, with no position
integrator (so that two integrators do not fight):

    tau = Kp e + Kv edot + tau_For,    tau_For = K_F integral((tau_des - tau_sensed) dt),
    V   = N K_emf qdot_ff + R_A / (N K_T) tau        (:class:`~rppm_opt.models.drives.MotorLaw`).

The PD part and the motor law are the PID controller's (:class:`PIDController` with
``Ki = 0``); only the force term is new here.

The force integral is read as Eq. 3.14 writes it, with the ``dt``, the same way as the PID's
Eq. 3.10 (``integral += e * period``, :mod:`rppm_opt.runtime.control.pid`): at each cycle
``I += (tau_des - tau_sensed) * period``, so ``K_F`` is in 1/s (thesis 0.875 1/s) and the
force term ``K_F I`` in N m. With ``K_F`` = 0.875 1/s the force loop is slow (time constant
about ``1 / K_F`` ~ 1.1 s against the sensed torque), far from any sampling limit of the
1 kHz loop. The force term is clamped, ``|K_F I| <= force_limit_nm`` (an assumption: the
thesis states no clamp; :class:`HybridGains`).

Sensed torques. The load cells give the force each branch exerts on the platform at its
wrist, ``F_j`` on global axes (``ControlState.wrist_forces``). In static equilibrium the
platform pushes back on the branch with ``-F_j``, so the torque the branch's joints must
hold is ``tau_s = (w_j - b_j) x F_j`` at the shoulder and ``tau_e = (w_j - e_j) x F_j`` at the
elbow (:meth:`rppm_opt.RPPM.joint_torques`), at the FDS pose. A positive torque is
counter-clockwise, the convention of the wrench matrix, so ``A tau_sensed`` is the wrench the
branches apply to the platform (for fully actuated branches exactly the cells' resultant).
``tests/runtime/control/test_hybrid.py`` checks both against the plant's motor torques at rest.

Desired torques. A :class:`~rppm_opt.runtime.control.wrench_profile.WrenchProfile` gives the wrench
``F`` the joints are to apply to the platform (zero for free motion, ``-W_ext`` to hold an
external load ``W_ext``; ``Desired.wrench`` overrides it when the loop provides one). A
:class:`~rppm_opt.problems.DistributionSolver` built in :meth:`HybridController.configure`
(never in the cycle), warm-started from the previous cycle, gives ``tau_F`` with
``A tau_F = F`` (method ``"minmax"``, ``"qp"`` or ``"pinv"``). A requested internal force is
given as joint torques ``tau_int`` and enters through its null-space projection,
``tau_des = tau_F + (I - A^+ A) tau_int``, so it never changes the platform wrench; this is
continuous along a path (no null-space basis whose sign or rotation could flip).

Faults and the fallback policy (:class:`FaultPolicy`): each cycle is classified as

- ``wrench_beyond_capacity``: the distribution reports INFEASIBLE; fallback: the torques of
  the largest reachable fraction of the wrench (within the limits);
- ``distribution_failure``: the solver raised, or returned SINGULAR / SOLVER_FAILURE /
  ITERATION_LIMIT; fallback: ``A^+ F`` (or the previous ``tau_des`` if ``A`` is singular);
- ``load_cell_dropout``: a load-cell channel has not changed for ``stale_cycles`` cycles
  (a live cell always shows noise); fallback: the force integral is frozen (PD plus the last
  force correction), the sensed torques are not used.

A fault that persists for ``grace_cycles`` consecutive cycles raises
:class:`~rppm_opt.errors.SafetyTripError` with that name: the loop then takes the stop path
(amplifiers off, log kept). A saturated channel never reaches the controller: the loop's
reading check stops at once with ``saturated_reading``.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from rppm_opt.errors import InvalidSettingError, RPPMError, SafetyTripError, ShapeError
from rppm_opt.models.drives import DCMotor
from rppm_opt.problems import DistributionSolver
from rppm_opt.problems.distribution import REGULARISATION, Distribution, Status
from rppm_opt.problems.limits import torque_limits
from rppm_opt.problems.minmax import warm_facet_check
from rppm_opt.runtime.control.base import (
    ALL_JOINTS,
    STATUS_CODES,
    ControlState,
    CycleLayout,
    CycleSymbols,
    Desired,
    FusedIO,
    NamedArrays,
    SymbolicLaw,
)
from rppm_opt.runtime.control.pid import PIDController, PIDGains
from rppm_opt.runtime.control.wrench_profile import ConstantWrench, WrenchProfile
from rppm_opt.runtime.log import nanmax, percentiles

__all__ = [
    "ALL_JOINTS",
    "FAULTS",
    "STATUS_CODES",
    "FaultPolicy",
    "HybridController",
    "HybridGains",
    "PinvSolver",
    "sensed_joint_torques",
]

_OPTIMAL = STATUS_CODES[Status.OPTIMAL]

#: Fault codes logged in ``fault`` (0: none), in the order they are checked.
FAULTS = ("load_cell_dropout", "distribution_failure", "wrench_beyond_capacity")


_SCALARS = (
    "dist_solve_us",
    "dist_status",
    "dist_ratio",
    "dist_scale",
    "fault",
    "pinv_peak_nm",
    "hybrid_us",
    "wrench_d_fx",
    "wrench_d_fy",
    "wrench_d_mz",
    "wrench_m_fx",
    "wrench_m_fy",
    "wrench_m_mz",
)
_PER_JOINT = ("tau_des", "tau_sensed", "tau_force")

#: Index of each scalar extra, and the wrench groups (the extras are written by name).
X = {name: k for k, name in enumerate(_SCALARS)}
X_WRENCH_D = slice(X["wrench_d_fx"], X["wrench_d_mz"] + 1)
X_WRENCH_M = slice(X["wrench_m_fx"], X["wrench_m_mz"] + 1)


def _clip(x, bound: float):
    return ca.fmin(ca.fmax(x, -bound), bound)


@dataclass(frozen=True)
class HybridGains:
    """Hybrid gains at the output shaft; the thesis's values by default.

    Attributes:
        kp: N m/rad.
        kv: N m s/rad.
        kf: force-integral gain ``K_F`` of Eq. 3.14, 1/s (the integral of the torque error
            over time, ``dt`` included; thesis 0.875).
        force_limit_nm: clamp of the force term, ``|K_F I| <= force_limit_nm`` per joint,
            N m. The thesis states no clamp: 4.2 N m (its Chapter 5 torque limit) is an
            assumption of this project, not a thesis value; the hybrid run's sensitivity to
            it is measured by :func:`rppm_opt.studies.lab.calibrate.clamp_sweep`.
    """

    kp: float = 100.0
    kv: float = 20.0
    kf: float = 0.875
    force_limit_nm: float = 4.2


@dataclass(frozen=True)
class FaultPolicy:
    """How long a force-control fault is ridden out before the named stop.

    Attributes:
        grace_cycles: consecutive faulty cycles (on the fallback) before the stop.
        stale_cycles: cycles a load-cell channel may stay unchanged before it counts as
            dropped out (None: never; use with noise-free simulated cells).
        stale_tol_n: change (N) below which a channel counts as unchanged.
    """

    grace_cycles: int = 50
    stale_cycles: int | None = 50
    stale_tol_n: float = 1e-9


def sensed_joint_torques(robot, pose, wrist_forces: np.ndarray) -> np.ndarray:
    """Actuated-joint torques (``robot.actuated`` order) that hold the measured wrist forces.

    Args:
        robot: the :class:`rppm_opt.RPPM`.
        pose: the (FDS) pose.
        wrist_forces: (nb, 2) force of each branch on the platform, global axes, N.
    """
    return robot.actuated_joint_torques(pose, wrist_forces)


class PinvSolver:
    """``tau = A^+ F`` every cycle, with the statuses of :class:`DistributionSolver`.

    The closed form ``A^T (A A^T)^-1 F`` (a 3 x 3 solve): beyond the limits the torques are
    scaled into them (INFEASIBLE, ``scale`` < 1); a singular ``A`` gives SINGULAR.
    """

    def __init__(self, limits) -> None:
        self.limits = limits

    def reset(self) -> None:
        """Nothing to forget: the pseudo-inverse has no warm start."""

    def solve(self, A: np.ndarray, wrench: np.ndarray) -> Distribution:
        t0 = time.perf_counter()
        try:
            tau = A.T @ np.linalg.solve(A @ A.T, wrench)
        except np.linalg.LinAlgError:
            tau, status, scale = np.zeros(A.shape[1]), Status.SINGULAR, 0.0
        else:
            status, scale = Status.OPTIMAL, 1.0
        ratio = self.limits.ratio(tau)
        if ratio > 1.0 + 1e-9:
            status, scale = Status.INFEASIBLE, 1.0 / ratio
            tau = tau * scale
            ratio = self.limits.ratio(tau)
        return Distribution(
            tau, ratio, status, scale, (), None, time.perf_counter() - t0, "pinv", None
        )

    def solve_into(self, A: np.ndarray, wrench: np.ndarray, tau: np.ndarray) -> tuple:
        """:meth:`solve`'s torques into ``tau``; ``(status, max_ratio, scale)`` (the
        per-cycle call of :meth:`DistributionSolver.solve_into`)."""
        d = self.solve(A, wrench)
        tau[:] = d.tau
        return d.status, d.max_ratio, d.scale


class HybridController(PIDController):
    """The thesis's hybrid position/force controller (see the module docstring).

    Args:
        gains: PD and force gains.
        wrench: the desired platform wrench: a :class:`WrenchProfile`, a constant (fx, fy,
            mz), or None (free motion, zero).
        internal: requested internal force as joint torques (``robot.actuated`` order); only
            its null-space part is applied. None: zero.
        method: distribution method, ``"minmax"``, ``"qp"`` or ``"pinv"``.
        limits: torque limits of the distribution (scalar, per joint or (lower, upper));
            the thesis's Chapter 5 value 4.2 N m by default.
        backend: per-cycle back-end of the solver (None: its default).
        feedforward: rate in the motor law's back-EMF term, ``"desired"`` or ``"measured"``;
            or ``"model"``: the desired rate, the model's torque ``Desired.tau_ff`` added
            to the command, and the platform's inertial wrench ``Desired.wrench_ff`` added
            to the desired wrench (so the force loop does not fight the motion's own
            inertial forces at the cells).
        policy: fault handling.
        force_space: where the force integral acts: ``"joint"`` (the thesis's law, every
            joint-torque direction) or ``"internal"`` (only the null space of ``A``, the
            internal force; the wrench part ``tau_des`` is fed forward instead, so the PD
            keeps full authority over the platform's motion).
        regularisation: ``eps`` of the ``"qp"`` method (the problems' default; see
            :data:`rppm_opt.problems.distribution.REGULARISATION` for why 1e-2).
        tare: take the cells' reading at :meth:`reset` (machine at rest, unloaded) as their
            zero, as the lab does at power-up. Without it a cell's offset is a wrench the
            force integral can never null on a free platform, and it winds up.
    """

    name = "hybrid"
    log_fields = _SCALARS + tuple(f"{k}_{j}" for k in _PER_JOINT for j in ALL_JOINTS)

    def __init__(
        self,
        gains: HybridGains | None = None,
        wrench: WrenchProfile | np.ndarray | None = None,
        internal: np.ndarray | None = None,
        method: str = "minmax",
        limits=4.2,
        backend: str | None = None,
        feedforward: str = "desired",
        policy: FaultPolicy | None = None,
        tare: bool = True,
        force_space: str = "joint",
        regularisation: float = REGULARISATION,
    ) -> None:
        if method not in ("minmax", "qp", "pinv"):
            raise InvalidSettingError(f"method must be 'minmax', 'qp' or 'pinv', not {method!r}")
        self.hybrid_gains = gains or HybridGains()
        g = self.hybrid_gains
        if not g.kf >= 0.0:
            raise InvalidSettingError(f"the force gain must be non-negative, got {g.kf!r}")
        super().__init__(PIDGains(g.kp, g.kv, 0.0), feedforward)
        if wrench is not None and not isinstance(wrench, WrenchProfile):
            wrench = ConstantWrench(wrench)
        self.profile = wrench
        self.internal = None if internal is None else np.asarray(internal, dtype=float)
        self.method = method
        self.limits_spec = limits
        self.backend = backend
        self.policy = policy or FaultPolicy()
        self.tare = tare
        if force_space not in ("joint", "internal"):
            raise InvalidSettingError(
                f"force_space must be 'joint' or 'internal', not {force_space!r}"
            )
        self.force_space = force_space
        self.regularisation = regularisation
        self.solver = None

    @property
    def desired_torques(self) -> np.ndarray:
        """This cycle's ``tau_des`` (distribution plus internal force), ``robot.actuated`` order."""
        return self._tau_des

    # -- building (once) ---------------------------------------------------------------
    def _make_solver(self, n: int, m: int):
        """The per-cycle distribution solver (tests override this to inject failures)."""
        if self.method == "pinv":
            return PinvSolver(torque_limits(self.limits_spec, n))
        return DistributionSolver(
            n, self.limits_spec, self.method, self.backend, n_rows=m,
            regularisation=self.regularisation,
        )  # fmt: skip

    def configure(self, robot, period: float, motor: DCMotor) -> None:
        super().configure(robot, period, motor)
        self.robot = robot
        n = len(robot.actuated)
        self.m = 2 if robot.mechanism == "5bar" else 3
        self.planar = self.m == 3
        self._profile = self.profile or ConstantWrench(np.zeros(self.m))
        if self._profile.wrench_size != self.m:
            raise ShapeError(
                f"the wrench profile has {self._profile.wrench_size} components; the "
                f"{robot.mechanism} needs {self.m}"
            )
        if self.internal is not None and self.internal.shape != (n,):
            raise ShapeError(f"internal torques need shape ({n},), got {self.internal.shape}")
        self.solver = self._make_solver(n, self.m)
        self.torque_limits = torque_limits(self.limits_spec, n)
        self.force_integral = np.zeros(n)
        self._flim = self.hybrid_gains.force_limit_nm / max(self.hybrid_gains.kf, 1e-300)
        self._wrench = np.zeros(self.m)
        self._tau_des = np.zeros(n)
        self._tau_solved = np.zeros(n)  # the solver's answer, before it becomes tau_des
        self._extras = np.full(len(self.log_fields), np.nan)
        slot = {j: k for k, j in enumerate(ALL_JOINTS)}
        base = len(_SCALARS)
        cols = np.array([slot[j] for j in robot.actuated])
        self._cols = {k: base + i * len(ALL_JOINTS) + cols for i, k in enumerate(_PER_JOINT)}
        nc = 2 * len(robot.branches)
        self._cells_prev = np.full(nc, np.nan)
        self._stale = np.zeros(nc, dtype=int)
        self._fault_run = dict.fromkeys(FAULTS, 0)
        self._last_error = ""
        self._pinv = None
        self.cell_zero = np.zeros((len(robot.branches), 2))

    def reset(self, state: ControlState) -> None:
        super().reset(state)
        self.force_integral[:] = 0.0
        self.solver.reset()
        self._tau_des[:] = 0.0
        self._cells_prev[:] = self._platform_frame(state).ravel()
        self._stale[:] = 0
        self._fault_run = dict.fromkeys(FAULTS, 0)
        self.cell_zero[:] = self._platform_frame(state) if self.tare else 0.0
        self._started = False

    def _bumpless_start(self, pd: np.ndarray, A: np.ndarray | None) -> None:
        """First cycle: start the force integral where it cancels the PD's force.

        At activation the machine rests at the pose it is told to hold, so whatever the PD
        pushes with is the readings' inconsistency (homing errors of a redundant layout):
        it would only squeeze the platform. Starting the integral at ``-PD / K_F`` (its
        internal part for ``force_space="internal"``) removes that kick from the first cycles.
        """
        self._started = True
        kf = self.hybrid_gains.kf
        if kf <= 0.0:
            return
        start = -pd
        if self.force_space == "internal" and self._pinv is not None:
            start = start - self._pinv @ (A @ start)
        np.clip(start / kf, -self._flim, self._flim, out=self.force_integral)

    # -- the cycle -----------------------------------------------------------------------
    def _platform_frame(self, state: ControlState) -> np.ndarray:
        """The wrist forces back in the platform frame the cells measure in."""
        if not self.planar:
            return state.wrist_forces
        c, s = np.cos(state.pose.phi), np.sin(state.pose.phi)
        return state.wrist_forces @ np.array([[c, -s], [s, c]])

    def _tared(self, state: ControlState) -> np.ndarray:
        """Wrist forces (global axes) minus the cells' zero taken at reset."""
        if not self.planar:
            return state.wrist_forces - self.cell_zero
        c, s = np.cos(state.pose.phi), np.sin(state.pose.phi)
        return state.wrist_forces - self.cell_zero @ np.array([[c, s], [-s, c]])

    def _cells_stale(self, state: ControlState) -> bool:
        """A channel (platform frame, as the cells read) unchanged for ``stale_cycles``."""
        if self.policy.stale_cycles is None:
            return False
        return self._cells_stale_at(self._platform_frame(state).ravel())

    def _cells_stale_at(self, f: np.ndarray) -> bool:
        """:meth:`_cells_stale` for the channels ``f`` (platform frame, flat)."""
        if self.policy.stale_cycles is None:
            return False
        moved = np.abs(f - self._cells_prev) > self.policy.stale_tol_n
        self._stale += 1
        self._stale[moved] = 0
        self._cells_prev[:] = f
        return bool(np.any(self._stale >= self.policy.stale_cycles))

    def _distribute(self, A: np.ndarray | None, wrench: np.ndarray, x: np.ndarray) -> str | None:
        """``tau_des`` for this cycle into ``self._tau_des``; the fault it met, if any."""
        if A is None:
            return "distribution_failure"  # no wrench matrix at this pose: hold tau_des
        tau = self._tau_solved
        t0 = time.perf_counter()
        try:  # the per-cycle path: no result object (DistributionSolver.solve_into)
            status, ratio, scale = self.solver.solve_into(A, wrench, tau)
        except Exception as exc:  # any solver failure takes the fallback, never the cycle
            x[X["dist_status"]] = STATUS_CODES[Status.SOLVER_FAILURE]
            self._last_error = f"{type(exc).__name__}: {exc}"
            status = None
        if status is not None:
            x[X["dist_solve_us"]] = (time.perf_counter() - t0) * 1e6
            x[X["dist_status"]] = STATUS_CODES[status]
            x[X["dist_ratio"]] = ratio
            x[X["dist_scale"]] = scale
            if status is Status.OPTIMAL:
                self._tau_des[:] = tau
                return None
            if status is Status.INFEASIBLE:
                self._tau_des[:] = tau  # the largest reachable fraction, within limits
                self._last_error = (
                    f"wrench {wrench.tolist()} beyond capacity: reachable scale {scale:.3g}"
                )
                return "wrench_beyond_capacity"
            self._last_error = f"distribution status {status.value}"
        if self._pinv is not None:  # fallback: A^+ F (singular A: keep the last tau_des)
            self._tau_des[:] = self._pinv @ wrench
        return "distribution_failure"

    def compute(self, state: ControlState, desired: Desired):
        t0 = time.perf_counter()
        robot, x, g = self.robot, self._extras, self.hybrid_gains
        x[:] = np.nan
        pose = state.pose
        wrench = desired.wrench
        if wrench is None:
            wrench = self._profile.sample(state.t, self._wrench)
        if self.feedforward == "model" and desired.wrench_ff is not None:
            wrench = wrench + desired.wrench_ff  # the platform's own inertia, felt by the cells
        x[X_WRENCH_D][: self.m] = wrench
        try:
            A = robot.wrench_matrix(pose)
        except RPPMError as exc:
            A, self._last_error = None, f"no wrench matrix at {pose}: {exc}"
        self._pinv = None  # A^+ of this cycle, once: fallback, projections, reference
        if A is not None:
            with contextlib.suppress(np.linalg.LinAlgError):
                self._pinv = A.T @ np.linalg.inv(A @ A.T)
        faults = set()
        fault = self._distribute(A, np.asarray(wrench, dtype=float), x)
        if fault is not None:
            faults.add(fault)
        if self.internal is not None and self._pinv is not None:
            t_int = self.internal
            self._tau_des += t_int - self._pinv @ (A @ t_int)
        if self._pinv is not None and self.method != "pinv":
            x[X["pinv_peak_nm"]] = np.max(
                np.abs(self._pinv @ wrench)
            )  # the pseudo-inverse's, for reference

        if self._cells_stale(state):
            faults.add("load_cell_dropout")
            self._last_error = "a load-cell channel has stopped changing (dropout)"
        else:
            f = self._tared(state)
            tau_sensed = sensed_joint_torques(robot, pose, f)
            x[self._cols["tau_sensed"]] = tau_sensed
            err = self._tau_des - tau_sensed
            if self.force_space == "internal" and self._pinv is not None:
                err -= self._pinv @ (A @ err)  # keep the null-space (internal) part
            err *= self.period  # Eq. 3.14: the integral of the torque error over time
            self.force_integral += err
            np.clip(self.force_integral, -self._flim, self._flim, out=self.force_integral)
            if self.planar:
                w = robot.wrists(pose) - (pose.x, pose.y)
                x[X_WRENCH_M][:2] = f.sum(axis=0)
                x[X["wrench_m_mz"]] = float(np.sum(w[:, 0] * f[:, 1] - w[:, 1] * f[:, 0]))
            else:
                x[X_WRENCH_M][:2] = f.sum(axis=0)
        pd = self.position_torque(state, desired)
        if not self._started:
            self._bumpless_start(pd, A)
        force_term = g.kf * self.force_integral
        if self.force_space == "internal":
            force_term = force_term + self._tau_des
        tau = pd + force_term
        x[self._cols["tau_des"]] = self._tau_des
        x[self._cols["tau_force"]] = force_term
        self._record_faults(faults, state.t)
        cmd = self.command(state, desired, tau)
        x[X["hybrid_us"]] = (time.perf_counter() - t0) * 1e6
        cmd.extras = x
        return cmd

    def _record_faults(self, faults: set[str], t: float) -> None:
        """Log this cycle's first fault; stop once one has lasted ``grace_cycles``."""
        x = self._extras
        x[X["fault"]] = 0.0
        for k, name in enumerate(FAULTS):
            if name in faults:
                self._fault_run[name] += 1
                x[X["fault"]] = x[X["fault"]] or k + 1
                if self._fault_run[name] >= self.policy.grace_cycles:
                    raise SafetyTripError(
                        name,
                        f"{self._fault_run[name]} consecutive cycles at t = {t:.4f} s: "
                        f"{self._last_error}",
                    )
            else:
                self._fault_run[name] = 0

    # -- the law in the fused cycle -----------------------------------------------------------
    # The same law as compute() in the cycle's symbols. The cycle function computes the
    # wrench matrix, its pseudo-inverse, the sensed torques, the load-cell dropout counter
    # and the min-max solver's warm facet check (the previous cycle's spanning joints come
    # in as one-hot vectors, the input ``facet``); where the check holds and nothing is
    # faulty (``hybrid_ok``) the cycle needs no Python. Otherwise fused_finish() runs the
    # solver (about one cycle in a hundred) and the law alone (the function ``law``), and
    # applies the fault policy.
    def cycle_layout(self, robot) -> CycleLayout:
        n, nc = len(robot.actuated), 2 * len(robot.branches)
        m = 2 if robot.mechanism == "5bar" else 3
        return CycleLayout(
            state=(("rate_d", n), ("force_integral", n), ("start", 1), ("tau_des", n),
                   ("cells_prev", nc), ("stale", nc)),
            desired=(("wrench", m),),
            params=(("cell_zero", nc),),
            inputs=(("facet", 2 * n + 1),),
        )  # fmt: skip

    def law_function(self, n: int, m: int) -> ca.Function:
        """:meth:`compute`'s law from the distribution's torques to the volts, symbolic
        (``tau_des``, the force integral's new value, the force term, ``tau``, volts)."""
        g = self.hybrid_gains
        sym = ca.SX.sym
        tau_dist, A_v, pinv_v = sym("tau_dist", n), sym("A", m * n), sym("pinv", n * m)
        e, edot, rate = sym("e", n), sym("edot", n), sym("rate", n)
        tau_sensed = sym("tau_sensed", n)
        fi, use_force, start = sym("force_integral", n), sym("use_force"), sym("start")
        tau_ff, internal_on = sym("tau_ff", n), sym("internal_on")
        A, pinv = ca.reshape(A_v, m, n), ca.reshape(pinv_v, n, m)
        tau_des = tau_dist
        if self.internal is not None:
            t_int = ca.DM(self.internal)
            tau_des = tau_des + internal_on * (t_int - pinv @ (A @ t_int))
        err = tau_des - tau_sensed
        if self.force_space == "internal":
            err = err - pinv @ (A @ err)
        flim = float(self._flim)
        fi_new = ca.if_else(use_force, _clip(fi + err * float(self.period), flim), fi)
        pd = g.kp * e + g.kv * edot + 0.0 * fi  # the PD of PIDController with Ki = 0
        if g.kf > 0.0:
            st = -pd
            if self.force_space == "internal":
                st = st - pinv @ (A @ st)
            fi_new = ca.if_else(start, _clip(st / g.kf, flim), fi_new)
        force_term = g.kf * fi_new
        if self.force_space == "internal":
            force_term = force_term + tau_des
        tau = pd + force_term
        if self.feedforward == "model":  # added last, as PIDController.command does
            tau = tau + tau_ff
        volts = self.law.voltage_symbolic(rate, tau)
        return ca.Function(
            f"rppm_law_{self.name}",
            [tau_dist, A_v, pinv_v, e, edot, rate, tau_sensed, fi, use_force, start, tau_ff,
             internal_on],
            [tau_des, fi_new, force_term, tau, volts],
            ["tau_dist", "A", "pinv", "e", "edot", "rate", "tau_sensed", "force_integral",
             "use_force", "start", "tau_ff", "internal_on"],
            ["tau_des", "force_integral_new", "tau_force", "tau", "volts"],
        )  # fmt: skip

    def _warm_check(self, A, wrench, e_i, e_j):
        """The min-max solver's warm facet check in symbols (zeros, not ok, for the QP)."""
        if self.method != "minmax":
            return ca.SX.zeros(A.shape[1]), ca.SX(0), ca.SX(0)
        lim = self.torque_limits
        return warm_facet_check(A, wrench, e_i, e_j, lim.lo.tolist(), lim.hi.tolist())

    def symbolic_law(self, c: CycleSymbols) -> SymbolicLaw:
        robot = c.robot
        n, m = len(robot.actuated), self.m
        nb = len(robot.branches)
        nc = 2 * nb
        planar = self.planar
        cols = list(robot.actuated_columns)
        S, D, P = c.state, c.desired, c.params
        edot, rate, rate_d = self.rate_symbols(c)
        e, p, f, cells = c.e, c.p, c.wrist_forces, c.cells
        wrench = D["wrench"]
        facet = c.inputs["facet"]
        e_i, e_j, has_pair = facet[:n], facet[n : 2 * n], facet[2 * n]
        F = robot.functions
        pose = ca.vertcat(p[0], p[1], p[2] if planar else 0.0)
        A, rel, _ = F.wrench_matrix.function(pose)
        pinv = A.T @ ca.inv(A @ A.T)
        state = {"rate_d": rate_d}

        # a load-cell channel that stopped changing (_cells_stale_at)
        policy = self.policy
        if policy.stale_cycles is None:
            stale = ca.SX(0)
            state["cells_prev"], state["stale"] = S["cells_prev"], S["stale"]
        else:
            moved = ca.fabs(cells - S["cells_prev"]) > policy.stale_tol_n
            stale_new = (S["stale"] + 1) * (1 - moved)
            stale = ca.mmax(stale_new >= policy.stale_cycles)
            state["cells_prev"], state["stale"] = cells, stale_new

        # sensed torques from the tared cells (_tared, sensed_joint_torques)
        zero_rows = ca.reshape(P["cell_zero"], 2, nb).T
        if planar:
            cph, sph = ca.cos(pose[2]), ca.sin(pose[2])
            f_t = f - zero_rows @ ca.blockcat([[cph, sph], [-sph, cph]])
        else:
            f_t = f - zero_rows
        M, _ = F.torque_map.function(pose)
        tau_sensed = (M @ ca.reshape(f_t.T, nc, 1))[cols]
        fsum = ca.sum1(f_t).T
        if planar:
            w = F.points.function(pose)[1] - ca.repmat(pose[:2].T, nb, 1)
            wrench_m = ca.vertcat(fsum, ca.sum1(w[:, 0] * f_t[:, 1] - w[:, 1] * f_t[:, 0]))
        else:
            wrench_m = fsum

        w_zero = 1
        for k in range(m):
            w_zero = w_zero * (wrench[k] == 0)
        A_ok = c.reach_ok * (ca.mmin(ca.fabs(rel[cols])) >= robot.singular_tol)
        pinv_ok = A_ok * ca.mmin(ca.fabs(pinv) < ca.inf)
        if self.method == "pinv" and type(self.solver) is PinvSolver:
            tau_dist = pinv @ wrench  # PinvSolver's answer where it is OPTIMAL
            ratio = self.torque_limits.ratio_symbolic(tau_dist)
            hit, ratio_out = ratio <= 1.0 + 1e-9, ratio
        else:
            tau_facet, s_facet, ok_facet = self._warm_check(A, wrench, e_i, e_j)
            tau_dist = ca.if_else(w_zero, ca.SX.zeros(n), tau_facet)
            hit = ca.fmax(w_zero, has_pair * ok_facet)
            ratio_out = ca.if_else(w_zero, 0.0, s_facet)

        law = self.law_function(n, m)
        law_out = dict(zip(law.name_out(), law(
            tau_dist, ca.reshape(A, m * n, 1), ca.reshape(pinv, n * m, 1), e, edot, rate,
            tau_sensed, S["force_integral"], 1 - stale, S["start"], c.tau_ff, 1,
        ), strict=True))  # fmt: skip
        state.update(
            force_integral=law_out["force_integral_new"], start=ca.SX(0),
            tau_des=law_out["tau_des"],
        )  # fmt: skip
        pinv_peak = ca.mmax(ca.fabs(pinv @ wrench))

        # the logged extras of a warm hit (compute's), NaN where unset
        nan = ca.SX(np.nan)
        x = [nan] * len(self.log_fields)
        x[X["dist_status"]], x[X["dist_ratio"]] = ca.SX(_OPTIMAL), ratio_out
        x[X["dist_scale"]], x[X["fault"]] = ca.SX(1.0), ca.SX(0.0)
        if self.method != "pinv":
            x[X["pinv_peak_nm"]] = ca.if_else(pinv_ok, pinv_peak, nan)
        for k in range(m):
            x[X_WRENCH_D.start + k] = wrench[k]
            x[X_WRENCH_M.start + k] = ca.if_else(stale, nan, wrench_m[k])
        for name, value in (("tau_des", law_out["tau_des"]), ("tau_force", law_out["tau_force"]),
                            ("tau_sensed", tau_sensed)):  # fmt: skip
            for j, col in enumerate(self._cols[name].tolist()):
                x[col] = value[j] if name != "tau_sensed" else ca.if_else(stale, nan, value[j])
        outputs = {
            "A": ca.reshape(A, m * n, 1), "relative_arms": rel, "pinv": ca.reshape(pinv, n * m, 1),
            "tau_sensed": tau_sensed, "e": e, "edot": edot, "rate": rate, "A_ok": A_ok,
            "pinv_ok": pinv_ok, "stale": stale, "w_nonzero": 1 - w_zero,
            "dist_hit": pinv_ok * hit, "extras": ca.vertcat(*x), "tau": law_out["tau"],
            "volts": law_out["volts"],
        }  # fmt: skip
        return SymbolicLaw(
            outputs=outputs, state=state, ok=pinv_ok * hit * (1 - stale), functions={"law": law}
        )

    def fused_key(self) -> tuple:
        return (
            type(self).__qualname__, self.name, self.feedforward, repr(self.law),
            float(self._alpha), repr(self.hybrid_gains), self.period, self.method,
            self.force_space,
            None if self.internal is None else tuple(self.internal.tolist()),
            tuple(self.torque_limits.lo.tolist()), tuple(self.torque_limits.hi.tolist()),
            self.policy.stale_cycles, self.policy.stale_tol_n, type(self.solver).__qualname__,
        )  # fmt: skip

    def fused_start(self, io: FusedIO) -> None:
        st = io.state
        io.params.cell_zero[:] = self.cell_zero.ravel()
        st.rate_d[:] = self._rate_d
        st.force_integral[:] = self.force_integral
        st.start[0] = 0.0 if self._started else 1.0
        st.tau_des[:] = self._tau_des
        st.cells_prev[:] = self._cells_prev
        st.stale[:] = self._stale
        self._io = io
        self._law_fn = io.functions["law"]
        self._law_out = NamedArrays(self._law_fn.outputs)
        self._solver_facet = (
            isinstance(self.solver, DistributionSolver)
            and self.solver.backend == "zonotope"
            and self.method == "minmax"
        )
        self._pair_seen = ()
        self._set_pair()
        self._faults_live = False

    def fused_desired(self, t: float, wrench_ff, out: NamedArrays) -> None:
        wrench = self._profile.sample(t, self._wrench)
        if wrench_ff is not None:
            wrench = wrench + wrench_ff  # the platform's own inertia, felt by the cells
        out.wrench[:] = wrench

    def fused_finish(self, io: FusedIO, t: float, t_law: float) -> tuple:
        """A warm hit needs no more than its extras; otherwise the solver, the law alone
        and the fault policy, as :meth:`compute`."""
        o = io.outputs
        if o.hybrid_ok[0] == 1.0 and not self._faults_live:
            self._pinv = None
            self._started = True
            if self._solver_facet and o.w_nonzero[0] != 0.0:
                self.solver.warm_hits += 1
            x = o.extras  # logged as it is, with this cycle's timings
            x[X["dist_solve_us"]] = x[X["hybrid_us"]] = (time.perf_counter() - t_law) * 1e6
            return o.tau, o.volts, x
        x = self._extras  # logged once the cycle has its command, as compute() does
        x[:] = o.extras
        faults: set[str] = set()
        out = o
        if o.dist_hit[0] == 1.0:
            self._pinv = None
            x[X["dist_solve_us"]] = (time.perf_counter() - t_law) * 1e6
            if self._solver_facet and o.w_nonzero[0] != 0.0:
                self.solver.warm_hits += 1
        else:
            out = self._fused_miss(io, x, faults)
        if o.stale[0] != 0.0:
            faults.add("load_cell_dropout")
            self._last_error = "a load-cell channel has stopped changing (dropout)"
        self._started = True
        self._record_faults(faults, t)
        self._faults_live = any(self._fault_run.values())
        x[X["hybrid_us"]] = (time.perf_counter() - t_law) * 1e6
        if not np.isfinite(out.volts).all():
            raise SafetyTripError("nonfinite_command", f"controller voltages {out.volts}")
        return out.tau, out.volts, x

    def _fused_miss(self, io: FusedIO, x: np.ndarray, faults: set) -> NamedArrays:
        """A cycle the warm check does not answer: the solver, then the law alone."""
        robot, o, st = self.robot, io.outputs, io.state
        n, m = len(robot.actuated), self.m
        A_ok, pinv_ok = o.A_ok[0] == 1.0, o.pinv_ok[0] == 1.0
        for name in ("dist_solve_us", "dist_status", "dist_ratio", "dist_scale"):
            x[X[name]] = np.nan  # the solver's figures, where it gives them
        if not A_ok:  # the reason, as compute() gives it
            try:
                robot.explain_wrench_matrix(o.pose, o.cos_t2, o.relative_arms)
            except RPPMError as exc:
                self._last_error = f"no wrench matrix at {tuple(o.pose)}: {exc}"
        self._pinv = o.pinv.reshape(n, m, order="F").copy() if pinv_ok else None
        A = o.A.reshape(m, n, order="F").copy() if A_ok else None
        self._tau_des[:] = st.tau_des  # what a failed distribution holds
        fault = self._distribute(A, io.desired.wrench.copy(), x)
        if fault is not None:
            faults.add(fault)
        self._set_pair()
        li = self._law_fn.inputs
        li["tau_dist"][:] = self._tau_des
        for name in ("A", "pinv", "e", "edot", "rate", "tau_sensed"):
            li[name][:] = getattr(o, name)
        li["force_integral"][:] = st.force_integral
        li["use_force"][0] = 1.0 - o.stale[0]
        li["start"][0] = st.start[0]
        li["tau_ff"][:] = io.desired.tau_ff
        li["internal_on"][0] = 1.0 if pinv_ok else 0.0
        self._law_fn()
        out = self._law_out
        x[self._cols["tau_des"]] = out.tau_des
        x[self._cols["tau_force"]] = out.tau_force
        # the state the next cycle carries is the law's, not the warm check's
        io.state_new.force_integral[:] = out.force_integral_new
        io.state_new.tau_des[:] = out.tau_des
        return out

    def _set_pair(self) -> None:
        """The solver's warm facet (its spanning joints) as the cycle function's input."""
        pair = self.solver.warm_span if self._solver_facet else None
        if pair == self._pair_seen:
            return
        n = len(self.robot.actuated)
        facet = self._io.inputs.facet
        facet[:] = 0.0
        if pair is not None:
            facet[pair[0]] = 1.0
            if len(pair) > 1:
                facet[n + pair[1]] = 1.0
            facet[2 * n] = 1.0
        self._pair_seen = pair

    def fused_end(self, io: FusedIO) -> None:
        st = io.state
        self._rate_d[:] = st.rate_d
        self.force_integral[:] = st.force_integral
        self._tau_des[:] = st.tau_des
        self._cells_prev[:] = st.cells_prev
        self._stale[:] = st.stale

    # -- after the run -------------------------------------------------------------------
    def run_summary(self, log) -> dict:
        """Distribution and force figures of the run (see the keys)."""
        if log.rows == 0 or "dist_solve_us" not in log.columns:
            return {}

        def col(name):
            return log.column(name)

        def per_joint(kind):
            return np.column_stack([col(f"{kind}_{j}") for j in self.robot.actuated])

        solve = col("dist_solve_us")
        solve = solve[np.isfinite(solve)]
        status = col("dist_status")
        tau_des = per_joint("tau_des")
        sensed = per_joint("tau_sensed")
        tau = log.block("tau")
        fault = col("fault")
        peak_des = nanmax(np.abs(tau_des))
        peak_pinv = nanmax(col("pinv_peak_nm"))
        wd = np.column_stack([col(f"wrench_d_{a}") for a in ("fx", "fy", "mz")])[:, : self.m]
        wm = np.column_stack([col(f"wrench_m_{a}") for a in ("fx", "fy", "mz")])[:, : self.m]
        out = {
            "distribution_method": self.method,
            "distribution_backend": getattr(self.solver, "backend", None),
            "force_gain_kf": self.hybrid_gains.kf,
            "dist_solve_us": percentiles(solve),
            "dist_solves": int(solve.size),
            "dist_status_counts": {
                s.value: int(np.sum(status == code)) for s, code in STATUS_CODES.items()
            },
            "fault_cycles": {name: int(np.sum(fault == k + 1)) for k, name in enumerate(FAULTS)},
            "peak_tau_des_nm": peak_des,
            "peak_tau_pinv_nm": peak_pinv if self.method != "pinv" else peak_des,
            "max_tau_des_step_nm": nanmax(np.abs(np.diff(tau_des, axis=0))),
            "max_tau_step_nm": nanmax(np.abs(np.diff(tau, axis=0))),
            "max_sensed_torque_nm": nanmax(np.abs(sensed)),
            "mean_measured_wrench": np.nanmean(wm, axis=0).tolist() if wm.size else [],
            # from the second cycle: a load applied at t = 0 reaches the cells one step later
            "max_wrench_error": nanmax(np.abs(wm - wd)[1:], axis=0),
        }
        if self.method != "pinv" and peak_pinv > 0:
            out["peak_tau_des_to_pinv_ratio"] = peak_des / peak_pinv
        warm = getattr(self.solver, "warm_hits", None)
        if warm is not None:
            out["dist_warm_hits"] = int(warm)
            out["dist_cold_solves"] = int(self.solver.cold_solves)
        return out
