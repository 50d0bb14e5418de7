"""Fault suite: every way a run can end leaves a named stop, amplifiers off, the log on disk.

Faults are injected into the simulated machine (or the process is signalled) and the run's
directory is read back with :func:`rppm_opt.runtime.log.read_log`, independently of the
in-memory log the run returns.
"""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import LogDirectoryError, LogFormatError
from rppm_opt.planning.trajectory import ThesisTrajectory
from rppm_opt.runtime import Faults, PIDController, simulate, start_pose
from rppm_opt.runtime.log import read_log
from rppm_opt.runtime.loop import ControlLoop
from rppm_opt.runtime.machines.sim.machine import SimulatedMachine
from rppm_opt.runtime.machines.sim.plant import PlantParams

T_FAULT = 0.25
REPO = Path(__file__).resolve().parents[2]


def _on_disk(out: Path, reason: str) -> dict:
    """The summary and log written to ``out`` agree with a stop for ``reason``."""
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] == reason, summary["stop_detail"]
    assert summary["amplifiers_enabled_at_end"] is False
    log = read_log(out)
    assert len(log) == summary["cycles"]
    assert np.allclose(np.diff(log.t), 1e-3)  # no cycle missing up to the stop
    assert not (out / "log.stream").exists()  # the stream gave way to the Parquet log
    return summary


def _loop(robot, out_dir, duration=1.0, faults=None, **options):
    """A loop on the simulated machine built as ``simulate`` builds it, with loop options."""
    start = start_pose(robot)
    plant = PlantParams()
    machine = SimulatedMachine(robot, start, seed=0, plant=plant, faults=faults)
    traj = ThesisTrajectory(start, planar=robot.mechanism != "5bar")
    return ControlLoop(
        robot,
        machine,
        PIDController(),
        traj,
        duration=duration,
        motor=plant.motor,
        start_guess=start,
        out_dir=out_dir,
        **options,
    )


@pytest.mark.parametrize(
    ("faults", "reason"),
    [
        (Faults(estop_at=T_FAULT), "estop"),
        (Faults(amplifier_fault_at=T_FAULT), "amplifier_fault"),
        (Faults(watchdog_at=T_FAULT), "watchdog"),
        (Faults(limit_switch_at=T_FAULT), "limit_switch"),
        (Faults(nan_joint_at=T_FAULT, nan_joint=1), "nonfinite_reading"),
        (Faults(cell_saturate_at=T_FAULT, cell_channel=2), "saturated_reading"),
        (Faults(encoder_jump_at=T_FAULT, encoder_jump_joint=2), "implausible_reading"),
    ],
)
def test_each_injected_fault_leaves_a_named_stop_and_its_log_on_disk(tmp_path, faults, reason):
    """The run stops in the cycle that reads the fault; summary and log are on disk."""
    run = simulate(ro.RPPM.preset("6bar"), duration=1.0, faults=faults, out_dir=tmp_path)
    s = _on_disk(tmp_path, reason)
    assert s["duration_s"] == pytest.approx(T_FAULT, abs=1.5e-3)
    assert not run.machine.plant.amplifiers_on


def test_encoder_jump_is_named_with_its_joint_and_size():
    """A 0.2 rad jump of e2's encoder: implausible_reading names e2, 0.2 rad and the bound
    (twice the no-load output speed of the motor times the period)."""
    robot = ro.RPPM.preset("6bar")
    run = simulate(
        robot, duration=1.0, faults=Faults(encoder_jump_at=T_FAULT, encoder_jump_joint=2)
    )
    detail = run.summary["stop_detail"]
    assert robot.actuated[2] in detail
    jump = float(detail.split("jumped ")[1].split(" rad")[0])
    assert jump == pytest.approx(0.2, abs=3e-3)  # the jump plus one period of motion
    motor = PlantParams().motor
    bound = 2 * 12.0 / (motor.k_emf * 134.0) * 1e-3  # 2 * V / (K_emf N) * period
    assert f"{bound:.3g}" in detail


def test_redundant_sensors_that_disagree_stop_the_run(tmp_path):
    """With the rate check off, a jumped encoder on the redundant 6-bar is still caught:
    the four sensed joints suddenly fit one pose worse (sensor_disagreement); honest
    sensors change that residual by ~3e-5 rad a period, this jump by ~1.5e-2."""
    robot = ro.RPPM.preset("6bar-1dor")
    faults = Faults(encoder_jump_at=T_FAULT, encoder_jump_joint=1, encoder_jump_rad=0.2)
    run = _loop(robot, tmp_path, faults=faults, max_joint_rate=1e6).run()
    assert run.stop_reason == "sensor_disagreement", run.summary["stop_detail"]
    named = run.summary["stop_detail"].split(" disagrees")[0]
    assert named in robot.actuated
    s = _on_disk(tmp_path, "sensor_disagreement")
    assert s["duration_s"] == pytest.approx(T_FAULT, abs=1.5e-3)


def test_consistent_redundant_sensing_does_not_trip():
    """The same redundant layout without a fault runs through the first line out: the
    residual of honest sensors (homing errors of 1.25e-2 rad) stays under its bounds."""
    run = simulate(ro.RPPM.preset("6bar-1dor"), duration=12.0)
    assert run.stop_reason == "completed", run.summary["stop_detail"]


def _reading(q, t=0.0):
    from rppm_opt.runtime.machines.base import SafetyInputs

    class R:
        pass

    r = R()
    r.q, r.t, r.safety = np.asarray(q, float), t, SafetyInputs()
    r.cell_volts = np.zeros(2)
    return r


def test_monitor_rate_bound_is_exact_and_wrap_safe():
    """The rate bound trips just above max_joint_rate * period and not at it; a reading
    crossing +-pi by a small step is motion, not a jump."""
    from rppm_opt.errors import SafetyTripError
    from rppm_opt.models.joint_limits import JointLimits
    from rppm_opt.runtime.safety import SafetyMonitor

    robot = ro.RPPM.preset("6bar")
    mon = SafetyMonitor(
        JointLimits.for_robot(robot), 1e-3, max_joint_rate=4.0, joints=robot.actuated
    )
    mon.check_reading(_reading([np.pi - 1e-3, 0.0, 0.0]))
    mon.check_reading(_reading([-np.pi + 1e-3, 0.0, 0.004 - 1e-9]))  # 2e-3 across +-pi
    with pytest.raises(SafetyTripError, match=r"implausible_reading: e2 .* jumped 0.004"):
        mon.check_reading(_reading([-np.pi + 1e-3, 0.0, 0.008 + 1e-9]))


def test_monitor_residual_bounds_absolute_and_per_period():
    """sensor_disagreement trips above max_disagreement at once, and on a residual that
    changes by more than max_disagreement_rate * period in one period."""
    from rppm_opt.errors import SafetyTripError
    from rppm_opt.models.joint_limits import JointLimits
    from rppm_opt.runtime.safety import SafetyMonitor

    robot = ro.RPPM.preset("6bar-1dor")
    mon = SafetyMonitor(
        JointLimits.for_robot(robot),
        1e-3,
        max_disagreement=0.06,
        max_disagreement_rate=5.0,
        joints=robot.actuated,
    )
    r = np.array([0.01, -0.02, 0.0, 0.01])
    for _ in range(20):  # a drift of 1.9e-3 rad a period (under 5e-3) passes, to 0.058
        r[1] -= 0.0019
        mon.check_consistency(r, 0.0)
    with pytest.raises(SafetyTripError, match=r"e1 disagrees by 0\.0631 rad with"):
        r[1] -= 0.0051  # to 0.0631: over 0.06 by a step under the per-period bound
        mon.check_consistency(r, 0.0)
    mon = SafetyMonitor(JointLimits.for_robot(robot), 1e-3, joints=robot.actuated)
    mon.check_consistency(np.zeros(4), 0.0)
    with pytest.raises(SafetyTripError, match=r"s2 disagrees by 0\.0051 rad more"):
        mon.check_consistency(np.array([0.0, 0.0, 0.0051, 0.0]), 0.001)


def test_a_machine_that_does_not_follow_trips_following_error(tmp_path):
    """Amplifiers that deliver nothing (an open motor lead): once the reference has moved
    0.3 rad from the stalled joints, following_error names the joint."""
    robot = ro.RPPM.preset("6bar")
    loop = _loop(robot, tmp_path, duration=14.0, max_following_error=0.05)
    loop.machine.write = lambda volts: np.zeros_like(volts)  # commands go nowhere
    run = loop.run()
    assert run.stop_reason == "following_error", run.summary["stop_detail"]
    log = read_log(tmp_path)
    e = np.abs(log.filter(like="qd_").to_numpy() - log.filter(regex="^q_[se]").to_numpy())
    assert e[:-1].max() <= 0.05 < e[-1].max()  # trips in the first cycle over the bound


def test_an_unwritable_log_directory_is_refused_before_the_run(tmp_path):
    """A log directory below a regular file cannot exist: LogDirectoryError quotes the
    path before any machine is built or enabled."""
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    with pytest.raises(LogDirectoryError, match="a-file"):
        simulate(ro.RPPM.preset("6bar"), duration=0.1, out_dir=blocker / "run")


def test_a_log_directory_lost_mid_run_falls_back_and_keeps_the_data(tmp_path):
    """The directory is replaced by a file during the run: the finished run is written to
    a fresh fallback directory, the summary says so, and every cycle is there."""
    out = tmp_path / "run"

    def progress(k, n):
        if k == 250:
            for p in out.iterdir():
                p.unlink()
            out.rmdir()
            out.write_text("the disk went away")

    run = simulate(ro.RPPM.preset("6bar"), duration=0.6, out_dir=out, progress=progress)
    s = run.summary
    assert s["stop_reason"] == "completed"
    assert str(out) in s["log_write_error"]
    fallback = Path(s["log_dir"])
    assert fallback != out and fallback.is_dir()
    log = read_log(fallback)
    assert len(log) == 601
    assert np.allclose(log.t, np.arange(601) * 1e-3)


def test_sigterm_in_process_takes_the_stop_path(tmp_path):
    """SIGTERM raised in the middle of the cycles: a 'terminated' stop, amplifiers off."""

    def progress(k, n):
        if k == 500:
            os.kill(os.getpid(), signal.SIGTERM)

    run = simulate(ro.RPPM.preset("6bar"), duration=2.0, out_dir=tmp_path, progress=progress)
    assert "SIGTERM" in run.summary["stop_detail"]
    _on_disk(tmp_path, "terminated")
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # handler restored


def test_a_signal_during_the_stop_path_waits_for_the_log(tmp_path):
    """A SIGTERM that arrives while the run is being summarised does not interrupt the
    writing of the log; the summary records that it was held."""

    class Summarising(PIDController):
        def run_summary(self, log):
            os.kill(os.getpid(), signal.SIGTERM)
            return {}

    run = simulate(ro.RPPM.preset("6bar"), Summarising(), duration=0.3, out_dir=tmp_path)
    assert run.summary["signals_held_during_stop"] == ["SIGTERM"]
    assert _on_disk(tmp_path, "completed")["signals_held_during_stop"] == ["SIGTERM"]


_CHILD = textwrap.dedent(
    """
    import sys
    import rppm_opt as ro
    from rppm_opt.runtime import simulate
    simulate(ro.RPPM.preset("6bar"), duration=60.0, out_dir=sys.argv[1])
    """
)


def _child_streaming(out: Path, rows: int) -> subprocess.Popen:
    """A child process running a 60 s simulated run, once ``rows`` rows are streamed."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(out)], env=env)
    stream, header = out / "log.stream", out / "log.stream.json"
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline:
        if header.exists() and stream.exists():
            row_bytes = json.loads(header.read_text())["row_bytes"]
            if stream.stat().st_size >= rows * row_bytes:
                return proc
        if proc.poll() is not None:
            pytest.fail(f"child exited early with {proc.returncode}")
        time.sleep(0.05)
    proc.kill()
    pytest.fail("child never streamed its log")


def test_sigterm_subprocess_writes_a_named_stop_and_the_whole_log(tmp_path):
    """A run in another process, sent SIGTERM: it exits normally, with 'terminated' in its
    summary, amplifiers off and every cycle in log.parquet."""
    proc = _child_streaming(tmp_path, 1000)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=180) == 0
    s = _on_disk(tmp_path, "terminated")
    assert s["cycles"] >= 1000


def test_sigkill_subprocess_leaves_every_block_up_to_its_last_flush(tmp_path):
    """A run in another process, killed outright: the stream on disk holds whole blocks of
    250 cycles, contiguous from t = 0, with finite commands."""
    proc = _child_streaming(tmp_path, 1000)
    proc.kill()
    proc.wait(timeout=180)
    assert not (tmp_path / "log.parquet").exists()
    log = read_log(tmp_path)
    assert len(log) >= 1000 and len(log) % 250 == 0
    assert np.allclose(log.t, np.arange(len(log)) * 1e-3)
    assert np.isfinite(log.v_e1).all()


def test_reading_an_empty_directory_is_a_named_error(tmp_path):
    """No log.parquet and no stream: LogFormatError names the directory."""
    with pytest.raises(LogFormatError, match=str(tmp_path.name)):
        read_log(tmp_path)
