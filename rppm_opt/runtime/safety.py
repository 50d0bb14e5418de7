"""Safety checks run every control cycle, and the joint travel limits of the RPPM.

Every check raises :class:`rppm_opt.errors.SafetyTripError` with a named reason; the loop
then takes the machine's stop path at once (thesis section 3: any failure shuts down and
names the cause). Checks, in cycle order:

- safety inputs: E-stop, watchdog, amplifier fault, latched limit switch;
- readings: non-finite joint angles or load-cell values, saturated load-cell channels;
- plausibility: no joint reading may change by more than its motor can turn in one period
  (``max_joint_rate``, default twice the no-load output speed: a jumping encoder or a
  corrupt count, not motion); with redundant sensing the sensed joints must agree with the
  pose the FDS fits to them: the residual of the fit may not exceed ``max_disagreement``
  (default 0.06 rad, twice the per-joint error budget of homing + encoder + backlash,
  docs/reference.md section 6), nor change faster than ``max_disagreement_rate`` (default
  5 rad/s). Motion of the platform cannot change that residual, only inconsistent sensors
  can: honest ones change it through quantisation and backlash crossings, at most at a
  motor's no-load speed (3.75 rad/s at the output for the regular motor), while a jumped
  encoder shows in a single period. The residual is the part of a sensor fault that the
  redundancy sees (its projection off the range of the Jacobian), so a small jump on a
  joint that the redundancy barely observes passes this check and is left to the rate
  bound;
- joint travel: every joint (actuated, passive and wrists, the latter from IDS at the FDS
  pose) inside its allowed arc;
- following error: no actuated joint further than ``max_following_error`` from its
  reference (default 0.3 rad, ten times the largest error the thesis reports), the
  drive-side guard against a machine that no longer follows;
- loop timing: a burst of consecutive cycles over the period.

Travel: :class:`rppm_opt.models.JointLimits` (docs/reference.md section 6), the same blocked
intervals the pose sweeps use.
"""

from __future__ import annotations

import numpy as np

from rppm_opt.errors import InvalidSettingError, SafetyTripError
from rppm_opt.models.joint_limits import JointLimits
from rppm_opt.runtime.machines.scaling import LoadCellCalibration

__all__ = ["SafetyMonitor"]


class SafetyMonitor:
    """The per-cycle checks; each raises SafetyTripError(reason, detail) when it trips.

    Args:
        limits: joint travel.
        period: control period, s.
        overrun_burst: trip after this many consecutive cycles whose compute time exceeds
            the period (None: count overruns, never trip).
        load_cells: calibration, for the saturation check.
        max_joint_rate: fastest plausible joint rate, rad/s (None: no rate check).
        max_disagreement: largest residual, rad, of the sensed joints at the FDS pose
            (checked where sensing is redundant; None: no check).
        max_disagreement_rate: fastest change of that residual, rad/s (None: no check).
        max_following_error: largest |q_d - q|, rad, of any actuated joint (None: no check).
        joints: actuated joint names, for the messages.
    """

    def __init__(
        self,
        limits: JointLimits,
        period: float,
        overrun_burst: int | None = 20,
        load_cells: LoadCellCalibration | None = None,
        *,
        max_joint_rate: float | None = None,
        max_disagreement: float | None = 0.06,
        max_disagreement_rate: float | None = 5.0,
        max_following_error: float | None = 0.3,
        joints: tuple[str, ...] = (),
    ) -> None:
        for name, value in (
            ("max_joint_rate", max_joint_rate),
            ("max_disagreement", max_disagreement),
            ("max_disagreement_rate", max_disagreement_rate),
            ("max_following_error", max_following_error),
        ):
            if value is not None and not (np.isfinite(value) and value > 0):
                raise InvalidSettingError(
                    f"{name} must be a positive number or None, not {value!r}"
                )
        self.limits = limits
        self.period = period
        self.overrun_burst = overrun_burst
        self.load_cells = load_cells or LoadCellCalibration()
        self.max_step = None if max_joint_rate is None else max_joint_rate * period
        self.max_disagreement = max_disagreement
        self.max_residual_step = (
            None if max_disagreement_rate is None else max_disagreement_rate * period
        )
        self._residual_last: np.ndarray | None = None
        self.max_following_error = max_following_error
        self.joints = tuple(joints)
        self.overruns = 0
        self._consecutive = 0
        self._q_last: np.ndarray | None = None

    def resume_rate_check(self, q_last: np.ndarray) -> None:
        """Continue the rate check from ``q_last``, the previous reading's joints, kept by a
        cycle with its own memory (the fused cycle)."""
        self._q_last = np.array(q_last, dtype=float)

    def resume_consistency_check(self, residual_last: np.ndarray | None) -> None:
        """Continue the consistency check from the previous cycle's residual (None: the
        first cycle, no residual yet), kept by the fused cycle."""
        self._residual_last = None if residual_last is None else np.array(residual_last)

    @property
    def overrunning(self) -> bool:
        """True while a run of overrunning cycles is being counted (see :meth:`check_timing`)."""
        return self._consecutive > 0

    def _joint(self, k: int) -> str:
        return self.joints[k] if k < len(self.joints) else f"joint {k}"

    def check_reading(self, reading) -> None:
        fault = reading.safety.first_fault()
        if fault is not None:
            raise SafetyTripError(fault, f"{fault} input asserted at t = {reading.t:.4f} s")
        if not np.all(np.isfinite(reading.q)):
            bad = np.flatnonzero(~np.isfinite(reading.q)).tolist()
            raise SafetyTripError("nonfinite_reading", f"joint reading(s) {bad} not finite")
        if not np.all(np.isfinite(reading.cell_volts)):
            bad = np.flatnonzero(~np.isfinite(reading.cell_volts)).tolist()
            raise SafetyTripError("nonfinite_reading", f"load-cell channel(s) {bad} not finite")
        sat = self.load_cells.saturated(reading.cell_volts)
        if sat.any():
            bad = np.flatnonzero(sat).tolist()
            raise SafetyTripError(
                "saturated_reading",
                f"load-cell channel(s) {bad} at the conditioner limit "
                f"+-{self.load_cells.conditioner_limit_v} V",
            )
        self._check_rate(reading)

    def _check_rate(self, reading) -> None:
        q = reading.q
        if self._q_last is None or self.max_step is None:
            self._q_last = q.copy()
            return
        step = np.abs(np.remainder(q - self._q_last + np.pi, 2.0 * np.pi) - np.pi)
        k = int(np.argmax(step))
        if step[k] > self.max_step:
            raise SafetyTripError(
                "implausible_reading",
                f"{self._joint(k)} reading jumped {step[k]:.4g} rad in one "
                f"{self.period * 1e3:g} ms period at t = {reading.t:.4f} s (at most "
                f"{self.max_step:.3g} rad: {self.max_step / self.period:.3g} rad/s)",
            )
        self._q_last[:] = q

    def check_consistency(self, residual: np.ndarray, t: float) -> None:
        """Redundant sensing: the sensed joints' residual at the fitted pose (rad)."""
        r = np.abs(residual)
        k = int(np.argmax(r))
        if self.max_disagreement is not None and r[k] > self.max_disagreement:
            raise SafetyTripError(
                "sensor_disagreement",
                f"{self._joint(k)} disagrees by {r[k]:.4g} rad with the pose the other "
                f"sensors give at t = {t:.4f} s (at most {self.max_disagreement:g} rad)",
            )
        last = self._residual_last
        if last is None:
            self._residual_last = residual.copy()
            return
        if self.max_residual_step is not None:
            step = np.abs(residual - last)
            k = int(np.argmax(step))
            if step[k] > self.max_residual_step:
                raise SafetyTripError(
                    "sensor_disagreement",
                    f"{self._joint(k)} disagrees by {step[k]:.4g} rad more with the pose the "
                    f"other sensors give than one period before, at t = {t:.4f} s (at most "
                    f"{self.max_residual_step:.3g} rad per period)",
                )
        last[:] = residual

    def check_following(self, error: np.ndarray, t: float) -> None:
        """Actuated joints' reference minus reading (rad)."""
        if self.max_following_error is None:
            return
        e = np.abs(error)
        k = int(np.argmax(e))
        if e[k] > self.max_following_error:
            raise SafetyTripError(
                "following_error",
                f"{self._joint(k)} is {e[k]:.4g} rad from its reference at t = {t:.4f} s "
                f"(at most {self.max_following_error:g} rad)",
            )

    def check_joints(self, q_all: dict[str, float]) -> None:
        bad = self.limits.first_violation(q_all)
        if bad is not None:
            raise SafetyTripError("joint_limit", bad)

    def check_timing(self, compute_s: float, cycle: int) -> bool:
        """Record one cycle's compute time; True if it overran the period."""
        over = compute_s > self.period
        if over:
            self.overruns += 1
            self._consecutive += 1
            if self.overrun_burst is not None and self._consecutive >= self.overrun_burst:
                raise SafetyTripError(
                    "overrun",
                    f"{self._consecutive} consecutive cycles over the {self.period * 1e3:g} ms "
                    f"period (cycle {cycle}, last {compute_s * 1e3:.3f} ms)",
                )
        else:
            self._consecutive = 0
        return over
