"""Homing in the simulator: offsets recovered against the simulator's truth."""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import SafetyTripError
from rppm_opt.planning.trajectory import start_pose
from rppm_opt.runtime.homing import home, power_up_machine
from rppm_opt.runtime.machines.sim.machine import Faults, SensorParams
from rppm_opt.runtime.machines.sim.plant import PlantParams

SENSOR_ERROR = SensorParams().homing_error_rad  # 1.25e-2 rad mounting error
DETECTION = 1e-3  # edge detection at 0.2 rad/s and 1 ms, encoder counts, servo lag


def _powered_up(actuated, mechanism="6bar", seed=3, **kw):
    robot = ro.RPPM(mechanism=mechanism, actuated=actuated)
    s = start_pose(robot)
    kw.setdefault("plant", PlantParams.ideal())  # rigid gears: the reading is the joint's
    kw.setdefault("sensors", SensorParams.uncalibrated())
    machine, nominal = power_up_machine(
        robot, ro.Pose(s.x + 0.01, s.y - 0.008, s.phi + 0.03), seed=seed, **kw
    )
    return robot, machine, nominal


def _reading_error(machine) -> np.ndarray:
    """Calibrated reading minus the true joint angle, per actuated joint."""
    q = machine.calibrations.encoders.to_angle(machine.encoder_counts())
    return q - machine.plant.actuated_angles


def _approx(robot, machine, spread=0.05, seed=1):
    rng = np.random.default_rng(seed)
    q = machine.plant.actuated_angles + rng.uniform(-spread, spread, len(robot.actuated))
    return dict(zip(robot.actuated, q.tolist(), strict=True))


def test_non_redundant_homing_recovers_each_offset_within_the_sensor_error():
    """6-bar e1, s2, e2, one actuator at a time: offsets off by the sensor's mounting error."""
    robot, machine, nominal = _powered_up(("e1", "s2", "e2"))
    assert np.abs(_reading_error(machine)).min() > 0.1  # un-homed at power-up
    result = home(robot, machine, nominal)
    err = _reading_error(machine)
    assert result.homed == robot.actuated and result.solved == ()
    # the sensors sit homing_error off their documented angles: that is the error left
    assert np.allclose(err, machine.homing_error, atol=DETECTION)
    assert np.all(np.abs(err) <= SENSOR_ERROR + DETECTION)
    assert not machine.amplifiers_enabled


@pytest.mark.parametrize(
    ("mechanism", "actuated"),
    [("6bar", ("s1", "e1", "s2", "e2")), ("8bar", ("s1", "s2", "s3", "e1", "e2", "e3"))],
)
def test_redundant_homing_minimal_set_then_fds_and_ids(mechanism, actuated):
    """Redundant layouts: a minimal set homed, the rest from FDS + IDS (first-order check)."""
    robot, machine, nominal = _powered_up(actuated, mechanism)
    result = home(robot, machine, nominal, _approx(robot, machine))
    assert len(result.homed) == robot.dof and set(result.homed) | set(result.solved) == set(
        robot.actuated
    )
    err = _reading_error(machine)
    i_min = [robot.actuated.index(j) for j in result.homed]
    i_rest = [robot.actuated.index(j) for j in result.solved]
    assert np.allclose(err[i_min], machine.homing_error[i_min], atol=DETECTION)
    # independent prediction by virtual work: dq_act = A^T dp (A = [$'*] at the pose), so
    # the minimal set's errors give dp = A_min^-T e_min and the others A_rest^T dp
    pose = ro.Pose(*machine.plant.pose)
    A = robot.wrench_matrix(pose)
    dp = np.linalg.solve(A[:, i_min].T, err[i_min])
    assert np.allclose(err[i_rest], A[:, i_rest].T @ dp, atol=2e-3)
    assert np.all(np.abs(err) <= 3.0e-2)  # the thesis's per-joint error budget


def test_homing_stops_on_an_estop():
    """An E-stop during homing stops the machine and names the cause."""
    robot, machine, nominal = _powered_up(("e1", "s2", "e2"), faults=Faults(estop_at=0.4))
    with pytest.raises(SafetyTripError) as info:
        home(robot, machine, nominal)
    assert info.value.reason == "estop" and not machine.amplifiers_enabled


def test_a_missing_home_sensor_is_a_named_stop():
    """No sensor within the sweep: ``home_sensor_not_found``, amplifiers off."""
    robot, machine, nominal = _powered_up(("e1", "s2", "e2"))
    machine.home_angles = machine.home_angles + 1.0
    with pytest.raises(SafetyTripError) as info:
        home(robot, machine, nominal, search=0.05)
    assert info.value.reason == "home_sensor_not_found" and not machine.amplifiers_enabled


def test_redundant_homing_needs_approximate_values():
    """A redundant layout cannot be homed without the user's approximate joint values."""
    robot, machine, nominal = _powered_up(("s1", "e1", "s2", "e2"))
    with pytest.raises(ValueError, match="approximate"):
        home(robot, machine, nominal)


def test_a_homed_machine_runs_the_hybrid_loop():
    """After homing, the loop's FDS finds the home pose and the hybrid holds it."""
    from rppm_opt.planning.trajectory import Hold
    from rppm_opt.runtime.control.hybrid import HybridController
    from rppm_opt.runtime.loop import ControlLoop

    robot, machine, nominal = _powered_up(("s1", "e1", "s2", "e2"))
    home(robot, machine, nominal, _approx(robot, machine))
    homed_at = machine.plant.pose  # the home posture, off by the sensors' mounting errors
    ctrl = HybridController(force_space="internal")
    loop = ControlLoop(
        robot, machine, ctrl, Hold(None), duration=0.5, start_guess=start_pose(robot),
        overrun_burst=None,
    )  # fmt: skip
    run = loop.run()
    assert run.stop_reason == "completed"
    first = run.log[["x", "y", "phi"]].iloc[0].to_numpy()
    assert np.allclose(first, homed_at, atol=5e-3)  # FDS with the homed calibration
    assert np.allclose(machine.plant.pose, homed_at, atol=1e-3)  # and the hybrid holds it
    assert run.summary["max_wrist_force_n"] < 2.0
