"""The cycle's fast paths against the general ones they replace, value for value."""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.planning.trajectory import start_pose
from rppm_opt.runtime.clock import PacedClock
from rppm_opt.runtime.machines.board import BoardMachine
from rppm_opt.runtime.machines.scaling import LoadCellCalibration
from rppm_opt.runtime.machines.sim.machine import Faults, SimulatedMachine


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
    """SimulatedMachine.read and write give, cycle after cycle, exactly BoardMachine.read's
    reading and BoardMachine.write's saturated voltages of the same simulated boards (two
    machines, one seed), injected faults and noise included, where the second machine's
    sensors are the calibrations' own formulas."""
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
        a, b = fast.read(), BoardMachine.read(general)
        assert a.t == b.t and a.safety == b.safety
        for name in ("q", "cell_volts", "cell_forces", "home"):
            _same(getattr(a, name), getattr(b, name))
        assert a.truth.keys() == b.truth.keys()
        for key in a.truth:
            _same(a.truth[key], b.truth[key])
        volts = rng.uniform(-15, 15, size=len(robot.actuated))  # past the +-12 V range too
        if fast.amplifiers_enabled:
            _same(fast.write(volts), BoardMachine.write(general, volts))
            _same(fast.pending_volts, general.pending_volts)
            _same(fast.plant.volts, general.plant.volts)
        for m in (fast, general):
            m.advance(1e-3)
    assert a.safety.first_fault() is not None  # the faults were reached


class _FakeWall:
    """A wall clock that advances 1 us per reading, and a sleep that overshoots."""

    def __init__(self, overshoot_s: float) -> None:
        self.now = 0.0
        self.overshoot_s = overshoot_s
        self.slept: list[float] = []

    def clock(self) -> float:
        self.now += 1e-6
        return self.now

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.now += s + self.overshoot_s


@pytest.mark.parametrize(("spin_s", "overshoot_s"), [(2e-4, 1.5e-4), (0.0, 1.5e-4), (2e-4, 0.0)])
def test_paced_clock_counts_passed_ticks_and_the_spin_absorbs_sleep_slack(spin_s, overshoot_s):
    """Cycles of known lengths against a 1 ms grid: every tick that went by during a cycle
    is counted missed (ticks counted in the interval, by hand), the next wait ends on the
    grid, and a sleep that wakes 150 us late is absorbed by a 200 us spin, not without it."""
    wall = _FakeWall(overshoot_s)
    clock = PacedClock(1e-3, spin_s=spin_s, capacity=10, clock=wall.clock, sleep=wall.sleep)
    start = clock.next_tick - 1e-3
    work = [3e-4, 2.5e-3, 1e-4, 1.2e-3, 9e-4, 0.0]
    expected_missed, tick = 0, start + 1e-3
    for w in work:
        began = wall.now
        wall.now += w  # the cycle and the physics step
        passed = 0
        while tick <= wall.now:  # ticks that went by before the wait began
            passed, tick = passed + 1, tick + 1e-3
        expected_missed += passed
        clock.wait()
        assert wall.now >= tick > began
        # on the grid: returned at the tick, or one oversleep late without a spin
        late = overshoot_s if spin_s < overshoot_s else 0.0
        assert wall.now - tick <= late + 5e-6
        tick += 1e-3
    assert clock.missed == expected_missed
    if spin_s >= overshoot_s:  # on the grid: 2 in the 2.5 ms cycle, 1 in the 1.2 ms one
        assert expected_missed == 3
    assert clock.waits == len(work)
    late = clock.summary()["tick_lateness_us"]
    assert late["max"] <= (150.0 if spin_s < overshoot_s else 0.0) + 5.0
    if spin_s < overshoot_s:
        assert late["p50"] >= 140.0
