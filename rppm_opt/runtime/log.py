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
process dies, so no ``fsync`` is needed for that during the run (the stream is synced once,
when it is closed at the stop). An append that is cut short leaves a prefix of its bytes:
whole rows, then at most one torn row, which :func:`read_log` drops.

Every other file is written atomically (:func:`write_atomically`: a temporary name in the
same directory, ``fsync``, ``os.replace``, the directory synced), so ``log.parquet``,
``summary.json`` and the stream's header are, under their own names, either absent, the
previous version or complete; a kill during the final write leaves at most a stray
``.log.parquet.*.tmp`` beside the intact stream. The stream's header and the Parquet file
carry the run's :attr:`RunLog.run_id`, so :func:`read_log` never takes a ``log.parquet``
left by an earlier run in the same directory for the rows of a later one that was killed.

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

import contextlib
import json
import os
import tempfile
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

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
    "write_atomically",
]

STREAM_NAME = "log.stream"
FINAL_NAME = "log.parquet"
#: key of the run's id in the Parquet file's schema metadata
RUN_ID_KEY = b"rppm_opt.run_id"


def write_atomically(path: Path | str, write: Callable[[BinaryIO], object]) -> Path:
    """Write ``path`` all at once: ``write(f)`` into a temporary file beside it, then rename.

    The temporary file (``.<name>.<random>.tmp`` in the same directory) is flushed and
    ``fsync``-ed, moved over ``path`` with :func:`os.replace` and the directory is synced
    where the platform allows it, so ``path`` is either untouched or complete, whenever the
    process dies. On an error the temporary file is removed and the error propagates.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _sync_dir(path.parent)
    return path


def _sync_dir(directory: Path) -> None:
    """``fsync`` a directory (its entries: a rename); a no-op where that is not possible."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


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
        #: names this run's files: in the stream's header and the Parquet file's metadata
        self.run_id = uuid.uuid4().hex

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
        """Write ``log.parquet`` and ``summary.json`` to ``out_dir``; returns the paths.

        Each file is written with :func:`write_atomically`; the Parquet file has page
        checksums and the run's :attr:`run_id` in its metadata.
        """
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"log": out / FINAL_NAME, "summary": out / "summary.json"}
        pa = require("pyarrow", "log", "the run log's Parquet file")
        pq = require("pyarrow.parquet", "log", "the run log's Parquet file")
        table = pa.Table.from_pandas(self.frame(), preserve_index=False)
        meta = dict(table.schema.metadata or {})
        meta[RUN_ID_KEY] = self.run_id.encode()
        table = table.replace_schema_metadata(meta)
        write_atomically(paths["log"], lambda f: pq.write_table(table, f, write_page_checksum=True))
        text = json.dumps(summary, indent=2, default=_jsonable).encode()
        write_atomically(paths["summary"], lambda f: f.write(text))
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

    The header ``log.stream.json`` (column names, dtype, row size, the log's run id) is
    written atomically at :meth:`open`, after the stream is emptied; each :meth:`flush`
    appends the rows filled since the last one with one ``os.write``. :meth:`close` syncs
    the stream to disk; :meth:`remove` deletes both files once the final Parquet log is
    safely on disk.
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
            "run_id": self.log.run_id,
        }
        self.header.unlink(missing_ok=True)  # never an earlier run's header over these rows
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self.written = 0
        text = json.dumps(header).encode()
        try:
            write_atomically(self.header, lambda f: f.write(text))
        except BaseException:
            self.close()
            raise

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
        """Sync the stream to disk (best effort: the stop path goes on) and close it."""
        if self._fd is not None:
            with contextlib.suppress(OSError):  # what was written is in the page cache
                os.fsync(self._fd)
            try:
                os.close(self._fd)
            finally:
                self._fd = None

    def remove(self) -> None:
        self.close()
        for p in (self.path, self.header):
            p.unlink(missing_ok=True)


def read_log(out_dir: Path | str):
    """A run's log as a pandas DataFrame, from the best complete source in ``out_dir``.

    A run that ended normally, by a safety trip, an exception or a signal it could catch
    leaves ``log.parquet``; one killed outright leaves ``log.stream``, read here up to its
    last whole row. ``log.parquet`` is read when it is complete (it opens and every page
    passes its checksum) and belongs to the run whose stream is beside it (the same run id,
    or, for a file without one, the same columns and at least the stream's rows); otherwise
    the stream is read. The frame says which in its ``attrs``: ``"source"``
    (``"log.parquet"`` or ``"log.stream"``), ``"path"`` (the file read) and, when a
    ``log.parquet`` was passed over, ``"skipped"`` (why).

    Raises:
        LogFormatError: there is no readable source: neither file is there, or the one
            there is unreadable (a partial or corrupt ``log.parquet``, a stream header that
            is unreadable or lists no columns); names the directory or the file.
        MissingExtraError: pandas (or, for ``log.parquet``, pyarrow) is not installed
            (the ``log`` extra).
    """
    pd = require("pandas", "log", "the run log's DataFrame")

    out = Path(out_dir)
    final = out / FINAL_NAME
    stream, header = out / STREAM_NAME, out / (STREAM_NAME + ".json")
    has_final, has_stream = final.exists(), stream.exists() or header.exists()
    if not has_final and not has_stream:
        raise LogFormatError(f"no run log in {str(out)!r} (neither {FINAL_NAME} nor {STREAM_NAME})")
    parquet, run_id, final_error = None, None, None
    if has_final:
        try:
            parquet, run_id = _read_final(final)
        except LogFormatError as exc:
            final_error = exc
    if not has_stream:
        if final_error is not None:
            raise final_error
        return _sourced(parquet, final)
    try:
        streamed, meta = _read_stream(pd, stream, header)
    except LogFormatError as exc:
        if parquet is not None:
            return _sourced(parquet, final)
        if final_error is not None:
            raise LogFormatError(f"{exc}; and {final_error}") from exc
        raise
    if parquet is not None:
        reason = _other_run(parquet, run_id, streamed, meta.get("run_id"))
        if reason is None:
            return _sourced(parquet, final)
        return _sourced(streamed, stream, skipped=reason)
    skipped = None if final_error is None else str(final_error)
    return _sourced(streamed, stream, skipped=skipped)


def _read_final(path: Path):
    """``log.parquet`` as (DataFrame, run id or None), every page checksum verified."""
    pa = require("pyarrow", "log", "the run log's Parquet file")
    pq = require("pyarrow.parquet", "log", "the run log's Parquet file")
    try:
        table = pq.read_table(path, page_checksum_verification=True)
        frame = table.to_pandas()
    except (OSError, ValueError, pa.ArrowException) as exc:
        raise LogFormatError(f"incomplete or corrupt {str(path)!r}: {exc}") from exc
    run_id = (table.schema.metadata or {}).get(RUN_ID_KEY)
    return frame, None if run_id is None else run_id.decode(errors="replace")


def _read_stream(pd, stream: Path, header: Path):
    """``log.stream`` up to its last whole row as (DataFrame, header)."""
    if not stream.exists() or not header.exists():
        missing = stream if not stream.exists() else header
        raise LogFormatError(f"the stream in {str(stream.parent)!r} lacks {missing.name!r}")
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
    return pd.DataFrame(data.copy(), columns=columns), meta


def _other_run(parquet, parquet_id, streamed, stream_id) -> str | None:
    """Why ``log.parquet`` is not the final log of the streamed run (None: it is)."""
    if parquet_id is not None and stream_id is not None and parquet_id != stream_id:
        return f"{FINAL_NAME} is from run {parquet_id!r}, the stream from run {stream_id!r}"
    if list(parquet.columns) != list(streamed.columns):
        return f"{FINAL_NAME} has other columns than the stream"
    if len(parquet) < len(streamed):
        return f"{FINAL_NAME} has {len(parquet)} rows, the stream {len(streamed)}"
    return None


def _sourced(frame, path: Path, skipped: str | None = None):
    frame.attrs["source"] = path.name
    frame.attrs["path"] = str(path)
    if skipped is not None:
        frame.attrs["skipped"] = skipped
    return frame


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
