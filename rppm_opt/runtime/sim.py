"""The simulated machine: motor boards, load-cell A/D and safety I/O on the MuJoCo plant.

The simulated parts implement the same abstract interfaces as the lab's boards
(:mod:`rppm_opt.runtime.hardware`), so the loop cannot tell them apart, and the sensors
err the way the real ones do (:class:`SensorParams`):

- encoders: quantised to 274,432 counts per output revolution; the homing offset is off by a
  seeded uniform error within +-1.25e-2 rad (the IR sensor's mounting error); optional gear
  backlash as a play operator of width ``backlash_rad`` between the output and the
  motor-side encoder (off by default: the plant has no separate motor inertia, so the play
  is a measurement effect only, and at 0.5 deg it makes 5-8 N wrist-force spikes at every
  reversal of the 6-bar trajectory);
- load cells: per-channel gain error, offset and Gaussian noise, the conditioner's +-8 V
  saturation and the 16-bit A/D's quantisation;
- an optional external wrench on the platform, constant or a function of time;
- injected faults at set times (:class:`Faults`): E-stop, amplifier fault, watchdog, limit
  switch, a corrupt (NaN) joint reading, a saturated or dropped-out load-cell channel.

Everything random is drawn from one ``numpy.random.Generator`` seeded at construction, so
a run is deterministic under its seed. Time advances only in :meth:`SimulatedMachine.advance`
(free-running: much faster than real time).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rppm_opt.models.limits import JointLimits
from rppm_opt.runtime.calibration import EncoderCalibration, LoadCellCalibration
from rppm_opt.runtime.hardware import (
    AxisMap,
    Calibrations,
    LoadCellADC,
    Machine,
    MotorBoard,
    SafetyInputs,
    SafetyIO,
)
from rppm_opt.runtime.plant import Plant, PlantParams

__all__ = ["Faults", "SensorParams", "SimulatedMachine"]


@dataclass(frozen=True)
class SensorParams:
    """Error model of the simulated sensors.

    Attributes:
        homing_error_rad: bound of the uniform homing-offset error per joint.
        backlash_rad: gearhead play seen by the encoders (<= 1 deg on the 134:1 heads).
        cell_noise_n: standard deviation of each load-cell channel's noise, N.
        cell_offset_n: bound of the uniform zero offset per channel, N.
        cell_gain_error: bound of the uniform relative gain error per channel.
        power_up_counts: bound of the arbitrary encoder count at power-up.
    """

    homing_error_rad: float = 1.25e-2
    backlash_rad: float = 0.0
    cell_noise_n: float = 0.05
    cell_offset_n: float = 0.2
    cell_gain_error: float = 0.01
    power_up_counts: int = 100_000

    @classmethod
    def ideal(cls) -> SensorParams:
        """No errors beyond quantisation."""
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0)

    def cell_error_bound(self, force_n: float, sigmas: float = 5.0) -> float:
        """Bound on one channel's error at true force ``force_n`` (quantisation included)."""
        q = LoadCellCalibration().newtons_per_count
        return (
            self.cell_offset_n
            + self.cell_gain_error * abs(force_n)
            + sigmas * self.cell_noise_n
            + q
        )


@dataclass(frozen=True)
class Faults:
    """Faults injected at set machine times (s); None = never.

    Attributes:
        estop_at: E-stop pressed.
        amplifier_fault_at: an amplifier reports a fault (and disables itself).
        watchdog_at: the board watchdog fires.
        limit_switch_at: a limit switch latches.
        nan_joint_at: the driver returns a corrupt (NaN) count for ``nan_joint``.
        nan_joint: index (in actuated order) of the corrupt joint.
        cell_saturate_at: load-cell channel ``cell_channel`` driven to the rail.
        cell_dropout_at: load-cell channel ``cell_channel`` reads 0 V (cable off).
        cell_channel: the faulty load-cell channel.
        encoder_jump_at: from this time on, the encoder of ``encoder_jump_joint`` reads
            ``encoder_jump_rad`` more than the truth (a slipped coupling, a miscounted burst).
        encoder_jump_joint: index (in actuated order) of the jumping encoder.
        encoder_jump_rad: size of the jump, rad at the output shaft.
    """

    estop_at: float | None = None
    amplifier_fault_at: float | None = None
    watchdog_at: float | None = None
    limit_switch_at: float | None = None
    nan_joint_at: float | None = None
    nan_joint: int = 0
    cell_saturate_at: float | None = None
    cell_dropout_at: float | None = None
    cell_channel: int = 0
    encoder_jump_at: float | None = None
    encoder_jump_joint: int = 0
    encoder_jump_rad: float = 0.2


def _due(at: float | None, t: float) -> bool:
    return at is not None and t >= at - 1e-9


class _SimSafetyIO(SafetyIO):
    def __init__(self, sim: SimulatedMachine) -> None:
        self.sim = sim
        self.enable_output = False
        self.limit_latched = False
        self.resets = 0

    def inputs(self) -> SafetyInputs:
        t, f = self.sim.plant.time, self.sim.faults
        return SafetyInputs(
            estop=_due(f.estop_at, t),
            watchdog=_due(f.watchdog_at, t),
            amplifier_fault=_due(f.amplifier_fault_at, t),
            limit_latched=self.limit_latched,
        )

    def enable_amplifiers(self, on: bool) -> None:
        self.enable_output = bool(on)
        self.sim.update_amplifiers()

    def amplifiers_enabled(self) -> bool:
        return self.enable_output

    def reset_pulse(self) -> None:
        self.resets += 1
        self.limit_latched = False


class _SimBoard(MotorBoard):
    def __init__(self, sim: SimulatedMachine, joints: list[int]) -> None:
        self.sim = sim
        self.joints = joints  # actuated-joint index of each axis in use
        self._counts = np.zeros(self.axes)
        self._home = np.zeros(self.axes, dtype=bool)

    def latch(self) -> np.ndarray:
        counts = self.sim.encoder_counts()
        for a, k in enumerate(self.joints):
            self._counts[a] = counts[k]
        return self._counts

    def command(self, volts: np.ndarray) -> None:
        for a, k in enumerate(self.joints):
            self.sim.plant.volts[k] = volts[a]

    def home_sensors(self) -> np.ndarray:
        home = self.sim.home_sensor_states()
        for a, k in enumerate(self.joints):
            self._home[a] = home[k]
        return self._home


class _SimADC(LoadCellADC):
    def __init__(self, sim: SimulatedMachine) -> None:
        self.sim = sim
        self.channels = 2 * len(sim.robot.branches)

    def sample(self) -> np.ndarray:
        return self.sim.cell_counts()


class SimulatedMachine(Machine):
    """The default machine: the MuJoCo plant behind simulated boards.

    Args:
        robot: the :class:`rppm_opt.RPPM` to simulate.
        start: pose the machine is homed at (rest).
        seed: seed of every random draw (sensor errors, noise).
        plant: physical parameters.
        sensors: sensor error model.
        faults: injected faults.
        external_wrench: (fx, fy, mz) on the platform centre ((fx, fy) in the 5-bar),
            constant or a function of time.
        home_angles: angle at which each actuated joint's home sensor triggers (the sensor
            is "on" within +-home_width of it); defaults to the start posture.
    """

    def __init__(
        self,
        robot,
        start,
        seed: int = 0,
        plant: PlantParams | None = None,
        sensors: SensorParams | None = None,
        faults: Faults | None = None,
        external_wrench: np.ndarray | Callable[[float], np.ndarray] | None = None,
        home_angles: np.ndarray | None = None,
        home_width: float = 0.01,
    ) -> None:
        self.robot = robot
        self.rng = np.random.default_rng(seed)
        self.plant = Plant(robot, plant or PlantParams(), start)
        self.sensors = sensors or SensorParams()
        self.faults = faults or Faults()
        self.external_wrench = external_wrench
        self.physical_limits = JointLimits.for_robot(robot)
        n = len(robot.actuated)
        s = self.sensors
        cpr = 274_432
        power_up = self.rng.integers(-s.power_up_counts, s.power_up_counts + 1, size=n)
        self._raw_offset = power_up.astype(np.int64)
        self.homing_error = self.rng.uniform(-s.homing_error_rad, s.homing_error_rad, size=n)
        nc = 2 * len(robot.branches)
        self.cell_gain = 1.0 + self.rng.uniform(-s.cell_gain_error, s.cell_gain_error, size=nc)
        self.cell_offset = self.rng.uniform(-s.cell_offset_n, s.cell_offset_n, size=nc)
        self._cells = LoadCellCalibration()
        self._motor_side = self.plant.actuated_angles
        q0 = self.plant.actuated_angles
        self.home_angles = q0.copy() if home_angles is None else np.asarray(home_angles, float)
        self.home_width = home_width
        # The homing already done at power-up: zero angle lands homing_error off.
        resolution = 2.0 * np.pi / cpr
        homed = self._raw_offset - np.rint(self.homing_error / resolution).astype(np.int64)
        calibrations = Calibrations(encoders=EncoderCalibration(homed, cpr))
        boards = [_SimBoard(self, list(range(b, min(b + 3, n)))) for b in range(0, max(n, 1), 3)]
        self._safety = _SimSafetyIO(self)
        super().__init__(
            tuple(robot.actuated),
            boards,
            _SimADC(self),
            self._safety,
            calibrations,
            AxisMap.sequential(n),
            realtime=False,
        )
        self._counts_buf = np.zeros(n)

    # -- sensors -----------------------------------------------------------------------
    def encoder_counts(self) -> np.ndarray:
        """Raw counts of the actuated joints' encoders (float: NaN marks a corrupt read)."""
        q = self.plant.actuated_angles
        half = 0.5 * self.sensors.backlash_rad
        np.clip(self._motor_side, q - half, q + half, out=self._motor_side)
        cpr = self.calibrations.encoders.counts_per_rev
        self._counts_buf[:] = np.rint(self._motor_side * cpr / (2.0 * np.pi)) + self._raw_offset
        f = self.faults
        if _due(f.encoder_jump_at, self.plant.time):
            self._counts_buf[f.encoder_jump_joint] += np.rint(
                f.encoder_jump_rad * cpr / (2 * np.pi)
            )
        if _due(f.nan_joint_at, self.plant.time):
            self._counts_buf[f.nan_joint] = np.nan
        return self._counts_buf

    def home_sensor_states(self) -> np.ndarray:
        q = self.plant.actuated_angles
        return np.abs(q - self.home_angles) <= self.home_width

    def cell_counts(self) -> np.ndarray:
        """A/D counts of every load-cell channel (wrist k: 2k = platform x, 2k+1 = y)."""
        forces = self.plant.wrist_forces
        if self.robot.mechanism != "5bar":
            phi = self.plant.pose[2]
            c, s = np.cos(phi), np.sin(phi)
            forces = forces @ np.array([[c, -s], [s, c]])  # rows: R(phi)^T f
        f = forces.ravel() * self.cell_gain + self.cell_offset
        if self.sensors.cell_noise_n > 0:
            f = f + self.rng.normal(0.0, self.sensors.cell_noise_n, size=f.size)
        volts = self._cells.conditioner_volts(f)
        t = self.plant.time
        if _due(self.faults.cell_saturate_at, t):
            volts[self.faults.cell_channel] = self._cells.conditioner_limit_v
        if _due(self.faults.cell_dropout_at, t):
            volts[self.faults.cell_channel] = 0.0
        return self._cells.to_counts(volts)

    # -- machine -----------------------------------------------------------------------
    def update_amplifiers(self) -> None:
        """Amplifiers conduct when enabled and no hardware interlock is asserted."""
        interlock = self._safety.inputs().first_fault() is not None
        self.plant.amplifiers_on = self._safety.enable_output and not interlock

    def time(self) -> float:
        return self.plant.time

    def truth(self) -> dict:
        return {
            "pose": self.plant.pose,
            "q": self.plant.actuated_angles,
            "wrist_forces": self.plant.wrist_forces,
            "torques": self.plant.motor_torques,
        }

    def advance(self, period: float) -> None:
        t = self.plant.time
        if self.external_wrench is not None:
            w = self.external_wrench(t) if callable(self.external_wrench) else self.external_wrench
            self.plant.external_wrench[:] = w
        if _due(self.faults.limit_switch_at, t):
            self._safety.limit_latched = True
        self.update_amplifiers()
        self.plant.advance(period)
        q = self.plant.joint_angles([q for q in self.robot.joints if not q.startswith("w")])
        names = [q for q in self.robot.joints if not q.startswith("w")]
        if self.physical_limits.first_violation(dict(zip(names, q, strict=True)), 0.05):
            self._safety.limit_latched = True
        self.update_amplifiers()
