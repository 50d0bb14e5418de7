"""The replay machine: a logged run's readings through the loop give the logged commands."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import HardwareError, LogFormatError
from rppm_opt.planning.trajectory import start_pose
from rppm_opt.runtime import ControlLoop, HybridController, PIDController, simulate
from rppm_opt.runtime.machines.base import Lifecycle, Machine
from rppm_opt.runtime.machines.replay import ReplayMachine
from rppm_opt.runtime.machines.sim.machine import SimulatedMachine
from rppm_opt.runtime.run import make_trajectory

DURATION = 0.3


def _replayed(robot, run, controller, fused, replay=None):
    """The run's log replayed through a fresh loop: same controller class, trajectory and
    motor law as :func:`simulate` gave the run."""
    start = start_pose(robot)
    replay = replay if replay is not None else ReplayMachine.from_log(run)
    loop = ControlLoop(
        robot, replay, controller, make_trajectory(robot, "thesis", start), duration=DURATION,
        motor=run.machine.motor, start_guess=start, overrun_burst=None, fused=fused,
    )  # fmt: skip
    return loop.run(), replay


@pytest.mark.parametrize("fused", [True, False], ids=["fused", "python"])
@pytest.mark.parametrize(
    ("preset", "controller"),
    [
        ("6bar", PIDController),
        # the hybrid without taring: the loop's activation reading is not logged, and a tare
        # of noisy cells would differ from the one the run took
        ("6bar-1dor", lambda: HybridController(tare=False)),
    ],
    ids=["pid", "hybrid"],
)
def test_replayed_run_commands_the_logged_voltages(preset, controller, fused):
    """A simulated run's log replayed through the loop with the same controller commands the
    voltages the run logged (and that the replay machine received), cycle for cycle; every
    other logged quantity but the timings comes out the same too."""
    robot = ro.RPPM.preset(preset)
    run = simulate(robot, controller(), "thesis", DURATION, seed=4, overrun_burst=None, fused=fused)
    assert run.stop_reason == "completed"
    again, replay = _replayed(robot, run, controller(), fused)
    assert again.stop_reason == "completed"
    logged, replayed = run.log_table, again.log_table
    assert replayed.rows == logged.rows == replay.rows
    np.testing.assert_allclose(replayed.block("v"), logged.block("v"), rtol=0, atol=1e-12)
    np.testing.assert_allclose(replay.commands, logged.block("v"), rtol=0, atol=1e-12)
    for name in logged.columns:
        if not name.endswith("_us"):
            np.testing.assert_allclose(
                replayed.column(name), logged.column(name), rtol=0, atol=1e-12, err_msg=name
            )


def test_replay_from_the_written_log(tmp_path):
    """The log written to disk (Parquet, joints from summary.json) replays the same readings
    as the run's log in memory, and gives the same commands."""
    robot = ro.RPPM.preset("6bar")
    run = simulate(robot, "pid", "thesis", DURATION, seed=1, overrun_burst=None,
                   out_dir=tmp_path)  # fmt: skip
    disk, memory = ReplayMachine.from_dir(tmp_path), ReplayMachine.from_log(run)
    assert disk.joints == memory.joints == tuple(robot.actuated)
    for name in ("t", "q", "cell_forces", "cell_volts"):
        np.testing.assert_array_equal(getattr(disk, name), getattr(memory, name))
    again, _ = _replayed(robot, run, PIDController(), True, replay=disk)
    np.testing.assert_allclose(again.log_table.block("v"), run.log_table.block("v"), atol=1e-12)


def test_cell_volts_are_the_ones_read():
    """The cells' volts taken back through the A/D from the logged forces are the volts the
    simulated machine read, exactly (its cells are read through that A/D)."""
    robot = ro.RPPM.preset("8bar-3dor")
    sim = SimulatedMachine(robot, start_pose(robot), seed=2, external_wrench=(6.0, -4.0, 0.3))
    sim.configure()
    sim.activate()
    readings = []
    for _ in range(20):
        r = sim.read()
        readings.append((r.t, r.q.copy(), r.cell_forces.copy(), r.cell_volts.copy()))
        sim.advance(1e-3)
    t, q, forces, volts = (np.array(x) for x in zip(*readings, strict=True))
    replay = ReplayMachine(robot.actuated, t, q, forces)
    np.testing.assert_array_equal(replay.cell_volts, volts)
    replay.configure()
    replay.activate()
    for k in range(len(t)):
        r = replay.read()
        assert r.t == t[k] and r.safety.first_fault() is None and r.truth is None
        np.testing.assert_array_equal(r.q, q[k])
        np.testing.assert_array_equal(r.cell_forces, forces[k])
        replay.advance(1e-3)


def test_lifecycle_and_the_end_of_the_replay():
    """A replay is a Machine: no write before activate, a clean stop, and a read past its
    last row names how many rows it has."""
    replay = ReplayMachine(("a", "b"), [0.0, 1e-3], [[0.1, 0.2], [0.3, 0.4]], [[1.0, 2.0]] * 2)
    assert isinstance(replay, Machine)
    with pytest.raises(HardwareError, match="unconfigured"):
        replay.write(np.zeros(2))
    replay.configure()
    replay.activate()
    assert replay.amplifiers_enabled
    np.testing.assert_array_equal(replay.write(np.array([20.0, -1.0])), [12.0, -1.0])
    np.testing.assert_array_equal(replay.latch_times(1e-3, 3), [0.0, 1e-3, np.nan])
    replay.advance(1e-3)
    replay.advance(1e-3)
    with pytest.raises(HardwareError, match="has 2 readings"):
        replay.read()
    replay.stop()
    assert replay.state is Lifecycle.STOPPED and not replay.amplifiers_enabled
    assert replay.stop_errors == []
    with pytest.raises(LogFormatError, match="q has shape"):
        ReplayMachine(("a", "b"), [0.0], [[0.1]], [[1.0, 2.0]])


def test_importable_without_mujoco():
    """The replay machine (and the runtime package) imports and replays with MuJoCo
    blocked."""
    code = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "mujoco":
            raise ImportError("blocked")
sys.meta_path.insert(0, Block())
from rppm_opt.runtime.machines.replay import ReplayMachine
r = ReplayMachine(("a",), [0.5], [[0.25]], [[1.0, 2.0]])
r.configure()
print(r.read().q[0], "mujoco" in sys.modules)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["0.25", "False"]
