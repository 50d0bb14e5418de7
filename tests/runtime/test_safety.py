"""Every safety trip and exception stops the run at once, names its cause, keeps the log."""

import time

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import HardwareError
from rppm_opt.models import BlockedInterval
from rppm_opt.runtime import (
    Command,
    Faults,
    JointLimits,
    PIDController,
    simulate,
)
from rppm_opt.runtime.machines.base import Lifecycle

T_FAULT = 0.25


def _check_stopped(run, reason, t_stop=None):
    s = run.summary
    assert s["stop_reason"] == reason, s["stop_detail"]
    assert not run.machine.amplifiers_enabled
    assert not run.machine.plant.amplifiers_on
    assert run.machine.state is Lifecycle.STOPPED
    log = run.log
    t = log.t.to_numpy()
    assert len(log) == s["cycles"]
    assert np.allclose(np.diff(t), 1e-3)  # every cycle up to the stop, none missing
    assert np.isfinite(log.v_e1[:-1]).all()  # every cycle before the trip was commanded
    if t_stop is not None:
        assert t[-1] == pytest.approx(t_stop, abs=1.5e-3)
    return log


@pytest.mark.parametrize(
    ("faults", "reason"),
    [
        (Faults(estop_at=T_FAULT), "estop"),
        (Faults(amplifier_fault_at=T_FAULT), "amplifier_fault"),
        (Faults(watchdog_at=T_FAULT), "watchdog"),
        (Faults(limit_switch_at=T_FAULT), "limit_switch"),
        (Faults(nan_joint_at=T_FAULT, nan_joint=1), "nonfinite_reading"),
        (Faults(cell_saturate_at=T_FAULT, cell_channel=2), "saturated_reading"),
    ],
)
def test_injected_fault_trips_at_its_time(faults, reason):
    """A fault injected at 0.25 s ends the run in the cycle that reads it, amplifiers off."""
    run = simulate(ro.RPPM.preset("6bar"), duration=1.0, faults=faults)
    log = _check_stopped(run, reason, T_FAULT)
    assert np.isnan(log.v_e1.iloc[-1])  # the tripping cycle wrote nothing


def test_joint_limit_trips_when_the_trajectory_leaves_the_travel():
    """Narrow s2's travel to just around its start: the first line out trips joint_limit
    where the IDS of the sensed pose leaves the arc."""
    robot = ro.RPPM.preset("6bar")
    q0 = robot.ik(ro.runtime.start_pose(robot))["s2"]
    # allowed: q0 +- 0.02 rad, i.e. everything else blocked
    limits = JointLimits.for_robot(robot).with_interval(
        "s2", BlockedInterval(q0 + np.pi, 2 * np.pi - 0.04)
    )
    run = simulate(robot, duration=12.0, limits=limits)
    log = _check_stopped(run, "joint_limit")
    assert "s2" in run.summary["stop_detail"]
    assert np.abs(log.q_s2.iloc[:-1] - q0).max() <= 0.02 + 1e-9
    assert abs(log.q_s2.iloc[-1] - q0) > 0.02
    assert 8.0 < log.t.iloc[-1] < 10.0  # during the first line out, not before it


class _Raising(PIDController):
    def __init__(self, at_cycle, exc):
        super().__init__()
        self.at_cycle, self.exc, self.calls = at_cycle, exc, 0

    def compute(self, state, desired) -> Command:
        self.calls += 1
        if self.calls > self.at_cycle:
            raise self.exc
        return super().compute(state, desired)


def test_exception_in_the_controller_takes_the_stop_path():
    """A controller that raises at cycle 120: stop_reason 'exception', log of 121 cycles."""
    run = simulate(ro.RPPM.preset("6bar"), _Raising(120, ZeroDivisionError("boom")), duration=1)
    _check_stopped(run, "exception")
    assert run.summary["cycles"] == 121
    assert "ZeroDivisionError" in run.summary["stop_detail"]
    assert isinstance(run.error, ZeroDivisionError)


def test_ctrl_c_takes_the_stop_path():
    """KeyboardInterrupt mid-run stops the machine and keeps the log (reason 'interrupted')."""
    run = simulate(ro.RPPM.preset("6bar"), _Raising(50, KeyboardInterrupt()), duration=1)
    _check_stopped(run, "interrupted")
    assert run.summary["cycles"] == 51


class _Slow(PIDController):
    """Sleeps 3 ms (three periods) in every cycle from cycle 100 on."""

    def __init__(self):
        super().__init__()
        self.calls = 0

    def compute(self, state, desired) -> Command:
        self.calls += 1
        if self.calls > 100:
            time.sleep(3e-3)
        return super().compute(state, desired)


def test_overrun_burst_trips():
    """Cycles that each take >= 3 ms: the burst of 5 consecutive overruns trips 'overrun'."""
    run = simulate(ro.RPPM.preset("6bar"), _Slow(), duration=1.0, overrun_burst=5)
    log = _check_stopped(run, "overrun")
    assert run.summary["cycles"] <= 105  # sleep() can only make cycles longer
    assert (log.compute_us.iloc[100:] > 3000).all()
    assert run.summary["overruns"] >= 5


def test_write_needs_an_active_machine_and_stop_never_raises():
    """write() before activate() raises; stop() survives a board that raises."""
    robot = ro.RPPM.preset("6bar")
    m = ro.runtime.SimulatedMachine(robot, ro.runtime.start_pose(robot))
    m.configure()
    with pytest.raises(HardwareError):
        m.write(np.zeros(3))
    m.activate()
    assert m.amplifiers_enabled

    def broken(volts):
        raise OSError("board 0 not answering")

    m.boards[0].command = broken
    m.stop()
    assert not m.amplifiers_enabled
    assert m.state is Lifecycle.STOPPED
    assert any("board 0" in e for e in m.stop_errors)
