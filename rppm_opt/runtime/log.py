"""The run log: pre-allocated in memory during the run, streamed to disk, written at the stop.

One row per control cycle, one float64 column per logged quantity, allocated before the
run starts (thesis: data kept in pre-allocated memory and written at shutdown). At the stop
it is written as Parquet (``log.parquet``, pandas-readable) plus ``summary.json``. The
DataFrame and the Parquet file need pandas and pyarrow, the ``log`` extra (which the
``sim`` and ``bus`` extras include); the in-memory log and the stream need neither.

During the run a :class:`LogStream` appends the filled rows to ``log.stream`` (raw
little-endian float64, row after row, beside a ``log.stream.json`` header naming the
columns) every few hundred cycles, between cycles so outside their timing. A process that
is killed outright (SIGKILL, a crash) therefore leaves every row up to its last flush on
disk, readable with :func:`read_log`; the page cache holds what was written even when the
process dies, so no ``fsync`` is needed for that (only against a power cut).

The layout is named in one place, :meth:`RunLog.__init__`: every quantity is a *field*, a
named slice of the row (:attr:`RunLog.fields`), and the loop writes by those names
(``row[log.fields["pose"]] = ...``), never by position. Fields and their columns (``j`` an
actuated joint, ``w`` a present branch's wrist):

- ``t``; the cycle's times in microseconds: ``cycle_us`` (the whole cycle), ``read_us`` and
  ``write_us`` (the machine's own read and write: the latch, the A/D and, on the
  simulator, its sensor emulation), ``compute_us`` (everything else: the controller's
  cost, FDS, IDS, safety checks and logging included);
- ``pose`` = ``x, y, phi`` (FDS), ``pose_d`` = ``x_d, y_d, phi_d`` (desired),
  ``pose_true`` = ``x_true, y_true, phi_true`` (simulator ground truth, NaN on hardware);
- per joint ``q_j, qd_j, qdot_j, qdotd_j, tau_j, v_j, q_true_j`` (fields ``q``, ``qd``,
  ``qdot``, ``qdotd``, ``tau``, ``v``, ``q_true``);
- ``f`` = ``fx_w, fy_w`` (measured wrist force, global axes), ``cell`` = ``cell_w_a,
  cell_w_b`` (the two cells, platform frame), ``f_true`` = ``fx_true_w, fy_true_w``;
- ``extras``: the controller's own columns (``Controller.log_fields``).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from rppm_opt.errors import InvalidSettingError, LogDirectoryError, LogFormatError, require

__all__ = [
    "LogStream",
    "RunLog",
    "check_log_dir",
    "nanmax",
    "percentiles",
    "read_log",
    "summarize",
]

STREAM_NAME = "log.stream"


class RunLog:
    """A (capacity x columns) float64 table filled row by row.

    Args:
        robot: gives the actuated joints and the present branches.
        capacity: number of rows to allocate (cycles of the run).
        extras: names of the controller's extra columns.
    """

    def __init__(self, robot, capacity: int, extras: tuple[str, ...] = ()) -> None:
        self.joints = tuple(robot.actuated)
        self.wrists = tuple(f"w{j}" for j in robot.branches)
        cols: list[str] = []
        self.fields: dict[str, slice] = {}

        def field(key: str, names: list[str]) -> None:
            self.fields[key] = slice(len(cols), len(cols) + len(names))
            cols.extend(names)

        for key in ("t", "cycle_us", "compute_us", "read_us", "write_us"):
            field(key, [key])
        field("pose", ["x", "y", "phi"])
        field("pose_d", ["x_d", "y_d", "phi_d"])
        field("pose_true", ["x_true", "y_true", "phi_true"])
        for key in ("q", "qd", "qdot", "qdotd", "tau", "v", "q_true"):
            field(key, [f"{key}_{j}" for j in self.joints])
        field("f", [f"f{a}_{w}" for w in self.wrists for a in "xy"])
        field("cell", [f"cell_{w}_{a}" for w in self.wrists for a in "ab"])
        field("f_true", [f"f{a}_true_{w}" for w in self.wrists for a in "xy"])
        field("extras", list(extras))
        self.columns = tuple(cols)
        #: column index of every single-column field (``"t"``, ``"compute_us"``, ...)
        self.index = {k: s.start for k, s in self.fields.items() if s.stop - s.start == 1}
        self.data = np.full((capacity, len(cols)), np.nan)
        self.rows = 0

    @property
    def groups(self) -> dict[str, slice]:
        """The fields (the earlier name of :attr:`fields`)."""
        return self.fields

    def column(self, name: str) -> np.ndarray:
        """The filled part of one column."""
        return self.data[: self.rows, self.columns.index(name)]

    def block(self, key: str) -> np.ndarray:
        """The filled part of a field (``"q"``, ``"v"``, ``"f"``, ``"pose"``, ...)."""
        return self.data[: self.rows, self.fields[key]]

    def frame(self):
        """The filled rows as a pandas DataFrame.

        Raises:
            MissingExtraError: pandas is not installed (the ``log`` extra).
        """
        pd = require("pandas", "log", "the run log's DataFrame")

        return pd.DataFrame(self.data[: self.rows], columns=list(self.columns))

    def write(self, out_dir: Path | str, summary: dict) -> dict[str, Path]:
        """Write ``log.parquet`` and ``summary.json`` to ``out_dir``; returns the paths."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"log": out / "log.parquet", "summary": out / "summary.json"}
        require("pyarrow", "log", "the run log's Parquet file")
        self.frame().to_parquet(paths["log"], index=False)
        paths["summary"].write_text(json.dumps(summary, indent=2, default=_jsonable))
        return paths

    def write_safely(self, out_dir: Path | str, summary: dict) -> dict[str, Path]:
        """:meth:`write`, and where that fails, to a fresh temporary directory instead.

        A finished run's data are never lost to a write error: the error goes into
        ``summary["log_write_error"]`` (and the fallback directory into
        ``summary["log_dir"]``). Returns the paths written ({} if even the fallback failed;
        the log is then still in memory).
        """
        summary["log_dir"] = str(out_dir)
        try:
            return self.write(out_dir, summary)
        except Exception as exc:
            summary["log_write_error"] = f"{out_dir}: {type(exc).__name__}: {exc}"
        try:
            fallback = tempfile.mkdtemp(prefix="rppm_opt-run-")
            summary["log_dir"] = fallback
            return self.write(fallback, summary)
        except Exception as exc:
            summary["log_write_error"] += f"; fallback: {type(exc).__name__}: {exc}"
            summary["log_dir"] = None
            return {}


def check_log_dir(out_dir: Path | str) -> Path:
    """Create ``out_dir`` and prove it writable, before a run starts.

    Raises:
        LogDirectoryError: the directory cannot be created or written (names the path and
            the operating system's reason).
        MissingExtraError: pandas or pyarrow, which write ``log.parquet`` at the stop, is
            not installed (the ``log`` extra).
    """
    require("pandas", "log", "the run log's Parquet file")
    require("pyarrow", "log", "the run log's Parquet file")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".rppm_opt-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise LogDirectoryError(
            f"log directory {str(out)!r} is not writable: {exc.strerror or exc}"
        ) from exc
    return out


class LogStream:
    """Appends a :class:`RunLog`'s rows to ``out_dir/log.stream`` as the run goes.

    Args:
        log: the run log whose rows are streamed.
        out_dir: the run's directory (checked with :func:`check_log_dir`).
        every: rows per block; :meth:`due` says when a block is complete.

    The header ``log.stream.json`` (column names, dtype, row size) is written at
    :meth:`open`; each :meth:`flush` appends the rows filled since the last one with one
    ``os.write``. :meth:`remove` deletes both files once the final Parquet log is safely on
    disk.
    """

    def __init__(self, log: RunLog, out_dir: Path | str, every: int = 250) -> None:
        if every < 1:
            raise InvalidSettingError(f"every must be a positive number of rows, not {every!r}")
        self.log = log
        self.out = Path(out_dir)
        self.every = int(every)
        self.path = self.out / STREAM_NAME
        self.header = self.out / (STREAM_NAME + ".json")
        self.written = 0
        self.flush_s: list[float] = []
        self._fd: int | None = None

    def open(self) -> None:
        check_log_dir(self.out)
        header = {
            "columns": list(self.log.columns),
            "dtype": "<f8",
            "row_bytes": 8 * len(self.log.columns),
        }
        self.header.write_text(json.dumps(header))
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self.written = 0

    def due(self) -> bool:
        return self._fd is not None and self.log.rows - self.written >= self.every

    def flush(self) -> None:
        """Append every filled row not yet on disk (a no-op when closed or up to date)."""
        if self._fd is None or self.log.rows <= self.written:
            return
        t0 = time.perf_counter()
        rows = self.log.rows
        block = np.ascontiguousarray(self.log.data[self.written : rows], dtype="<f8")
        view = memoryview(block).cast("B")
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
        self.written = rows
        self.flush_s.append(time.perf_counter() - t0)

    def close(self) -> None:
        if self._fd is not None:
            try:
                os.close(self._fd)
            finally:
                self._fd = None

    def remove(self) -> None:
        self.close()
        for p in (self.path, self.header):
            p.unlink(missing_ok=True)


def read_log(out_dir: Path | str):
    """A run's log as a pandas DataFrame: ``log.parquet``, or else what was streamed.

    A run that ended normally, by a safety trip, an exception or a signal it could catch
    leaves ``log.parquet``; one killed outright leaves ``log.stream``, read here up to its
    last whole row.

    Raises:
        LogFormatError: neither file is there, or the stream's header is unreadable or
            lists no columns. (A ``log.parquet`` that pyarrow cannot read raises pyarrow's
            own error.)
        MissingExtraError: pandas (or, for ``log.parquet``, pyarrow) is not installed
            (the ``log`` extra).
    """
    pd = require("pandas", "log", "the run log's DataFrame")

    out = Path(out_dir)
    if (out / "log.parquet").exists():
        require("pyarrow", "log", "the run log's Parquet file")
        return pd.read_parquet(out / "log.parquet")
    stream, header = out / STREAM_NAME, out / (STREAM_NAME + ".json")
    if not stream.exists() or not header.exists():
        raise LogFormatError(f"no run log in {str(out)!r} (neither log.parquet nor {STREAM_NAME})")
    try:
        meta = json.loads(header.read_text())
        columns = list(meta["columns"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise LogFormatError(f"unreadable stream header {str(header)!r}: {exc}") from exc
    if not columns:
        raise LogFormatError(f"the stream header {str(header)!r} lists no columns: {meta!r}")
    raw = stream.read_bytes()
    whole = len(raw) // (8 * len(columns))
    data = np.frombuffer(raw[: whole * 8 * len(columns)], dtype="<f8").reshape(whole, -1)
    return pd.DataFrame(data.copy(), columns=columns)


def _jsonable(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def nanmax(a: np.ndarray, axis=None):
    """Largest finite value (a list along ``axis``); NaN (or ``[]``) when there is none."""
    a = np.asarray(a, dtype=float)
    if a.size == 0 or not np.isfinite(a).any():
        return float("nan") if axis is None else []
    r = np.nanmax(a, axis=axis)
    return float(r) if axis is None else r.tolist()


def percentiles(a: np.ndarray) -> dict[str, float]:
    """``{"p50", "p99", "p99.9", "max"}`` of the finite values of ``a`` (NaN when none)."""
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return dict.fromkeys(("p50", "p99", "p99.9", "max"), float("nan"))
    p50, p99, p999 = np.percentile(a, (50, 99, 99.9)).tolist()
    return {"p50": p50, "p99": p99, "p99.9": p999, "max": float(a.max())}


def summarize(log: RunLog, *, stop_reason: str, stop_detail: str, overruns: int, **extra) -> dict:
    """The run's figures of merit from its log (the thesis's Figures 3.3-3.16 quantities).

    Joint and pose errors are what the loop itself sees (desired vs sensed / FDS); the
    ``true_*`` entries compare the desired values with the simulator's ground truth.
    Wrist force = magnitude of the two cells' reading at a wrist. Cycle times (us, p50 /
    p99 / p99.9 / max): ``cycle_compute_us`` is the controller's cost, everything but the
    machine's own read and write; ``cycle_total_us`` the whole cycle; ``machine_read_us``
    and ``machine_write_us`` the machine's read (on the simulator, its sensor emulation) and
    write.
    """
    e = log.block("qd") - log.block("q")
    pose_e = log.block("pose_d") - log.block("pose")
    true_e = log.block("pose_d") - log.block("pose_true")
    f = log.block("f").reshape(log.rows, len(log.wrists), 2)
    summary = {
        "stop_reason": stop_reason,
        "stop_detail": stop_detail,
        "cycles": int(log.rows),
        "duration_s": nanmax(log.column("t")),
        "max_joint_error_rad": nanmax(np.abs(e)),
        "max_joint_error_by_joint_rad": {
            j: nanmax(np.abs(e[:, k])) for k, j in enumerate(log.joints)
        },
        "max_position_error_m": nanmax(np.hypot(pose_e[:, 0], pose_e[:, 1])),
        "max_x_error_m": nanmax(np.abs(pose_e[:, 0])),
        "max_y_error_m": nanmax(np.abs(pose_e[:, 1])),
        "max_orientation_error_rad": nanmax(np.abs(pose_e[:, 2])),
        "max_wrist_force_n": nanmax(np.hypot(f[..., 0], f[..., 1])),
        "max_cell_force_n": nanmax(np.abs(log.block("cell"))),
        "max_voltage_v": nanmax(np.abs(log.block("v"))),
        "max_torque_nm": nanmax(np.abs(log.block("tau"))),
        "cycle_compute_us": percentiles(log.column("compute_us")),
        "cycle_total_us": percentiles(log.column("cycle_us")),
        "machine_read_us": percentiles(log.column("read_us")),
        "machine_write_us": percentiles(log.column("write_us")),
        "overruns": int(overruns),
        "true_max_joint_error_rad": nanmax(np.abs(log.block("qd") - log.block("q_true"))),
        "true_max_position_error_m": nanmax(np.hypot(true_e[:, 0], true_e[:, 1])),
        "true_max_orientation_error_rad": nanmax(np.abs(true_e[:, 2])),
    }
    summary.update(extra)
    return summary
