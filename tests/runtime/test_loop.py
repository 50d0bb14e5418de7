"""The control loop with PID on the simulated machine: tracking, every layout, the log."""

import json

import numpy as np
import pandas as pd
import pytest

import rppm_opt as ro
from rppm_opt.runtime import (
    THESIS_PID,
    DCMotor,
    MotorLaw,
    PlantParams,
    SensorParams,
    WaypointTrajectory,
    simulate,
    start_pose,
)

# The ideal machine (rigid gears, light friction, no cell lag or latency): the tests below
# check the loop against exact relations and the pre-calibration figures.
IDEAL = {"plant": PlantParams.ideal(), "sensors": SensorParams.uncalibrated()}

LAYOUTS = ["8bar-3dor", "8bar-a", "6bar-1dor", "6bar", "5bar-2dor", "5bar"]


def _out_and_back(robot):
    s = start_pose(robot)
    far = ro.Pose(s.x - 0.02, s.y - 0.015, s.phi + (0.05 if robot.mechanism != "5bar" else 0))
    return WaypointTrajectory([s, far, s], [0.2, 1.2, 2.2])


@pytest.fixture(scope="module")
def thesis_start():
    """The thesis layout (6-bar, e1 s2 e2) over the pause and the first 225 deg line out."""
    return simulate(ro.RPPM.preset("6bar"), duration=10.5, seed=1, **IDEAL)


def test_thesis_layout_tracks_within_the_thesis_joint_error(thesis_start):
    """PID keeps every joint within the thesis's 0.025 rad while the platform moves 14 cm."""
    s = thesis_start.summary
    assert s["stop_reason"] == "completed"
    assert s["cycles"] == 10501
    assert s["max_joint_error_rad"] <= THESIS_PID["max_joint_error_rad"]
    log = thesis_start.log
    moved = np.hypot(log.x_d - log.x_d[0], log.y_d - log.y_d[0]).max()
    assert moved == pytest.approx(0.11 * 4 / np.pi, rel=1e-3)


def test_voltages_follow_the_motor_law(thesis_start):
    """Logged voltages are N K_emf qdot_d + R/(N K_T) tau_cmd (thesis motor law)."""
    log = thesis_start.log
    law = MotorLaw.of(DCMotor.regular())
    for j in ("e1", "s2", "e2"):
        v = law.voltage(log[f"qdotd_{j}"], log[f"tau_{j}"])
        assert np.allclose(log[f"v_{j}"], v, atol=1e-9)
    # back-EMF dominates while moving: voltage sign follows the joint rate at peak speed
    k = int(np.argmax(np.abs(log.qdotd_s2)))
    assert np.sign(log.v_s2[k]) == np.sign(log.qdotd_s2[k])


def test_fds_pose_matches_the_simulator_within_the_homing_error(thesis_start):
    """The loop's FDS pose is the true pose up to what +-1.25e-2 rad homing errors allow."""
    log = thesis_start.log
    err = np.hypot(log.x - log.x_true, log.y - log.y_true)
    # 1.25e-2 rad on a 0.2 m link moves a wrist by 2.5 mm; allow the two links and the
    # lever of the passive branch
    assert err.max() < 4 * 0.2 * 1.25e-2
    assert np.abs(log.phi - log.phi_true).max() < 0.06


@pytest.mark.parametrize("name", LAYOUTS)
def test_every_mechanism_runs_by_configuration(name, tmp_path):
    """5-, 6- and 8-bar, redundant and not: the same loop tracks an out-and-back motion
    (on the ideal machine: the bound is the thesis PID figure, a loop check here)."""
    robot = ro.RPPM.preset(name)
    traj = _out_and_back(robot)
    run = simulate(robot, trajectory=traj, duration=2.6, out_dir=tmp_path, **IDEAL)
    s = run.summary
    assert s["stop_reason"] == "completed", s["stop_detail"]
    assert s["max_joint_error_rad"] <= 0.025
    last = run.log.iloc[-1]
    goal = traj.sample(2.6)
    assert np.hypot(last.x - goal[0], last.y - goal[1]) < 1e-3
    mid = run.log.iloc[1200]  # at the far waypoint
    assert np.hypot(mid.x - (goal[0] - 0.02), mid.y - (goal[1] - 0.015)) < 2e-3
    # the files hold the same cycles as the summary
    df = pd.read_parquet(run.paths["log"])
    assert len(df) == s["cycles"] == 2601
    assert json.loads(run.paths["summary"].read_text())["cycles"] == 2601


def test_runs_are_deterministic_under_a_seed():
    """Two runs with the same seed give identical logs; another seed differs."""
    robot = ro.RPPM.preset("6bar")
    a = simulate(robot, trajectory="hold", duration=0.3, seed=5).log
    b = simulate(robot, trajectory="hold", duration=0.3, seed=5).log
    c = simulate(robot, trajectory="hold", duration=0.3, seed=6).log
    cols = [k for k in a.columns if k != "compute_us"]
    pd.testing.assert_frame_equal(a[cols], b[cols])
    assert not np.allclose(a["cell_w1_a"], c["cell_w1_a"])


@pytest.mark.slow
def test_thesis_pid_experiment_full_run():
    """The thesis PID run on the ideal machine (6-bar e1 s2 e2, 59 s): joint error no worse
    than the thesis's (the calibrated machine's comparison: tests/runtime/test_calibrate.py)."""
    run = simulate(ro.RPPM.preset("6bar"), duration=59.0, seed=0, **IDEAL)
    s = run.summary
    assert s["stop_reason"] == "completed"
    assert s["cycles"] == 59001
    assert s["max_joint_error_rad"] <= THESIS_PID["max_joint_error_rad"]
    assert s["max_x_error_m"] <= THESIS_PID["max_x_error_m"]
    assert s["max_y_error_m"] <= THESIS_PID["max_y_error_m"]
    assert s["max_orientation_error_rad"] <= THESIS_PID["max_orientation_error_rad"]
    assert s["max_voltage_v"] <= THESIS_PID["max_voltage_v"]
