"""The run's files: written atomically, and read back from the best complete source.

The kill-during-write cases run a short simulated run in a child process whose Parquet
writer and renames are stepped from here: the child reports each chunk it has written (and
each file it has renamed into place) and waits; the test answers, or SIGKILLs it at the
chosen step. The rows read back are compared with an unkilled run of the same seed, read
straight from its Parquet file.
"""

import json
import os
import signal
import subprocess
import sys
import textwrap
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import LogFormatError, RPPMError
from rppm_opt.runtime import simulate
from rppm_opt.runtime.log import LogStream, RunLog, read_log, write_atomically

pq = pytest.importorskip("pyarrow.parquet")

REPO = Path(__file__).resolve().parents[2]
DURATION = 0.6  # 601 cycles: two blocks streamed during the run, the rest at the stop
#: measured wall-clock times: they differ from run to run, every other column is the seed's
TIMES = ("cycle_us", "compute_us", "read_us", "write_us")

_CHILD = textwrap.dedent(
    """
    import os
    import sys

    import pyarrow.parquet as pq

    import rppm_opt as ro
    from rppm_opt.runtime import simulate


    def step(event):
        print("@@" + event, flush=True)
        sys.stdin.readline()


    class Stepped:
        def __init__(self, f):
            self.f = f
            self.n = 0

        def write(self, data):
            n = self.f.write(data)
            self.f.flush()  # in the file before the parent may kill
            step(f"chunk {self.n}")
            self.n += 1
            return n

        def __getattr__(self, name):
            return getattr(self.f, name)


    write_table, replace = pq.write_table, os.replace


    def stepped_write_table(table, where, **kw):
        step(f"start {table.num_rows}")
        write_table(table, Stepped(where), **kw)
        step("written")


    def stepped_replace(src, dst):
        replace(src, dst)
        step("replaced " + os.path.basename(dst))


    pq.write_table, os.replace = stepped_write_table, stepped_replace
    run = simulate(ro.RPPM.preset("6bar"), duration=float(sys.argv[2]), out_dir=sys.argv[1])
    step("done " + run.stop_reason)
    """
)


def _stepped_child(out: Path, kill_at: str | None = None) -> list[str]:
    """Run the child to its end, or SIGKILL it once it reports ``kill_at``; its events."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(out), str(DURATION)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    events = []
    try:
        for line in proc.stdout:
            if not line.startswith("@@"):
                continue
            events.append(line[2:].strip())
            if events[-1] == kill_at:
                proc.kill()
                assert proc.wait(timeout=60) == -signal.SIGKILL
                return events
            proc.stdin.write("\n")
            proc.stdin.flush()
        assert proc.wait(timeout=60) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdin.close()
        proc.stdout.close()
    assert kill_at is None, f"the child never reported {kill_at!r}: {events}"
    return events


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An unkilled stepped run: its events, and its log read straight from Parquet."""
    out = tmp_path_factory.mktemp("reference")
    events = _stepped_child(out)
    assert events[-1] == "done completed"
    frame = pq.read_table(out / "log.parquet").to_pandas()
    assert not (out / "log.stream").exists()
    return events, frame


# where the kill lands: a fraction of the Parquet file's chunks, or a named step
KILLS = {
    "before the final write": ("start", "log.stream"),
    "after its first chunk": (0.0, "log.stream"),
    "after its second chunk": ("second", "log.stream"),
    "a quarter through": (0.25, "log.stream"),
    "half through": (0.5, "log.stream"),
    "three quarters through": (0.75, "log.stream"),
    "after its last chunk": (1.0, "log.stream"),
    "written, not yet renamed": ("written", "log.stream"),
    "renamed, before summary.json": ("replaced log.parquet", "log.parquet"),
    "after summary.json, stream not removed": ("replaced summary.json", "log.parquet"),
}


def _event(where, events: list[str]) -> str:
    chunks = [e for e in events if e.startswith("chunk ")]
    if where == "start":
        return next(e for e in events if e.startswith("start "))
    if where == "second":
        return chunks[1]
    if isinstance(where, float):
        return chunks[round(where * (len(chunks) - 1))]
    return where


KILL_TEST = "test_a_kill_during_the_final_write_loses_no_flushed_row"


@pytest.fixture(scope="module")
def killed(request, reference, tmp_path_factory):
    """The selected kill cases' children, two at a time (each child waits for this process
    at every step, so where it is killed does not depend on what runs beside it): case ->
    (its folder, its events, or what went wrong driving it)."""
    ref_events, _ = reference
    selected = {
        item.callspec.params["case"]
        for item in request.session.items
        if getattr(item, "originalname", None) == KILL_TEST and item.path == request.path
    }

    def one(case):
        out = tmp_path_factory.mktemp("killed")
        try:
            return out, _stepped_child(out, _event(KILLS[case][0], ref_events))
        except Exception as exc:  # the case's test raises it
            return out, exc

    cases = [c for c in KILLS if c in selected]
    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip(cases, pool.map(one, cases), strict=True))


@pytest.mark.parametrize("case", list(KILLS))
def test_a_kill_during_the_final_write_loses_no_flushed_row(killed, reference, case):
    """SIGKILL at each step of writing log.parquet: read_log gives every row the run had
    flushed (all of them: the stream is brought up to date before the final write), with
    the unkilled run's values, and says whether they came from the stream or the final
    file; until the rename, no partial log.parquet is there under its name."""
    _, ref = reference
    source = KILLS[case][1]
    tmp_path, events = killed[case]
    if isinstance(events, Exception):
        raise events
    rows = int(next(e for e in events if e.startswith("start ")).split()[1])
    assert rows == len(ref) == round(DURATION * 1e3) + 1

    log = read_log(tmp_path)
    assert log.attrs["source"] == source
    assert log.attrs["path"] == str(tmp_path / source)
    assert list(log.columns) == list(ref.columns)
    assert len(log) == rows
    same = [c for c in ref.columns if c not in TIMES]
    np.testing.assert_array_equal(log[same].to_numpy(), ref[same].to_numpy())
    assert np.isfinite(log[list(TIMES)].to_numpy()).all()
    if source == "log.stream":
        assert not (tmp_path / "log.parquet").exists()
        assert not (tmp_path / "summary.json").exists()
    else:
        assert len(pq.read_table(tmp_path / "log.parquet")) == rows


def test_the_stepped_child_writes_what_a_plain_run_writes(tmp_path, reference):
    """The reference is an ordinary run: the same rows as one in this process."""
    _, ref = reference
    run = simulate(ro.RPPM.preset("6bar"), duration=DURATION, out_dir=tmp_path)
    log = read_log(tmp_path)
    assert log.attrs["source"] == "log.parquet" and "skipped" not in log.attrs
    np.testing.assert_array_equal(log.to_numpy(), run.log_table.data[: run.log_table.rows])
    same = [c for c in ref.columns if c not in TIMES]
    np.testing.assert_array_equal(log[same].to_numpy(), ref[same].to_numpy())
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["cycles"] == len(ref)
    assert not list(tmp_path.glob(".*.tmp"))


# -- the files, one at a time ------------------------------------------------------------


def test_write_atomically_leaves_the_old_file_when_the_writer_fails(tmp_path):
    """A writer that fails half way: the error propagates, the previous file is intact,
    no temporary file is left."""
    path = tmp_path / "summary.json"
    write_atomically(path, lambda f: f.write(b"old"))

    class DiskFull(OSError):
        pass

    def half(f):
        f.write(b"new, but only ha")
        raise DiskFull("no space left")

    with pytest.raises(DiskFull):
        write_atomically(path, half)
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def _streamed(out: Path, rows: int, *, every: int = 100, final: bool = False):
    """A RunLog of ``rows`` rows (row k: k + column / 100), streamed as a run streams it;
    with ``final``, written at the stop as well (stream not removed: a kill just after)."""
    log = RunLog(ro.RPPM.preset("6bar"), rows)
    stream = LogStream(log, out, every)
    stream.open()
    values = np.arange(rows)[:, None] + np.arange(len(log.columns))[None, :] / 100
    for k in range(rows):
        log.data[k] = values[k]
        log.rows = k + 1
        if stream.due():
            stream.flush()
    if final:
        stream.flush()
        stream.close()
        log.write(out, {"cycles": rows})
    return log, stream, values


def test_a_truncated_final_file_beside_the_stream_is_read_from_the_stream(tmp_path):
    """A partial log.parquet (half its bytes) beside a whole stream: the stream is read,
    and the frame says the final file was passed over and why."""
    _, _, values = _streamed(tmp_path, 300, final=True)
    final = tmp_path / "log.parquet"
    final.write_bytes(final.read_bytes()[: final.stat().st_size // 2])
    log = read_log(tmp_path)
    assert log.attrs["source"] == "log.stream"
    assert "incomplete or corrupt" in log.attrs["skipped"]
    np.testing.assert_array_equal(log.to_numpy(), values)


def test_a_corrupt_final_file_beside_the_stream_is_read_from_the_stream(tmp_path):
    """One flipped byte in the payload of a page of log.parquet fails the page's checksum:
    the stream is read instead."""
    _, _, values = _streamed(tmp_path, 300, final=True)
    final = tmp_path / "log.parquet"
    raw = bytearray(final.read_bytes())
    chunk = pq.ParquetFile(final).metadata.row_group(0).column(0)
    start = chunk.dictionary_page_offset or chunk.data_page_offset
    raw[start + chunk.total_compressed_size - 2] ^= 0xFF  # in the last page's payload
    final.write_bytes(bytes(raw))
    log = read_log(tmp_path)
    assert log.attrs["source"] == "log.stream"
    assert "incomplete or corrupt" in log.attrs["skipped"]
    np.testing.assert_array_equal(log.to_numpy(), values)


def test_a_corrupt_final_file_alone_is_a_named_error(tmp_path):
    """A truncated log.parquet with no stream: LogFormatError quotes the file."""
    _, stream, _ = _streamed(tmp_path, 300, final=True)
    stream.remove()
    final = tmp_path / "log.parquet"
    final.write_bytes(final.read_bytes()[:100])
    with pytest.raises(LogFormatError, match="incomplete or corrupt") as info:
        read_log(tmp_path)
    assert isinstance(info.value, RPPMError)
    assert repr(str(final)) in str(info.value)


def test_an_earlier_runs_final_file_is_not_taken_for_a_killed_runs_rows(tmp_path):
    """A complete log.parquet of an earlier run, then a later run in the same directory
    killed after streaming 200 rows: its stream is read, not the earlier file."""
    _streamed(tmp_path, 500, final=True)[1].remove()
    later, _, values = _streamed(tmp_path, 250)  # 200 flushed, 50 never on disk
    log = read_log(tmp_path)
    assert log.attrs["source"] == "log.stream"
    assert later.run_id in log.attrs["skipped"]
    np.testing.assert_array_equal(log.to_numpy(), values[:200])


def test_the_final_file_of_the_same_run_is_preferred_to_its_stream(tmp_path):
    """Killed after log.parquet was renamed into place, before the stream was removed:
    the final file is read (the same run id)."""
    _, _, values = _streamed(tmp_path, 250, final=True)
    assert (tmp_path / "log.stream").exists()
    log = read_log(tmp_path)
    assert log.attrs["source"] == "log.parquet" and "skipped" not in log.attrs
    np.testing.assert_array_equal(log.to_numpy(), values)


def test_a_torn_last_row_of_the_stream_is_dropped(tmp_path):
    """An append cut short inside a row: every whole row is read, the torn one dropped."""
    log, stream, values = _streamed(tmp_path, 200)
    stream.close()
    with open(tmp_path / "log.stream", "ab") as f:
        f.write(np.full(len(log.columns), 7.0).tobytes()[:-3])
    back = read_log(tmp_path)
    assert back.attrs["source"] == "log.stream"
    np.testing.assert_array_equal(back.to_numpy(), values)


def test_a_stream_without_its_header_is_a_named_error(tmp_path):
    """log.stream with no log.stream.json: LogFormatError names the missing header."""
    _, stream, _ = _streamed(tmp_path, 200)
    stream.close()
    (tmp_path / "log.stream.json").unlink()
    with pytest.raises(LogFormatError, match=r"'log\.stream\.json'") as info:
        read_log(tmp_path)
    assert isinstance(info.value, RPPMError)
    assert repr(str(tmp_path)) in str(info.value)


def test_the_stream_header_is_replaced_whole_and_names_the_run(tmp_path):
    """The header is written by rename (no temporary file left) and carries the run id;
    a new stream in the same directory replaces an earlier run's header."""
    first, stream, _ = _streamed(tmp_path, 10)
    stream.close()
    second, stream, _ = _streamed(tmp_path, 10)
    stream.close()
    header = json.loads((tmp_path / "log.stream.json").read_text())
    assert header["run_id"] == second.run_id != first.run_id
    assert not list(tmp_path.glob(".*.tmp"))
