"""The simulated machine: motor boards, load-cell A/D and safety I/O on the MuJoCo plant.

The simulated parts implement the same abstract interfaces as the lab's boards
(:mod:`rppm_opt.runtime.machines.board`), so the loop cannot tell them apart, and the sensors
err the way the real ones do (:class:`SensorParams`):

- encoders: on the motor shaft, before the gearhead, as on the lab machine: they read the
  plant's motor-side angle (:attr:`rppm_opt.runtime.machines.sim.plant.Plant.motor_angles`),
  so the gear backlash (mechanics of the plant) is between the joint and what the loop senses;
  quantised to 274,432 counts per output revolution; the homing offset is off by a seeded
  uniform error within +-1.25e-2 rad (the IR sensor's mounting error);
- load cells: the conditioners' 2-pole Butterworth low-pass, DC to ``cell_filter_hz``
  (220 Hz, their data sheet; integrated exactly in the plant's physics step), per-channel
  gain error, offset
  and Gaussian noise, the conditioner's +-8 V saturation and the 16-bit A/D's quantisation;
- one cycle of latency between read and write (``latency_cycles``): the lab's boards latch
  the encoders and apply the voltages together (docs/reference.md section 6), so the voltages
  computed from latch k drive the motors from latch k + 1 on;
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

from rppm_opt.errors import PlantParameterError
from rppm_opt.models.drives import DCMotor
from rppm_opt.models.joint_limits import JointLimits
from rppm_opt.runtime.machines.base import Calibrations, Lifecycle, Reading, SafetyInputs
from rppm_opt.runtime.machines.board import (
    AxisMap,
    BoardMachine,
    LoadCellADC,
    MotorBoard,
    SafetyIO,
)
from rppm_opt.runtime.machines.scaling import (
    COUNTS_PER_REV,
    EncoderCalibration,
    LoadCellCalibration,
    VoltageSaturation,
)
from rppm_opt.runtime.machines.sim.plant import Plant, PlantParams

__all__ = ["CONDITIONER_FILTER_HZ", "Faults", "SensorParams", "SimulatedMachine"]


#: The load-cell conditioners' -3 dB frequency, Hz: their data sheet's 2-pole Butterworth,
#: DC to 220 Hz (the thesis's hardware appendix; docs/reference.md section 6). A source,
#: not a calibration.
CONDITIONER_FILTER_HZ = 220.0


@dataclass(frozen=True)
class SensorParams:
    """Error model of the simulated sensors; ``SensorParams()`` is the calibrated machine.

    Attributes:
        homing_error_rad: bound of the uniform homing-offset error per joint (the IR
            sensor's mounting error, thesis Chapter 2: +-1.25e-2 rad).
        cell_noise_n: standard deviation of each load-cell channel's noise, N (an order
            below the cell's +-2.24 N error budget, docs/reference.md section 6).
        cell_offset_n: bound of the uniform zero offset per channel, N (same source).
        cell_gain_error: bound of the uniform relative gain error per channel (same source).
        power_up_counts: bound of the arbitrary encoder count at power-up.
        cell_filter_hz: -3 dB frequency of the conditioners' 2-pole Butterworth low-pass,
            Hz (0: no filter): 220 Hz, the data sheet's (:data:`CONDITIONER_FILTER_HZ`),
            about 1.0 ms of group delay at low frequency.
        latency_cycles: control cycles between the read a command is computed from and the
            write that applies it: 1 on the lab's boards (encoders latched and voltages
            written together each cycle, docs/reference.md section 6), 0 ideal.
    """

    homing_error_rad: float = 1.25e-2
    cell_noise_n: float = 0.05
    cell_offset_n: float = 0.2
    cell_gain_error: float = 0.01
    power_up_counts: int = 100_000
    cell_filter_hz: float = CONDITIONER_FILTER_HZ
    latency_cycles: int = 1

    def __post_init__(self) -> None:
        for name in ("homing_error_rad", "cell_noise_n", "cell_offset_n", "cell_gain_error"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise PlantParameterError(f"SensorParams.{name} must be >= 0, got {value!r}")
        if not (np.isfinite(self.cell_filter_hz) and self.cell_filter_hz >= 0.0):
            raise PlantParameterError(
                f"SensorParams.cell_filter_hz must be >= 0 (0: no filter), "
                f"got {self.cell_filter_hz!r}"
            )
        if self.latency_cycles not in (0, 1):
            raise PlantParameterError(
                f"SensorParams.latency_cycles must be 0 or 1, got {self.latency_cycles!r}"
            )

    @classmethod
    def uncalibrated(cls) -> SensorParams:
        """The sensor model of the ideal machine: homing error, cell offset, gain error and
        noise, but no conditioner filter and no read-write latency."""
        return cls(cell_filter_hz=0.0, latency_cycles=0)

    @classmethod
    def ideal(cls) -> SensorParams:
        """No errors beyond quantisation: no filter, no latency, no homing error, no noise."""
        return cls(0.0, 0.0, 0.0, 0.0, 0, 0.0, 0)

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


#: The sensor methods read() works through (a subclass or an instance may replace them).
_SENSOR_METHODS = frozenset(("encoder_counts", "cell_counts", "home_sensor_states", "truth"))

_CLEAR = SafetyInputs()  # frozen: one instance serves every cycle without a fault


def _first_due(*times: float | None) -> float:
    """The earliest of the fault times (inf: none), with :func:`_due`'s tolerance."""
    due = [at - 1e-9 for at in times if at is not None]
    return min(due, default=np.inf)


class _SimSafetyIO(SafetyIO):
    def __init__(self, sim: SimulatedMachine) -> None:
        self.sim = sim
        self.enable_output = False
        self.limit_latched = False
        self.resets = 0
        self._faults: Faults | None = None
        self._clear_until = -np.inf

    def inputs(self) -> SafetyInputs:
        t, f = self.sim.plant.time, self.sim.faults
        if f is not self._faults:  # the earliest input fault of these faults
            self._faults = f
            self._clear_until = _first_due(f.estop_at, f.watchdog_at, f.amplifier_fault_at)
        if t < self._clear_until and not self.limit_latched:
            return _CLEAR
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
            if self.sim.sensors.latency_cycles:  # the last command takes effect now
                self.sim.plant.volts[k] = self.sim.pending_volts[k]
        return self._counts

    def command(self, volts: np.ndarray) -> None:
        target = self.sim.pending_volts if self.sim.sensors.latency_cycles else self.sim.plant.volts
        for a, k in enumerate(self.joints):
            target[k] = volts[a]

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


class SimulatedMachine(BoardMachine):
    """The default machine: the MuJoCo plant behind simulated boards.

    Args:
        robot: the :class:`rppm_opt.RPPM` to simulate.
        start: pose the machine is homed at (rest).
        seed: seed of every random draw (sensor errors, noise).
        plant: physical parameters (default: the calibrated machine).
        sensors: sensor error model (default: the calibrated one).
        coupled: False for the actuators alone, not coupled to the RPPM (the thesis's
            first PID experiment).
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
        coupled: bool = True,
    ) -> None:
        self.robot = robot
        self.rng = np.random.default_rng(seed)
        self.sensors = sensors or SensorParams()
        self.plant = Plant(
            robot,
            plant or PlantParams(),
            start,
            coupled=coupled,
            cell_filter_hz=self.sensors.cell_filter_hz,
        )
        self.faults = faults or Faults()
        self.external_wrench = external_wrench
        self.physical_limits = JointLimits.for_robot(robot)
        n = len(robot.actuated)
        s = self.sensors
        cpr = COUNTS_PER_REV
        power_up = self.rng.integers(-s.power_up_counts, s.power_up_counts + 1, size=n)
        self._raw_offset = power_up.astype(np.int64)
        self.homing_error = self.rng.uniform(-s.homing_error_rad, s.homing_error_rad, size=n)
        nc = 2 * len(robot.branches)
        self.cell_gain = 1.0 + self.rng.uniform(-s.cell_gain_error, s.cell_gain_error, size=nc)
        self.cell_offset = self.rng.uniform(-s.cell_offset_n, s.cell_offset_n, size=nc)
        self._cells = LoadCellCalibration()
        self.pending_volts = np.zeros(n)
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
        self._rotate_cells = robot.mechanism != "5bar" and self.plant.coupled
        self._cell_rot = np.zeros((2, 2))
        self._wiring = (tuple(self.boards), self.axis_map, self.adc)
        self._plain_sensors = all(
            getattr(type(self), name) is getattr(SimulatedMachine, name) for name in _SENSOR_METHODS
        )

    # -- sensors -----------------------------------------------------------------------
    def encoder_counts(self) -> np.ndarray:
        """Raw counts of the actuated joints' encoders (float: NaN marks a corrupt read)."""
        q = self.plant.motor_angles  # a fresh array: worked on in place
        cpr = self.calibrations.encoders.counts_per_rev
        q *= cpr
        q /= 2.0 * np.pi
        np.add(np.rint(q, out=q), self._raw_offset, out=self._counts_buf)
        f, t = self.faults, self.plant.time
        if _due(f.encoder_jump_at, t):
            self._counts_buf[f.encoder_jump_joint] += np.rint(
                f.encoder_jump_rad * cpr / (2 * np.pi)
            )
        if _due(f.nan_joint_at, t):
            self._counts_buf[f.nan_joint] = np.nan
        return self._counts_buf

    def home_sensor_states(self) -> np.ndarray:
        q = self.plant.actuated_angles
        return np.abs(q - self.home_angles) <= self.home_width

    def cell_counts(self) -> np.ndarray:
        """A/D counts of every load-cell channel (wrist k: 2k = platform x, 2k+1 = y).

        The conditioner (:meth:`LoadCellCalibration.conditioner_volts`) and the A/D
        (:meth:`LoadCellCalibration.to_counts`) are worked through in place, the same
        operations in the same order.
        """
        return self._cell_counts(self.plant.pose if self._rotate_cells else None)

    def _cell_counts(self, pose: np.ndarray | None) -> np.ndarray:
        """:meth:`cell_counts` with the plant's true pose given (read once per reading)."""
        cells, plant = self._cells, self.plant
        forces = plant.sensed_wrist_forces
        if self._rotate_cells:
            phi = pose[2]
            c, s = np.cos(phi), np.sin(phi)
            rot = self._cell_rot
            rot[0, 0] = rot[1, 1] = c
            rot[0, 1], rot[1, 0] = -s, s
            forces = forces @ rot  # rows: R(phi)^T f
        f = forces.ravel()  # a fresh array (a copy or a product): worked on in place
        f *= self.cell_gain
        f += self.cell_offset
        if self.sensors.cell_noise_n > 0:
            f += self.rng.normal(0.0, self.sensors.cell_noise_n, size=f.size)
        f *= cells.volts_per_newton
        lim = cells.conditioner_limit_v
        np.minimum(np.maximum(f, -lim, out=f), lim, out=f)
        t = plant.time
        if _due(self.faults.cell_saturate_at, t):
            f[self.faults.cell_channel] = lim
        if _due(self.faults.cell_dropout_at, t):
            f[self.faults.cell_channel] = 0.0
        top = 2 ** (cells.adc_bits - 1)
        f /= cells.volts_per_count
        np.minimum(np.maximum(np.rint(f, out=f), -top, out=f), top - 1, out=f)
        return f.astype(np.int64)

    # -- machine -----------------------------------------------------------------------
    def read(self) -> Reading:
        """:meth:`BoardMachine.read <rppm_opt.runtime.machines.board.BoardMachine.read>` of
        the simulated boards in one pass: the same reading (value for value, the same
        random draws), without going through the boards' per-axis buffers. Boards, axis map
        or A/D replaced after construction take the general path."""
        if (tuple(self.boards), self.axis_map, self.adc) != self._wiring or (
            self.__dict__.keys() & _SENSOR_METHODS  # a sensor replaced on this machine
        ):
            return super().read()
        plant = self.plant
        counts = self.encoder_counts()
        if self.sensors.latency_cycles:  # the last command takes effect at the latch
            plant.volts[:] = self.pending_volts
        self._counts[:] = counts
        cal = self.calibrations
        if self._plain_sensors:  # the true pose and joints read once, for all that use them
            pose, q = plant.pose, plant.actuated_angles
            cell_counts = self._cell_counts(pose if self._rotate_cells else None)
            home = np.abs(q - self.home_angles) <= self.home_width
            truth = {
                "pose": pose, "q": q, "wrist_forces": plant.wrist_forces,
                "torques": plant.motor_torques,
            }  # fmt: skip
        else:
            cell_counts, home, truth = self.cell_counts(), self.home_sensor_states(), self.truth()
        volts = cal.load_cells.to_volts(cell_counts)
        return Reading(
            t=plant.time,
            q=cal.encoders.to_angle(self._counts),
            cell_volts=volts,
            cell_forces=cal.load_cells.to_newtons(volts).reshape(-1, 2),
            home=home,
            safety=self._safety.inputs(),
            truth=truth,
        )

    def write(self, volts: np.ndarray) -> np.ndarray:
        """:meth:`BoardMachine.write <rppm_opt.runtime.machines.board.BoardMachine.write>`
        to the simulated boards in one pass: the same saturation, the same voltages latched
        (boards, axis map or saturation replaced after construction take the general path)."""
        sat = self.calibrations.voltage
        if (
            (tuple(self.boards), self.axis_map, self.adc) != self._wiring
            or type(sat) is not VoltageSaturation
            or self.state is not Lifecycle.ACTIVE
        ):
            return super().write(volts)
        lim = sat.limit_v
        sent = np.minimum(np.maximum(volts, -lim, out=self._last_volts), lim, out=self._last_volts)
        if self.sensors.latency_cycles:  # applied at the next latch
            self.pending_volts[:] = sent
        else:
            self.plant.volts[:] = sent
        return sent

    def update_amplifiers(self) -> None:
        """Amplifiers conduct when enabled and no hardware interlock is asserted."""
        interlock = self._safety.inputs().first_fault() is not None
        self.plant.amplifiers_on = self._safety.enable_output and not interlock

    @property
    def motor(self) -> DCMotor:
        """The plant's motor (every actuated joint's), for the motor law."""
        return self.plant.params.motor

    def time(self) -> float:
        return self.plant.time

    def latch_times(self, period: float, cycles: int) -> np.ndarray:
        """Machine time at this read and the next ``cycles - 1``, one :meth:`advance` of
        ``period`` apart: the plant's clock step by step, as it will add up.

        A free-running simulator knows its clock in advance, so the loop can compute the
        trajectory's values of a run before it starts (it uses them only where a
        reading's time is exactly the one given here).
        """
        dt = float(self.plant.model.opt.timestep)
        steps = max(1, round(period / dt))
        t = self.plant.time
        out = np.empty(cycles)
        for k in range(cycles):
            out[k] = t
            for _ in range(steps):
                t += dt
        return out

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
        names = self.plant.joint_names
        q = self.plant.joint_angles(names)
        if self.physical_limits.first_violation(dict(zip(names, q, strict=True)), 0.05):
            self._safety.limit_latched = True
        self.update_amplifiers()
