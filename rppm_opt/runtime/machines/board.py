"""A machine made of boards: motor boards, a load-cell A/D and safety I/O.

The parts are abstract (:class:`MotorBoard`, :class:`LoadCellADC`, :class:`SafetyIO`);
:mod:`rppm_opt.runtime.machines.sim.machine` implements them on the simulated plant, and
drivers for the lab boards would implement the same methods. :class:`BoardMachine`
composes them with the calibrations into joint angles and wrist forces, so the control
loop never sees a board: it sees the :class:`~rppm_opt.runtime.machines.base.Machine`
interface (lifecycle, read, write, stop).

Board semantics (thesis Chapter 2): each board has three axes; :meth:`MotorBoard.latch`
latches the encoder counters of its axes and the voltages of :meth:`MotorBoard.command` are
applied from the same latch instant; the load cells are sampled right after the latch.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from rppm_opt.errors import HardwareError
from rppm_opt.runtime.machines.base import (
    Calibrations,
    Lifecycle,
    Machine,
    Reading,
    SafetyInputs,
)

__all__ = ["AxisMap", "BoardMachine", "LoadCellADC", "MotorBoard", "SafetyIO"]


class MotorBoard(ABC):
    """A motor board: encoder counters, voltage outputs and home-sensor inputs of 3 axes."""

    axes: int = 3

    @abstractmethod
    def latch(self) -> np.ndarray:
        """Latch and return the encoder counts of every axis (shape (axes,); NaN = corrupt)."""

    @abstractmethod
    def command(self, volts: np.ndarray) -> None:
        """Set the voltages of every axis, applied from the next latch instant."""

    @abstractmethod
    def home_sensors(self) -> np.ndarray:
        """Home-sensor inputs of every axis (bool, shape (axes,))."""


class LoadCellADC(ABC):
    """The A/D that samples the load-cell conditioners, one channel per cell."""

    channels: int

    @abstractmethod
    def sample(self) -> np.ndarray:
        """Raw A/D counts of every channel (int64)."""


class SafetyIO(ABC):
    """Safety inputs and the amplifier-enable / limit-reset outputs."""

    @abstractmethod
    def inputs(self) -> SafetyInputs:
        """Current state of the E-stop, watchdog, amplifier-fault and limit-latch inputs."""

    @abstractmethod
    def enable_amplifiers(self, on: bool) -> None:
        """Drive the amplifier-enable output."""

    @abstractmethod
    def amplifiers_enabled(self) -> bool:
        """State of the amplifier-enable output."""

    @abstractmethod
    def reset_pulse(self) -> None:
        """Pulse RESET (assert, then release) to clear a latched limit."""


@dataclass(frozen=True)
class AxisMap:
    """Where each actuated joint is wired: (board index, axis index) in joint order."""

    slots: tuple[tuple[int, int], ...]

    @classmethod
    def sequential(cls, n_joints: int, axes_per_board: int = 3) -> AxisMap:
        return cls(tuple((k // axes_per_board, k % axes_per_board) for k in range(n_joints)))

    @property
    def boards_needed(self) -> int:
        return 1 + max((b for b, _ in self.slots), default=-1)


class BoardMachine(Machine):
    """The RPPM on motor boards, a load-cell A/D and safety I/O (the lab's ISA boards).

    Args:
        joints: actuated joint names, in the order of ``q`` and of the voltages.
        boards: the motor boards.
        adc: the load-cell A/D (channels 2k, 2k+1 = wrist k, platform x and y axes).
        safety_io: safety inputs and outputs.
        calibrations: encoder, load-cell and voltage calibrations.
        axis_map: board/axis of each joint (sequential by default).
        realtime: True for hardware (the loop paces against the wall clock); False for a
            simulator, which advances its own time in :meth:`advance`.
    """

    def __init__(
        self,
        joints: tuple[str, ...],
        boards: list[MotorBoard],
        adc: LoadCellADC,
        safety_io: SafetyIO,
        calibrations: Calibrations,
        axis_map: AxisMap | None = None,
        realtime: bool = True,
    ) -> None:
        super().__init__(joints, calibrations, realtime)
        self.boards = list(boards)
        self.adc = adc
        self.safety_io = safety_io
        self.axis_map = axis_map or AxisMap.sequential(len(self.joints))
        n = len(self.joints)
        self._volts = [np.zeros(b.axes) for b in self.boards]
        # float: exact for counts below 2**53, and a driver can flag a corrupt read as NaN
        self._counts = np.zeros(n)
        self._home = np.zeros(n, dtype=bool)
        self._last_volts = np.zeros(n)

    # -- lifecycle ---------------------------------------------------------------------
    def configure(self) -> None:
        """Check the wiring against the boards and calibrations; amplifiers stay off."""
        if self.axis_map.boards_needed > len(self.boards):
            raise HardwareError(
                f"{len(self.joints)} joints need {self.axis_map.boards_needed} motor boards, "
                f"{len(self.boards)} present"
            )
        if self.calibrations.encoders.offset_counts.shape != (len(self.joints),):
            raise HardwareError(
                f"encoder calibration has {self.calibrations.encoders.offset_counts.size} "
                f"axes for {len(self.joints)} joints {self.joints}"
            )
        for b, a in self.axis_map.slots:
            if a >= self.boards[b].axes:
                raise HardwareError(f"board {b} has no axis {a}")
        self.safety_io.enable_amplifiers(False)
        self.state = Lifecycle.INACTIVE

    def activate(self) -> None:
        """Clear a latched limit, check the safety inputs, zero the outputs, amplifiers on."""
        if self.state is not Lifecycle.INACTIVE:
            raise HardwareError(f"activate() needs a configured machine, state is {self.state}")
        self.safety_io.reset_pulse()
        fault = self.safety_io.inputs().first_fault()
        if fault is not None:
            raise HardwareError(f"cannot enable the amplifiers: {fault} asserted")
        self._write_zero()
        self.safety_io.enable_amplifiers(True)
        self.state = Lifecycle.ACTIVE

    def deactivate(self) -> None:
        """Zero the voltages and disable the amplifiers (orderly end of a run)."""
        self._write_zero()
        self.safety_io.enable_amplifiers(False)
        self.state = Lifecycle.INACTIVE

    def stop(self) -> None:
        """Emergency stop path: zero voltages, amplifiers off. Never raises."""
        self.stop_errors = []
        try:
            self.safety_io.enable_amplifiers(False)
        except Exception as exc:  # the stop path must go on whatever failed
            self.stop_errors.append(f"amplifier disable: {exc!r}")
        for k, board in enumerate(self.boards):
            try:
                board.command(np.zeros(board.axes))
            except Exception as exc:
                self.stop_errors.append(f"board {k} zero voltages: {exc!r}")
        self.state = Lifecycle.STOPPED

    @property
    def amplifiers_enabled(self) -> bool:
        try:
            return bool(self.safety_io.amplifiers_enabled())
        except Exception:
            return False

    # -- cyclic I/O --------------------------------------------------------------------
    def read(self) -> Reading:
        """Latch the encoders, sample the load cells and the safety inputs."""
        latched = [board.latch() for board in self.boards]
        homes = [board.home_sensors() for board in self.boards]
        for k, (b, a) in enumerate(self.axis_map.slots):
            self._counts[k] = latched[b][a]
            self._home[k] = homes[b][a]
        cal = self.calibrations
        volts = cal.load_cells.to_volts(self.adc.sample())
        forces = cal.load_cells.to_newtons(volts).reshape(-1, 2)
        return Reading(
            t=self.time(),
            q=cal.encoders.to_angle(self._counts),
            cell_volts=volts,
            cell_forces=forces,
            home=self._home.copy(),
            safety=self.safety_io.inputs(),
            truth=self.truth(),
        )

    def write(self, volts: np.ndarray) -> np.ndarray:
        """Saturate and send the voltages (joint order); returns the voltages sent."""
        if self.state is not Lifecycle.ACTIVE:
            raise HardwareError(f"write() on a machine that is {self.state.value}")
        sent = self.calibrations.voltage.clip(volts, out=self._last_volts)
        for buf in self._volts:
            buf[:] = 0.0
        for k, (b, a) in enumerate(self.axis_map.slots):
            self._volts[b][a] = sent[k]
        for board, buf in zip(self.boards, self._volts, strict=True):
            board.command(buf)
        return sent

    def _write_zero(self) -> None:
        for board in self.boards:
            board.command(np.zeros(board.axes))
