"""The cycle's fast paths against the general ones they replace, value for value."""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.runtime.calibration import LoadCellCalibration
from rppm_opt.runtime.hardware import Machine
from rppm_opt.runtime.sim import Faults, SimulatedMachine
from rppm_opt.runtime.trajectory import start_pose


def _reference_encoder_counts(sim: SimulatedMachine) -> np.ndarray:
    """Encoder counts as the calibration defines them (to_counts of the motor angles)."""
    q = sim.plant.motor_angles
    cpr = sim.calibrations.encoders.counts_per_rev
    counts = np.rint(q * cpr / (2.0 * np.pi)) + sim._raw_offset
    f, t = sim.faults, sim.plant.time
    if f.encoder_jump_at is not None and t >= f.encoder_jump_at - 1e-9:
        counts[f.encoder_jump_joint] += np.rint(f.encoder_jump_rad * cpr / (2 * np.pi))
    if f.nan_joint_at is not None and t >= f.nan_joint_at - 1e-9:
        counts[f.nan_joint] = np.nan
    return counts


def _reference_cell_counts(sim: SimulatedMachine) -> np.ndarray:
    """A/D counts through LoadCellCalibration.conditioner_volts and to_counts."""
    forces = sim.plant.sensed_wrist_forces
    if sim.robot.mechanism != "5bar":
        phi = sim.plant.pose[2]
        c, s = np.cos(phi), np.sin(phi)
        forces = forces @ np.array([[c, -s], [s, c]])
    f = forces.ravel() * sim.cell_gain + sim.cell_offset
    f = f + sim.rng.normal(0.0, sim.sensors.cell_noise_n, size=f.size)
    cells = LoadCellCalibration()
    volts = cells.conditioner_volts(f)
    faults, t = sim.faults, sim.plant.time
    if faults.cell_saturate_at is not None and t >= faults.cell_saturate_at - 1e-9:
        volts[faults.cell_channel] = cells.conditioner_limit_v
    if faults.cell_dropout_at is not None and t >= faults.cell_dropout_at - 1e-9:
        volts[faults.cell_channel] = 0.0
    return cells.to_counts(volts)


def _same(a, b) -> None:
    """Equal values, dtypes and NaN positions (bit for bit up to the sign of zero)."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    ("preset", "faults"),
    [
        ("6bar", Faults(nan_joint_at=0.03, nan_joint=1, estop_at=0.045)),
        ("8bar-3dor", Faults(cell_saturate_at=0.02, cell_channel=3, estop_at=0.035)),
        ("8bar-3dor", Faults(cell_dropout_at=0.01, encoder_jump_at=0.02, watchdog_at=0.04)),
        ("5bar", Faults(amplifier_fault_at=0.025, limit_switch_at=0.03)),
    ],
)
def test_simulated_read_equals_the_boards_general_read(preset, faults):
    """SimulatedMachine.read gives, cycle after cycle, exactly Machine.read's reading of the
    same simulated boards (two machines, one seed), injected faults and noise included,
    where the second machine's sensors are the calibrations' own formulas."""
    robot = ro.RPPM.preset(preset)
    start = start_pose(robot)
    load = (5.0, -2.0, 0.1)[: 2 if preset == "5bar" else 3]
    fast, general = (
        SimulatedMachine(robot, start, seed=3, faults=faults, external_wrench=load)
        for _ in range(2)
    )
    general.encoder_counts = lambda: _reference_encoder_counts(general)
    general.cell_counts = lambda: _reference_cell_counts(general)
    rng = np.random.default_rng(0)
    for m in (fast, general):
        m.configure()
        m.activate()
    for _ in range(50):
        a, b = fast.read(), Machine.read(general)
        assert a.t == b.t and a.safety == b.safety
        for name in ("q", "cell_volts", "cell_forces", "home"):
            _same(getattr(a, name), getattr(b, name))
        assert a.truth.keys() == b.truth.keys()
        for key in a.truth:
            _same(a.truth[key], b.truth[key])
        volts = rng.uniform(-3, 3, size=len(robot.actuated))
        for m in (fast, general):
            if m.amplifiers_enabled:
                m.write(volts)
            m.advance(1e-3)
    assert a.safety.first_fault() is not None  # the faults were reached
