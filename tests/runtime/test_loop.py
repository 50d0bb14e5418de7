"""The control loop with PID on the simulated machine: tracking, every layout, the log."""

import json

import numpy as np
import pandas as pd
import pytest

import rppm_opt as ro
from rppm_opt.runtime import PlantParams, SensorParams, WaypointTrajectory, simulate, start_pose
from rppm_opt.studies.lab.experiments import THESIS_PID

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
    """Logged voltages are N K_emf qdot_d + R/(N K_T) tau_cmd, with K and R worked out here
    from the Micro-Mo 3557 catalogue (12 V, 4800 rpm no-load, 16.3 oz-in stall)."""
    log = thesis_start.log
    k = 12.0 / (4800.0 * 2 * np.pi / 60)  # V s/rad = N m/A
    r = 12.0 / (16.3 * 0.00706155 / k)  # ohm: 12 V over the stall current
    n = 134.0
    for j in ("e1", "s2", "e2"):
        v = n * k * log[f"qdotd_{j}"] + r / (n * k) * log[f"tau_{j}"]
        assert np.allclose(log[f"v_{j}"], v, rtol=1e-12, atol=1e-12)
    # back-EMF dominates while moving: voltage sign follows the joint rate at peak speed
    i = int(np.argmax(np.abs(log.qdotd_s2)))
    assert np.sign(log.v_s2[i]) == np.sign(log.qdotd_s2[i])


def test_fds_pose_error_is_the_homing_error_seen_through_the_jacobian(thesis_start):
    """The loop's FDS pose differs from the true pose by what the sensed joints' errors
    (homing, quantisation) make of it: dq = [$'*]^T dp (virtual work), with [$'*] taken at
    the midpoint of the two poses, so the remainder is third order in the error."""
    log = thesis_start.log.iloc[::50]
    robot = ro.RPPM.preset("6bar")
    dq = log[[f"q_{j}" for j in robot.actuated]].to_numpy()
    dq = dq - log[[f"q_true_{j}" for j in robot.actuated]].to_numpy()
    true = log[["x_true", "y_true", "phi_true"]].to_numpy()
    actual = log[["x", "y", "phi"]].to_numpy() - true
    predicted = np.array(
        [
            np.linalg.solve(robot.wrench_matrix(ro.Pose(*(p + d / 2))).T, e)
            for p, d, e in zip(true, actual, dq, strict=True)
        ]
    )
    size = np.abs(actual).max(axis=0)
    assert np.hypot(size[0], size[1]) > 5e-4  # the homing errors move the pose visibly...
    remainder = np.abs(actual - predicted).max(axis=0)  # measured: ~2e-4 of the size
    assert np.all(remainder < 1e-3 * size)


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
    timings = ("cycle_us", "compute_us", "read_us", "write_us")
    cols = [k for k in a.columns if k not in timings]
    pd.testing.assert_frame_equal(a[cols], b[cols])
    assert not np.allclose(a["cell_w1_a"], c["cell_w1_a"])


@pytest.mark.slow
def test_thesis_pid_experiment_full_run():
    """The thesis PID run on the ideal machine (6-bar e1 s2 e2, 59 s): joint error no worse
    than the thesis's (the calibrated machine's comparison: tests/studies/lab/test_calibrate.py)."""
    run = simulate(ro.RPPM.preset("6bar"), duration=59.0, seed=0, **IDEAL)
    s = run.summary
    assert s["stop_reason"] == "completed"
    assert s["cycles"] == 59001
    assert s["max_joint_error_rad"] <= THESIS_PID["max_joint_error_rad"]
    assert s["max_x_error_m"] <= THESIS_PID["max_x_error_m"]
    assert s["max_y_error_m"] <= THESIS_PID["max_y_error_m"]
    assert s["max_orientation_error_rad"] <= THESIS_PID["max_orientation_error_rad"]
    assert s["max_voltage_v"] <= THESIS_PID["max_voltage_v"]


def test_the_written_summary_has_the_runs_settings(tmp_path):
    """summary.json on disk carries what simulate() adds to the summary (seed, start pose,
    speed, machine, the feed-forward table's status), not only the loop's own figures."""
    robot = ro.RPPM.preset("6bar")
    run = simulate(robot, duration=0.05, seed=5, speed=2.0, feedforward="model", out_dir=tmp_path)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["seed"] == 5 and on_disk["speed"] == 2.0 and on_disk["machine"] == "sim"
    assert on_disk["feedforward_status"] == "ok"
    start = start_pose(robot)
    assert on_disk["start_pose"] == pytest.approx([start.x, start.y, start.phi])
    assert run.summary["seed"] == 5
