"""Hybrid position/force control with the optimal torque distribution in the loop.

The thesis's hybrid law (Chapter 3), per actuated joint, with no position integrator (so
that two integrators do not fight):

    tau = Kp e + Kv edot + K_F * sum_k (tau_des - tau_sensed)_k,
    V   = N K_emf qdot_ff + R_A / (N K_T) tau        (:class:`~rppm_opt.models.drives.MotorLaw`).

The PD part and the motor law are the PID controller's (:class:`PIDController` with
``Ki = 0``); only the force term is new here.

The force integral is a per-cycle sum (no ``dt``), so ``K_F`` is dimensionless (as a
continuous integral gain it is ``K_F / period``, 875 1/s at 1 ms). This is the reading under
which the thesis's "K_F = 0.875 works, above ~1 it is unstable" fits a discrete loop: if the
sensed torque lags the command by one cycle, ``I_k = I_{k-1} + d - K_F I_{k-2}`` has the
characteristic polynomial ``z^2 - z + K_F``, whose roots leave the unit circle at
``K_F = 1``; with no lag (``z = 1 - K_F``) the bound is 2. The simulated cells see the torque
within the same period, so the simulator tolerates more than the lab machine did (no
divergence up to ``K_F = 2.5`` on the 6-bar, only growing noise). The integral is clamped,
``|K_F I| <= force_limit_nm``.

Sensed torques. The load cells give the force each branch exerts on the platform at its
wrist, ``F_j`` on global axes (``ControlState.wrist_forces``). In static equilibrium the
platform pushes back on the branch with ``-F_j``, so the torque the branch's joints must
hold is ``tau_s = (w_j - b_j) x F_j`` at the shoulder and ``tau_e = (w_j - e_j) x F_j`` at the
elbow (:meth:`rppm_opt.RPPM.joint_torques`), at the FDS pose. A positive torque is
counter-clockwise, the convention of the wrench matrix, so ``A tau_sensed`` is the wrench the
branches apply to the platform (for fully actuated branches exactly the cells' resultant).
``tests/runtime/test_hybrid.py`` checks both against the plant's motor torques at rest.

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

import numpy as np

from rppm_opt.errors import RPPMError, SafetyTripError
from rppm_opt.models.drives import DCMotor
from rppm_opt.problems import DistributionSolver
from rppm_opt.problems.distribution import REGULARISATION, Distribution, Status
from rppm_opt.problems.limits import torque_limits
from rppm_opt.runtime.control.base import ControlState, Desired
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

#: Joint slots of the per-joint log columns (absent or passive joints log NaN).
ALL_JOINTS = ("s1", "e1", "s2", "e2", "s3", "e3")

#: Per-cycle status codes logged in ``dist_status``.
STATUS_CODES = {s: k for k, s in enumerate(Status)}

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


@dataclass(frozen=True)
class HybridGains:
    """Hybrid gains at the output shaft; the thesis's values by default.

    Attributes:
        kp: N m/rad.
        kv: N m s/rad.
        kf: force-integral gain per cycle (dimensionless; thesis 0.875, unstable above ~1).
        force_limit_nm: clamp of the force term, ``|K_F I| <= force_limit_nm`` per joint.
            The thesis states none; 4.2 N m (its Chapter 5 torque limit) is an assumption.
            With zero desired force the integral runs into it, and the thesis experiment's
            joint and pose errors follow it (:func:`rppm_opt.studies.lab.calibrate.clamp_sweep`).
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
            raise ValueError(f"method must be 'minmax', 'qp' or 'pinv', not {method!r}")
        self.hybrid_gains = gains or HybridGains()
        g = self.hybrid_gains
        if not g.kf >= 0.0:
            raise ValueError(f"the force gain must be non-negative, got {g.kf}")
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
            raise ValueError(f"force_space must be 'joint' or 'internal', not {force_space!r}")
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
            raise ValueError(
                f"the wrench profile has {self._profile.wrench_size} components; the "
                f"{robot.mechanism} needs {self.m}"
            )
        if self.internal is not None and self.internal.shape != (n,):
            raise ValueError(f"internal torques need shape ({n},), got {self.internal.shape}")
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
