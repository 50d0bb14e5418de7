"""A machine that replays the readings of a logged run: no plant, no physics step, no MuJoCo.

:class:`ReplayMachine` gives the control loop, cycle after cycle, what a run's log recorded
the machine read: the time, the actuated joint angles, the load cells' forces (and the
simulator's ground truth where the log has it). :meth:`~ReplayMachine.read` returns the
current row's reading and :meth:`~ReplayMachine.advance` moves to the next row, so a loop
run for as many cycles as the log has rows reads exactly the logged readings. The commands
it writes go nowhere (they are kept in :attr:`~ReplayMachine.commands`).

Two uses:

- the same controller on the same readings computes the same commands (the loop is
  deterministic in its readings), so a replay checks a change of the controller or of the
  cycle against a logged run, or tries another controller on readings taken once;
- paced on the wall clock (``realtime=True``), the period holds only the loop's own cycle
  (read, compute, write, log), as on hardware where the plant takes none of it
  (``benchmarks/bench_paced.py``).

What a log does not hold is replayed as nominal: the safety inputs are clear, the home
sensors off. The load cells' volts are taken back through the A/D
(:class:`~rppm_opt.runtime.machines.scaling.LoadCellCalibration`): each logged force is the
conditioner's volts at a whole number of counts, so ``volts = counts * volts_per_count``
with ``counts = rint((force * volts_per_newton + zero) / volts_per_count)`` gives the volts
the run read (exactly for the board, simulated and CANopen machines, whose cells are read
through such an A/D); pass ``cell_volts`` where that does not hold.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rppm_opt.errors import HardwareError, LogFormatError
from rppm_opt.models.drives import DCMotor
from rppm_opt.runtime.machines.base import (
    Calibrations,
    Lifecycle,
    Machine,
    Reading,
    SafetyInputs,
)
from rppm_opt.runtime.machines.scaling import EncoderCalibration

__all__ = ["ReplayMachine"]

_CLEAR = SafetyInputs()  # frozen: one instance serves every reading


def _readonly(a) -> np.ndarray:
    a = np.array(a, dtype=float)  # a contiguous copy: rows are handed out as views
    a.setflags(write=False)
    return a


class ReplayMachine(Machine):
    """The readings of a logged run, one row per period (see the module docstring).

    Args:
        joints: actuated joint names, in the order of the columns of ``q``.
        t: machine time of each reading, s, shape (rows,).
        q: actuated joint angles, rad, shape (rows, joints).
        cell_forces: the load cells' forces in the platform frame, N, shape
            (rows, wrists, 2) or (rows, 2 * wrists).
        cell_volts: the cells' conditioner volts, same size as ``cell_forces``; default:
            taken back through the A/D from ``cell_forces``.
        truth: the simulator's ground truth per row, ``{"pose": (rows, 3), "q": (rows,
            joints), "wrist_forces": (rows, wrists, 2)}``; rows with a non-finite entry
            (hardware) read ``truth=None``.
        calibrations: the machine's calibrations (the loop checks the cells' saturation
            against ``load_cells``); default: the lab machine's scalings.
        realtime: True to have the loop pace the replay on the wall clock.
        period: the control period of the logged run, s, if the loop should take it.
        motor: the motor constants of the logged machine, if known.

    Attributes:
        rows: readings in the replay.
        row: the row the next :meth:`read` returns.
        commands: the voltages sent at each row (NaN where none was), shape (rows, joints).

    Raises:
        LogFormatError: the arrays' shapes do not agree.
    """

    def __init__(
        self,
        joints: Sequence[str],
        t: np.ndarray,
        q: np.ndarray,
        cell_forces: np.ndarray,
        *,
        cell_volts: np.ndarray | None = None,
        truth: dict[str, np.ndarray] | None = None,
        calibrations: Calibrations | None = None,
        realtime: bool = False,
        period: float | None = None,
        motor: DCMotor | None = None,
    ) -> None:
        joints = tuple(joints)
        n = len(joints)
        if calibrations is None:
            calibrations = Calibrations(encoders=EncoderCalibration.zero(n))
        super().__init__(joints, calibrations, realtime)
        self.period, self.motor = period, motor
        self.t = _readonly(t).reshape(-1)
        rows = self.rows = self.t.size
        self.q = _readonly(q)
        if self.q.shape != (rows, n):
            raise LogFormatError(
                f"q has shape {self.q.shape}; {rows} readings of {n} joints {joints} need "
                f"({rows}, {n})"
            )
        forces = np.asarray(cell_forces, dtype=float)
        if forces.ndim < 2 or forces.shape[0] != rows or forces[0].size % 2:
            raise LogFormatError(
                f"cell_forces has shape {forces.shape}; {rows} readings need "
                f"({rows}, wrists, 2) or ({rows}, 2 * wrists)"
            )
        self.cell_forces = _readonly(forces.reshape(rows, -1, 2))
        cells = calibrations.load_cells
        if cell_volts is None:
            flat = self.cell_forces.reshape(rows, -1)
            zero = cells.zero_v if cells.zero_v.size else 0.0
            counts = np.rint((flat * cells.volts_per_newton + zero) / cells.volts_per_count)
            cell_volts = cells.to_volts(counts)
        self.cell_volts = _readonly(cell_volts)
        if self.cell_volts.shape != (rows, self.cell_forces[0].size if rows else 0):
            raise LogFormatError(
                f"cell_volts has shape {self.cell_volts.shape}, cell_forces "
                f"{self.cell_forces.shape}: one volt per force"
            )
        self._truth = self._truth_rows(truth, rows)
        self._home = np.zeros(n, dtype=bool)
        self._home.setflags(write=False)
        self._last_volts = np.zeros(n)
        self.commands = np.full((rows, n), np.nan)
        self.row = 0
        self._enabled = False

    @staticmethod
    def _truth_rows(truth: dict | None, rows: int) -> list[dict | None]:
        if truth is None:
            return [None] * rows
        pose = _readonly(truth["pose"])
        q = _readonly(truth["q"])
        forces = _readonly(np.asarray(truth["wrist_forces"], dtype=float).reshape(rows, -1, 2))
        finite = (
            np.isfinite(pose).all(axis=1)
            & np.isfinite(q).all(axis=1)
            & np.isfinite(forces.reshape(rows, -1)).all(axis=1)
        )
        return [
            {"pose": pose[k], "q": q[k], "wrist_forces": forces[k]} if ok else None
            for k, ok in enumerate(finite.tolist())
        ]

    # -- from a log --------------------------------------------------------------------
    @classmethod
    def from_table(
        cls, columns: Sequence[str], data: np.ndarray, joints: Sequence[str] | None = None, **kw
    ) -> ReplayMachine:
        """The replay of a log's table: the columns of :class:`~rppm_opt.runtime.log.RunLog`
        (``t``, ``q_<joint>``, ``cell_<wrist>_a``/``_b``, ``x_true``... ``fy_true_<wrist>``).

        Args:
            columns: the column names.
            data: the rows, shape (rows, columns).
            joints: the actuated joints (default: from the ``q_<joint>`` columns, in order).
            kw: :class:`ReplayMachine`'s keyword arguments.

        Raises:
            LogFormatError: a column the replay needs is missing.
        """
        columns = list(columns)
        data = np.asarray(data, dtype=float)
        if joints is None:
            joints = [c[2:] for c in columns if c.startswith("q_") and not c.startswith("q_true_")]
        wrists = [c[5:-2] for c in columns if c.startswith("cell_") and c.endswith("_a")]

        def block(names: list[str]) -> np.ndarray:
            missing = [c for c in names if c not in columns]
            if missing:
                raise LogFormatError(f"the log has no column(s) {missing} to replay")
            return data[:, [columns.index(c) for c in names]]

        true_names = ["x_true", "y_true", "phi_true"]
        truth = None
        if all(c in columns for c in true_names):
            truth = {
                "pose": block(true_names),
                "q": block([f"q_true_{j}" for j in joints]),
                "wrist_forces": block([f"f{a}_true_{w}" for w in wrists for a in "xy"]),
            }
        return cls(
            joints,
            block(["t"])[:, 0],
            block([f"q_{j}" for j in joints]),
            block([f"cell_{w}_{a}" for w in wrists for a in "ab"]),
            truth=truth,
            **kw,
        )

    @classmethod
    def from_log(cls, log, **kw) -> ReplayMachine:
        """The replay of a run's log: a :class:`~rppm_opt.runtime.loop.Run`, its
        :class:`~rppm_opt.runtime.log.RunLog` (``run.log_table``: the filled rows) or that
        log as a pandas DataFrame (``run.log``, :func:`~rppm_opt.runtime.log.read_log`)."""
        log = getattr(log, "log_table", log)  # a Run: its RunLog
        if hasattr(log, "rows"):  # a RunLog
            return cls.from_table(log.columns, log.data[: log.rows], log.joints, **kw)
        return cls.from_table(list(log.columns), log.to_numpy(dtype=float), **kw)

    @classmethod
    def from_dir(cls, out_dir: Path | str, **kw) -> ReplayMachine:
        """The replay of a run written to ``out_dir`` (``log.parquet``, or what was streamed:
        :func:`~rppm_opt.runtime.log.read_log`; the joints from ``summary.json`` where it is
        there). Needs pandas.

        Raises:
            LogFormatError: no log in ``out_dir``, or a column the replay needs is missing.
        """
        from rppm_opt.runtime.log import read_log

        frame = read_log(out_dir)
        summary = Path(out_dir) / "summary.json"
        joints = None
        if summary.exists():
            joints = json.loads(summary.read_text()).get("actuated")
        return cls.from_table(list(frame.columns), frame.to_numpy(dtype=float), joints, **kw)

    # -- lifecycle ---------------------------------------------------------------------
    def configure(self) -> None:
        """Back to the first row; amplifiers off."""
        self.row = 0
        self._enabled = False
        self.state = Lifecycle.INACTIVE

    def activate(self) -> None:
        """Amplifiers on (the replay has no safety input to refuse it)."""
        if self.state is not Lifecycle.INACTIVE:
            raise HardwareError(f"activate() needs a configured machine, state is {self.state}")
        self._enabled = True
        self.state = Lifecycle.ACTIVE

    def deactivate(self) -> None:
        self._enabled = False
        self.state = Lifecycle.INACTIVE

    def stop(self) -> None:
        """Amplifiers off; nothing can fail. Never raises."""
        self.stop_errors = []
        self._enabled = False
        self.state = Lifecycle.STOPPED

    @property
    def amplifiers_enabled(self) -> bool:
        return self._enabled

    # -- cyclic I/O --------------------------------------------------------------------
    def read(self) -> Reading:
        """The current row's reading (its arrays are read-only views of the replay's).

        Raises:
            HardwareError: the replay has no row left.
        """
        k = self.row
        if k >= self.rows:
            raise HardwareError(
                f"the replay has {self.rows} readings; read {k + 1} asked for one more"
            )
        return Reading(
            t=float(self.t[k]),
            q=self.q[k],
            cell_volts=self.cell_volts[k],
            cell_forces=self.cell_forces[k],
            home=self._home,
            safety=_CLEAR,
            truth=self._truth[k],
        )

    def write(self, volts: np.ndarray) -> np.ndarray:
        """Saturate the voltages and keep them in :attr:`commands`; returns them."""
        if self.state is not Lifecycle.ACTIVE:
            raise HardwareError(f"write() on a machine that is {self.state.value}")
        sent = self.calibrations.voltage.clip(volts, out=self._last_volts)
        if self.row < self.rows:
            self.commands[self.row] = sent
        return sent

    # -- time --------------------------------------------------------------------------
    def time(self) -> float:
        """The current row's time (the last row's once the replay is through)."""
        return float(self.t[min(self.row, self.rows - 1)]) if self.rows else 0.0

    def advance(self, period: float) -> None:
        """The next row (one logged period on, whatever ``period`` is)."""
        self.row += 1

    def latch_times(self, period: float, cycles: int) -> np.ndarray:
        """The times of this row and the next ``cycles - 1`` (NaN past the last row)."""
        t = self.t[self.row : self.row + cycles]
        return np.pad(t, (0, cycles - t.size), constant_values=np.nan)

    def truth(self) -> dict | None:
        return self._truth[self.row] if self.row < self.rows else None
