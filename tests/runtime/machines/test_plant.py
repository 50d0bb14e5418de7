"""The simulated machine's physics and load cells against statics closed forms."""

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.models.mass_params import BEARINGS, DRIVES
from rppm_opt.runtime import PlantParams, SensorParams, simulate

WRENCH = {"8bar-a": (6.0, -4.0, 0.3), "6bar": (-5.0, 3.0, -0.2), "5bar": (4.0, 5.0)}


def _static_run(name, sensors, seed=0):
    robot = ro.RPPM.preset(name)
    wrench = np.array(WRENCH[name])
    run = simulate(  # the ideal machine: no wrist friction carries part of the moment
        robot, trajectory="hold", duration=1.0, seed=seed, sensors=sensors,
        external_wrench=wrench, plant=PlantParams.ideal(),
    )  # fmt: skip
    assert run.stop_reason == "completed"
    return robot, wrench, run


@pytest.mark.parametrize("name", sorted(WRENCH))
def test_static_load_read_back_by_the_wrist_cells(name):
    """At rest, the cells' forces balance the external wrench (sum and moment) within the
    sensor error model (offset, gain error, noise, A/D quantisation)."""
    sensors = SensorParams.uncalibrated()
    robot, wrench, run = _static_run(name, sensors)
    last = run.log.iloc[-1]
    wrists = [f"w{j}" for j in robot.branches]
    f = np.array([[last[f"fx_{w}"], last[f"fy_{w}"]] for w in wrists])
    pose = ro.Pose(last.x, last.y, last.phi)
    true_f = np.array([[last[f"fx_true_{w}"], last[f"fy_true_{w}"]] for w in wrists])
    per_wrist = np.sqrt(2) * np.array([sensors.cell_error_bound(np.abs(t).max()) for t in true_f])
    # static equilibrium of the platform: sum of branch forces + external force = 0
    assert np.linalg.norm(f.sum(axis=0) + wrench[:2]) <= per_wrist.sum()
    if robot.mechanism != "5bar":
        arms = robot.wrists(pose) - np.array([pose.x, pose.y])
        moment = np.sum(arms[:, 0] * f[:, 1] - arms[:, 1] * f[:, 0])
        assert abs(moment + wrench[2]) <= np.sum(np.linalg.norm(arms, axis=1) * per_wrist)
    # the error model is not vacuous: the bound is well below the load
    assert per_wrist.sum() < 0.5 * np.linalg.norm(wrench[:2])


def test_ideal_cells_resolve_the_load_to_quantisation():
    """With ideal sensors the cells' sum equals the external force to A/D resolution."""
    robot, wrench, run = _static_run("6bar", SensorParams.ideal())
    last = run.log.iloc[-1]
    f = np.array([[last[f"fx_w{j}"], last[f"fy_w{j}"]] for j in robot.branches])
    assert f.sum(axis=0) == pytest.approx(-wrench[:2], abs=0.02)


def test_wrist_forces_give_the_motor_torques_through_the_model_statics():
    """robot.joint_torques(pose, cell forces) equals the plant's motor torques on the actuated
    joints and ~0 on the passive ones (the cells' sign and frame are the model's)."""
    robot, _, run = _static_run("6bar", SensorParams.ideal())
    last = run.log.iloc[-1]
    f = np.array([[last[f"fx_w{j}"], last[f"fy_w{j}"]] for j in robot.branches])
    tau = robot.joint_torques(ro.Pose(last.x, last.y, last.phi), f)
    motor = dict(zip(robot.actuated, run.machine.plant.motor_torques, strict=True))
    p = PlantParams.ideal()
    for name, value in tau.items():
        if name in motor:  # dry friction of the gearhead holds up to actuated_friction
            k = DRIVES.index(name)
            assert value == pytest.approx(motor[name], abs=p.mass.gear_coulomb[k] + 0.01)
        else:
            assert abs(value) <= p.mass.bearing_coulomb[BEARINGS.index(name)] + 0.01
    assert max(abs(v) for v in motor.values()) > 0.5  # the load is really carried
