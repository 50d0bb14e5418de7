"""Shared fixtures: the thesis pose, random well-conditioned poses of any robot, and the
long child processes (documentation build, notebook run) started early, beside the tests."""

from __future__ import annotations

import contextlib
import gc
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import SingularPoseError, UnreachablePoseError

THESIS_POSE = ro.Pose(0.25, 0.18, -np.pi / 12)


def random_poses(
    robot: ro.RPPM, n: int, seed: int = 0, min_sine: float = 0.15, min_inv_cond: float = 0.02
) -> list[ro.Pose]:
    """``n`` random reachable poses of ``robot`` away from singularities (rejection sampling)."""
    rng = np.random.default_rng(seed)
    out: list[ro.Pose] = []
    for _ in range(200 * n):
        x, y = rng.uniform(0.0, 0.5), rng.uniform(-0.1, 0.45)
        phi = rng.uniform(-np.pi / 2, np.pi / 2) if robot.mechanism != "5bar" else 0.0
        pose = ro.Pose(x, y, phi)
        try:
            c = robot.conditioning(pose)
            robot.wrench_matrix(pose)
        except (UnreachablePoseError, SingularPoseError):
            continue
        if c.branch_sine > min_sine and c.inverse_condition > min_inv_cond:
            out.append(pose)
            if len(out) == n:
                return out
    raise RuntimeError(f"could not sample {n} poses for {robot!r}")


@pytest.fixture(scope="session")
def thesis_robot() -> ro.RPPM:
    return ro.RPPM.thesis()


@pytest.fixture(scope="session")
def thesis_pose() -> ro.Pose:
    return THESIS_POSE


# ------------------------------------------------------------------ work started early
#
# The documentation build (tests/test_docs.py) and the default notebook's run
# (tests/test_notebooks.py) are each a child process that a test only waits for. They are
# started as soon as collection ends, one after the other in a background thread, niced, so
# that they run on the core the single-threaded test process leaves idle instead of after
# everything before them; the tests that need them wait for them and check exactly what they
# checked before. Only the work of the selected tests is started.

ROOT = Path(__file__).resolve().parent.parent
_NOTEBOOK_RUNNER = """
import json, sys
import nbclient, nbformat
path, out = sys.argv[1], sys.argv[2]
nb = nbformat.read(path, as_version=4)
nbclient.NotebookClient(
    nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": sys.argv[3]}}
).execute()
outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
with open(out, "w") as f:
    json.dump(outputs, f)
"""


@dataclass
class Job:
    """A child process started early: its command, and where its output goes."""

    key: str
    argv: list[str] = field(repr=False)
    out: Path
    done: threading.Event = field(default_factory=threading.Event, repr=False)
    returncode: int | None = None
    stderr: str = field(default="", repr=False)

    def result(self, timeout: float = 900.0) -> Job:
        """Wait for the child (started or queued) to end; the job, with its return code."""
        if not self.done.wait(timeout):
            raise TimeoutError(f"background job {self.key!r} did not end in {timeout} s")
        return self


def _jobs_for(items, folder: Path) -> dict[str, Job]:
    jobs: dict[str, Job] = {}
    for item in items:
        if item.path.name == "test_docs.py" and "docs" not in jobs:
            out = folder / "html"
            argv = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                    str(ROOT / "docs"), str(out)]  # fmt: skip
            jobs["docs"] = Job("docs", argv, out)
        params = getattr(getattr(item, "callspec", None), "params", {})
        notebook = params.get("name") if item.path.name == "test_notebooks.py" else None
        if notebook and notebook not in jobs:
            nb = ROOT / "notebooks" / notebook
            out = folder / f"{notebook}.json"
            argv = [sys.executable, "-c", _NOTEBOOK_RUNNER, str(nb), str(out), str(nb.parent)]
            jobs[notebook] = Job(notebook, argv, out)
    return jobs


def _run_jobs(jobs: list[Job], stop: threading.Event, procs: list) -> None:
    nice = [shutil.which("nice"), "-n", "10"] if shutil.which("nice") else []
    for job in jobs:
        if stop.is_set():
            job.returncode, job.stderr = -1, "not run: the session ended first"
            job.done.set()
            continue
        try:
            with tempfile.TemporaryFile("w+") as err:
                proc = subprocess.Popen(  # its own group: a notebook's kernel goes with it
                    nice + job.argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err,
                    start_new_session=True,
                )  # fmt: skip
                procs.append(proc)
                job.returncode = proc.wait()
                err.seek(0)
                job.stderr = err.read()
        except OSError as exc:  # the test that waits reports it
            job.returncode, job.stderr = -1, f"could not start {job.argv[:3]}: {exc}"
        job.done.set()


def _freeze_the_heap() -> None:
    """Collect, then move every object alive into the collector's permanent generation.

    What the session imported, collected and keeps in its fixtures lives on; out of the
    collector's sight, the full collection that each control loop makes before its cycles
    (runtime/loop.py) scans only what the current test module made, not the whole suite's
    heap (half a second a run otherwise, most of some simulation tests' time). Nothing is
    lost: a frozen object is still freed by reference counting, and only cycles already
    unreachable when frozen are kept, and there are none just after a collection."""
    gc.collect()
    gc.freeze()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    done = yield
    if nextitem is None or nextitem.path != item.path:  # a module's fixtures are torn down
        _freeze_the_heap()
    return done


def pytest_collection_finish(session) -> None:
    if session.config.option.collectonly:
        return
    _freeze_the_heap()
    folder = Path(tempfile.mkdtemp(prefix="rppm-opt-tests-"))
    jobs = _jobs_for(session.items, folder)
    if not jobs:
        folder.rmdir()
        return
    stop, procs = threading.Event(), []
    thread = threading.Thread(target=_run_jobs, args=(list(jobs.values()), stop, procs))
    thread.daemon = True
    session.config.stash[_BACKGROUND] = (jobs, folder, thread, stop, procs)
    thread.start()


def pytest_sessionfinish(session) -> None:
    started = session.config.stash.get(_BACKGROUND, None)
    if started is None:
        return
    _, folder, thread, stop, procs = started
    stop.set()
    for proc in procs:
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):  # it may end meanwhile
                os.killpg(proc.pid, signal.SIGKILL)
    thread.join(timeout=60)
    shutil.rmtree(folder, ignore_errors=True)


_BACKGROUND = pytest.StashKey[tuple]()


@pytest.fixture(scope="session")
def background(request):
    """``background(key)``: the job of that key (``"docs"`` or a notebook's file name),
    once its child has ended."""
    started = request.config.stash.get(_BACKGROUND, None)
    jobs = started[0] if started else {}

    def get(key: str) -> Job:
        if key not in jobs:
            raise LookupError(f"no background job {key!r} was started for this session")
        return jobs[key].result()

    return get
