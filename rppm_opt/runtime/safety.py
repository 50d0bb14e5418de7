"""Safety checks run every control cycle, and the joint travel limits of the RPPM.

Every check raises :class:`rppm_opt.errors.SafetyTripError` with a named reason; the loop
then takes the machine's stop path at once (thesis section 3: any failure shuts down and
names the cause). Checks, in cycle order:

- safety inputs: E-stop, watchdog, amplifier fault, latched limit switch;
- readings: non-finite joint angles or load-cell values, saturated load-cell channels;
- joint travel: every joint (actuated, passive and wrists, the latter from IDS at the FDS
  pose) inside its allowed arc;
- loop timing: a burst of consecutive cycles over the period.

Travel: :class:`rppm_opt.models.JointLimits` (reference.md section 6), the same blocked
intervals the pose sweeps use.
"""

from __future__ import annotations

import numpy as np

from rppm_opt.errors import SafetyTripError
from rppm_opt.models.limits import JointLimits
from rppm_opt.runtime.calibration import LoadCellCalibration

__all__ = ["SafetyMonitor"]


class SafetyMonitor:
    """The per-cycle checks; each raises SafetyTripError(reason, detail) when it trips.

    Args:
        limits: joint travel.
        period: control period, s.
        overrun_burst: trip after this many consecutive cycles whose compute time exceeds
            the period (None: count overruns, never trip).
        load_cells: calibration, for the saturation check.
    """

    def __init__(
        self,
        limits: JointLimits,
        period: float,
        overrun_burst: int | None = 20,
        load_cells: LoadCellCalibration | None = None,
    ) -> None:
        self.limits = limits
        self.period = period
        self.overrun_burst = overrun_burst
        self.load_cells = load_cells or LoadCellCalibration()
        self.overruns = 0
        self._consecutive = 0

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
