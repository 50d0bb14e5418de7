"""The machine interface: what the control loop, homing and the fused cycle call on a machine.

A machine is the RPPM as the loop sees it: calibrated joint angles and wrist forces in,
motor voltages out. Its implementations are peers behind this one interface (as vulp's
actuation interface, or ros2_control's system interface):
:class:`~rppm_opt.runtime.machines.board.BoardMachine` (motor boards, load-cell A/D and
safety I/O, which :class:`~rppm_opt.runtime.machines.sim.machine.SimulatedMachine`
implements on the MuJoCo plant), :class:`~rppm_opt.runtime.machines.canopen.machine.CanOpenMachine`
(CiA 402 drives over CANopen) and :class:`~rppm_opt.runtime.machines.replay.ReplayMachine`
(the readings of a logged run).

The lifecycle follows ros2_control / libfranka, one :class:`Lifecycle` state at a time:

    configure() -> activate() -> [read() ... write() ... advance()]* -> deactivate()

- ``UNCONFIGURED`` (constructed): nothing is driven. :meth:`Machine.configure` checks the
  wiring against the calibrations (opens a bus) and leaves the amplifiers off.
- ``INACTIVE`` (configured, or deactivated): outputs at zero, amplifiers off.
  :meth:`Machine.read` may be called (a reading at rest); :meth:`Machine.write` raises
  :class:`~rppm_opt.errors.HardwareError`. :meth:`Machine.activate` clears a latched limit,
  checks the safety inputs and enables the amplifiers, or raises naming the fault.
- ``ACTIVE``: once per period :meth:`Machine.read`, then :meth:`Machine.write` with the
  voltages computed from it, then :meth:`Machine.advance` (the physics step of a
  simulator, nothing on hardware). :meth:`Machine.deactivate` ends a run in order (outputs
  zero, amplifiers off, back to ``INACTIVE``).
- ``STOPPED``: after :meth:`Machine.stop`, the emergency path, taken from any state on
  every exception and every trip. It cannot raise: it zeroes the voltages, drops the
  amplifier-enable output and records in :attr:`Machine.stop_errors` what (if anything)
  failed while doing so. :meth:`Machine.configure` starts again from here.
"""

from __future__ import annotations

import enum
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from rppm_opt.models.drives import DCMotor
from rppm_opt.runtime.machines.scaling import (
    EncoderCalibration,
    LoadCellCalibration,
    VoltageSaturation,
)

__all__ = ["Calibrations", "Lifecycle", "Machine", "Reading", "SafetyInputs"]


class Lifecycle(enum.Enum):
    """States of :class:`Machine` (the module docstring says what each allows)."""

    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    STOPPED = "stopped"


@dataclass(frozen=True)
class SafetyInputs:
    """Digital safety inputs, True = asserted (fault present)."""

    estop: bool = False
    watchdog: bool = False
    amplifier_fault: bool = False
    limit_latched: bool = False

    def first_fault(self) -> str | None:
        for name in ("estop", "watchdog", "amplifier_fault", "limit_latched"):
            if getattr(self, name):
                return "limit_switch" if name == "limit_latched" else name
        return None


@dataclass
class Reading:
    """One cycle's calibrated measurements (arrays may be reused from cycle to cycle).

    Attributes:
        t: machine time at the latch, s.
        q: actuated joint angles at the output shaft, rad, in ``robot.actuated`` order.
        cell_volts: conditioner volts per load-cell channel (2 per wrist: platform x, y).
        cell_forces: (nb, 2) wrist forces in the platform frame, N (force of the branch on
            the platform, as measured).
        home: home-sensor state per actuated joint.
        safety: the safety inputs.
        truth: simulator only: true pose and true actuated joint angles (None on hardware).
    """

    t: float
    q: np.ndarray
    cell_volts: np.ndarray
    cell_forces: np.ndarray
    home: np.ndarray
    safety: SafetyInputs
    truth: dict | None = None


@dataclass
class Calibrations:
    """The calibrations of one machine: the loop checks the cells' saturation against
    ``load_cells``, homing installs ``encoders``, every write is clipped by ``voltage``."""

    encoders: EncoderCalibration
    load_cells: LoadCellCalibration = field(default_factory=LoadCellCalibration)
    voltage: VoltageSaturation = field(default_factory=VoltageSaturation)


class Machine(ABC):
    """The RPPM as the control loop sees it: joint angles and wrist forces in, volts out.

    Args:
        joints: actuated joint names, in the order of ``q`` and of the voltages.
        calibrations: encoder, load-cell and voltage calibrations.
        realtime: True for hardware (the loop paces against the wall clock); False for a
            simulator or a replay, which advances its own time in :meth:`advance`.

    Attributes:
        joints: as given.
        calibrations: as given (homing replaces ``calibrations.encoders``).
        realtime: as given.
        state: the :class:`Lifecycle` state.
        stop_errors: what failed during the last :meth:`stop` (empty: a clean stop).
        period: the control period the machine imposes, s (a bus's SYNC period); None
            when the loop chooses.
        motor: the drives' motor constants, for the motor law; None when not known.
    """

    period: float | None = None
    motor: DCMotor | None = None

    def __init__(
        self, joints: tuple[str, ...], calibrations: Calibrations, realtime: bool = True
    ) -> None:
        self.joints = tuple(joints)
        self.calibrations = calibrations
        self.realtime = realtime
        self.state = Lifecycle.UNCONFIGURED
        self.stop_errors: list[str] = []

    # -- lifecycle ---------------------------------------------------------------------
    @abstractmethod
    def configure(self) -> None:
        """Check the wiring (open the bus); amplifiers off; ``INACTIVE``.

        Raises:
            HardwareError: the machine does not match its calibrations or configuration.
        """

    @abstractmethod
    def activate(self) -> None:
        """From ``INACTIVE``: clear a latched limit, check the safety inputs, outputs at
        zero, amplifiers on; ``ACTIVE``.

        Raises:
            HardwareError: not configured, or a safety input is asserted.
        """

    @abstractmethod
    def deactivate(self) -> None:
        """Orderly end of a run: outputs at zero, amplifiers off; ``INACTIVE``."""

    @abstractmethod
    def stop(self) -> None:
        """Emergency stop path: zero voltages, amplifiers off; ``STOPPED``. Never raises:
        whatever fails on the way is recorded in :attr:`stop_errors`."""

    @property
    @abstractmethod
    def amplifiers_enabled(self) -> bool:
        """State of the amplifier-enable output. The board machine reads its safety I/O
        (False when that read fails); the CANopen machine reports True until the I/O node
        has confirmed the output off, so a dead bus never reads as off."""

    # -- cyclic I/O --------------------------------------------------------------------
    @abstractmethod
    def read(self) -> Reading:
        """Latch the encoders, sample the load cells and the safety inputs."""

    @abstractmethod
    def write(self, volts: np.ndarray) -> np.ndarray:
        """Saturate and send the voltages (joint order); returns the voltages sent.

        Raises:
            HardwareError: the machine is not ``ACTIVE``.
        """

    # -- time --------------------------------------------------------------------------
    def time(self) -> float:
        """Machine time, s (the wall clock here; a simulator's or a bus's own clock)."""
        return time.perf_counter()

    def advance(self, period: float) -> None:
        """Let one period pass: a no-op on hardware, the physics step in a simulator."""
        return None

    def latch_times(self, period: float, cycles: int) -> np.ndarray | None:
        """Machine time at this read and the next ``cycles - 1``, one :meth:`advance` of
        ``period`` apart, where the machine knows them in advance (a free-running
        simulator, a replay); None (here) where it cannot (hardware)."""
        return None

    def truth(self) -> dict | None:
        """Ground truth (``pose``, ``q``, ``wrist_forces``, ...), None on hardware."""
        return None

    def summary(self) -> dict:
        """What a run's summary records about the machine (a bus's budget, ...)."""
        return {}
