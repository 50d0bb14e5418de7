"""Safety checks run every control cycle, and the joint travel limits of the RPPM.

Every check raises :class:`rppm_opt.errors.SafetyTripError` with a named reason; the loop
then takes the machine's stop path at once (thesis section 3: any failure shuts down and
names the cause). Checks, in cycle order:

- safety inputs: E-stop, watchdog, amplifier fault, latched limit switch;
- readings: non-finite joint angles or load-cell values, saturated load-cell channels;
- joint travel: every joint (actuated, passive and wrists, the latter from IDS at the FDS
  pose) inside its allowed arc;
- loop timing: a burst of consecutive cycles over the period.

Travel (reference.md section 6): the shoulder's IR home sensor blocks ~0.62 rad of link-1
travel, here centred on the direction pointing out of the base triangle; the elbow loses
~0.62 rad centred on the folded posture (link 2 back over link 1); the wrist keeps 245 deg
(loses ~2 rad to the load-cell cable) centred where link 2 would swing under the platform.
These are the intervals of :class:`rppm_opt.studies.JointLimits` (a test checks that).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rppm_opt.errors import SafetyTripError
from rppm_opt.runtime.calibration import LoadCellCalibration

__all__ = ["JointLimits", "SafetyMonitor", "wrap_angle"]


def wrap_angle(a):
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class JointLimits:
    """Allowed arc of each joint: |wrap(q - centre)| <= half_width.

    Attributes:
        arcs: joint name -> (centre, half_width), rad.
    """

    arcs: dict[str, tuple[float, float]]

    @classmethod
    def rppm(
        cls,
        robot,
        shoulder_blocked: float = 0.62,
        elbow_blocked: float = 0.62,
        wrist_blocked: float = 2 * np.pi - np.deg2rad(245.0),
    ) -> JointLimits:
        """The lab machine's travel for the joints of ``robot``'s present branches."""
        g = robot.geometry
        centroid = g.bases.mean(axis=0)
        arcs: dict[str, tuple[float, float]] = {}
        for j in robot.branches:
            out = g.bases[j - 1] - centroid
            blocked_s = float(np.arctan2(out[1], out[0]))
            arcs[f"s{j}"] = (float(wrap_angle(blocked_s + np.pi)), np.pi - shoulder_blocked / 2)
            arcs[f"e{j}"] = (0.0, np.pi - elbow_blocked / 2)
            if robot.mechanism != "5bar":
                o = g.wrist_offsets[j - 1]
                blocked_w = -float(np.arctan2(o[1], o[0]))
                arcs[f"w{j}"] = (float(wrap_angle(blocked_w + np.pi)), np.pi - wrist_blocked / 2)
        return cls(arcs)

    def narrowed(self, joint: str, centre: float, half_width: float) -> JointLimits:
        """A copy with ``joint``'s arc replaced."""
        arcs = dict(self.arcs)
        arcs[joint] = (centre, half_width)
        return JointLimits(arcs)

    def margin(self, joint: str, q: float) -> float:
        """Distance (rad) from ``q`` to the nearer end of the arc; negative outside."""
        c, h = self.arcs[joint]
        return h - abs(float(wrap_angle(q - c)))

    def first_violation(self, q: dict[str, float], extra: float = 0.0) -> str | None:
        """The first joint of ``q`` more than ``extra`` outside its arc, with its value."""
        for name, (c, h) in self.arcs.items():
            v = q.get(name)
            if v is not None and abs(float(wrap_angle(v - c))) > h + extra:
                return f"{name} = {v:.4f} rad outside [{c - h:.4f}, {c + h:.4f}]"
        return None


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
