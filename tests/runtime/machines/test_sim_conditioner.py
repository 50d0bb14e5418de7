"""The load-cell conditioners' filter: the data sheet's 2-pole Butterworth, DC to 220 Hz."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import butter, lti

import rppm_opt as ro
from rppm_opt.errors import PlantParameterError
from rppm_opt.models.drives import MotorLaw
from rppm_opt.planning.trajectory import start_pose
from rppm_opt.runtime.machines.sim.machine import CONDITIONER_FILTER_HZ, SensorParams
from rppm_opt.runtime.machines.sim.plant import Plant, PlantParams, conditioner_filter


def _response(filt, z: complex) -> complex:
    """The discrete filter's transfer function at ``z``: ``y[k+1] = c x[k+1]`` with
    ``x[k+1] = ad x[k] + bd u[k+1]`` gives ``H(z) = c (z I - ad)^-1 bd z``."""
    return complex((filt.c @ np.linalg.solve(z * np.eye(2) - filt.ad, filt.bd) * z).item())


def test_default_conditioner_is_the_data_sheets_220_hz():
    """docs/reference.md section 6: 2-pole Butterworth, DC to 220 Hz."""
    assert CONDITIONER_FILTER_HZ == 220.0
    assert SensorParams().cell_filter_hz == 220.0
    assert SensorParams.uncalibrated().cell_filter_hz == 0.0


@pytest.mark.parametrize("cutoff", [220.0, 22.0])
def test_filter_magnitude_and_group_delay_are_the_butterworths(cutoff):
    """At a step short enough for the hold not to matter: |H| = 1/sqrt(2) at the cutoff
    and 1 / sqrt(1 + (f/fc)^4) elsewhere (the Butterworth's closed form), unit DC gain,
    and a low-frequency group delay of sqrt(2) / (2 pi fc) (about 1.0 ms at 220 Hz)."""
    dt = 1e-7 / (cutoff / 220.0)
    filt = conditioner_filter(cutoff, dt)
    assert (filt.c @ filt.rest).item() == pytest.approx(1.0, abs=1e-12)
    for f in (0.1 * cutoff, cutoff, 3.0 * cutoff):
        h = _response(filt, np.exp(2j * np.pi * f * dt))
        assert abs(h) == pytest.approx(1.0 / np.sqrt(1.0 + (f / cutoff) ** 4), rel=1e-4)
    assert abs(_response(filt, np.exp(2j * np.pi * cutoff * dt))) == pytest.approx(
        1.0 / np.sqrt(2.0), rel=1e-4
    )
    w1, w2 = 2 * np.pi * 1e-3 * cutoff, 2 * np.pi * 2e-3 * cutoff
    p1 = np.angle(_response(filt, np.exp(1j * w1 * dt)))
    p2 = np.angle(_response(filt, np.exp(1j * w2 * dt)))
    delay = -(p2 - p1) / (w2 - w1)
    assert delay == pytest.approx(np.sqrt(2.0) / (2 * np.pi * cutoff), rel=1e-3)


def test_filter_step_matches_scipys_analog_butterworth_at_the_physics_steps():
    """A unit step held from t = 0: the filter's output at each physics step equals the
    step response of ``scipy.signal.butter(2, 2 pi 220, analog=True)`` at those times (the
    zero-order-hold discretisation is exact for a held input)."""
    dt = PlantParams().timestep
    filt = conditioner_filter(220.0, dt)
    t = np.arange(41) * dt
    _, expected = lti(*butter(2, 2 * np.pi * 220.0, analog=True)).step(T=t)
    x, y = np.zeros((2, 1)), [0.0]
    for _ in range(40):
        x = filt.ad @ x + filt.bd
        y.append((filt.c @ x).item())
    assert np.allclose(y, expected, rtol=0.0, atol=1e-12)
    assert max(y) > 1.04  # a Butterworth overshoots its step by 4.3 %, a first-order lag never


def test_plant_cells_follow_the_butterworth_step_response():
    """A cell switched on under a static wrist force: the plant's sensed force follows the
    analog Butterworth's step response at every physics step, per channel."""
    robot = ro.RPPM.thesis()
    start = start_pose(robot)
    plant = Plant(robot, PlantParams.frictionless(), start, cell_filter_hz=220.0)
    motor = plant.params.motor
    tau_cmd = np.array([0.6, -0.4, 0.3, 0.5, -0.2, 0.35])
    volts = MotorLaw.of(motor).voltage(np.zeros(6), tau_cmd)
    tau = motor.output_torque(motor.steady_current(volts, np.zeros(6)))
    plant.external_wrench[:] = -robot.wrench_matrix(start) @ tau  # the platform stays at rest
    plant.amplifiers_on = True
    plant.volts[:] = volts
    plant.advance(0.02)  # the current settles (L/R = 0.2 ms); the true force is static
    final = plant.wrist_forces
    assert np.abs(final).max() > 1.0
    assert np.allclose(plant.sensed_wrist_forces, final, atol=1e-3 * np.abs(final).max())
    zero = Plant(robot, PlantParams.frictionless(), start, cell_filter_hz=220.0)
    zero.data.qpos[:], zero.data.qvel[:] = plant.data.qpos, plant.data.qvel
    zero.current[:] = plant.current
    zero.external_wrench[:] = plant.external_wrench
    zero.amplifiers_on, zero.volts[:] = True, volts  # the filters at rest at 0: the step
    dt = zero.params.timestep
    step = lti(*butter(2, 2 * np.pi * 220.0, analog=True))
    for k in range(1, 21):
        zero.advance(dt)
        _, s = step.step(T=[0.0, k * dt])
        assert np.allclose(zero.sensed_wrist_forces, s[-1] * final, atol=2e-3 * np.abs(final).max())


def test_no_filter_passes_the_true_force():
    robot = ro.RPPM.thesis()
    plant = Plant(robot, PlantParams.frictionless(), start_pose(robot), cell_filter_hz=0.0)
    plant.external_wrench[:] = (3.0, -1.0, 0.2)
    plant.advance(0.005)
    assert np.array_equal(plant.sensed_wrist_forces, plant.wrist_forces)


@pytest.mark.parametrize("bad", [float("nan"), -1.0, float("inf")])
def test_impossible_filter_settings_are_named_errors(bad):
    with pytest.raises(PlantParameterError, match=r"cell_filter_hz.*" + str(bad)):
        SensorParams(cell_filter_hz=bad)
    with pytest.raises(PlantParameterError, match="cell_filter_hz"):
        Plant(ro.RPPM.thesis(), PlantParams.ideal(), start_pose(ro.RPPM.thesis()),
              cell_filter_hz=bad)  # fmt: skip
    with pytest.raises(PlantParameterError, match="cutoff_hz"):
        conditioner_filter(bad, 1e-3)
