"""The simulated machine that errs like the lab: backlash, latency, calibration."""

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import PlantParameterError
from rppm_opt.planning.trajectory import start_pose
from rppm_opt.runtime.machines.sim.machine import SensorParams, SimulatedMachine
from rppm_opt.runtime.machines.sim.plant import Plant, PlantParams
from rppm_opt.studies.lab.calibrate import (
    EXPERIMENTS,
    KNOWN_MISMATCHES,
    compare,
    kf_sweep,
    measured_figures,
)
from rppm_opt.studies.lab.calibrate import run_experiment as run_thesis_experiment

BACKLASH = 0.01


def _bare_actuator(backlash=BACKLASH, **kw):
    robot = ro.RPPM(mechanism="6bar", actuated=("e1", "s2", "e2"))
    params = PlantParams.frictionless(backlash_rad=backlash, **kw)
    return Plant(robot, params, start_pose(robot), coupled=False)


def test_output_does_not_move_while_the_motor_side_crosses_the_dead_zone():
    """A constant voltage turns the rotor across the play; the output stays put until the
    motor side is b/2 ahead, then is taken along, never more than b/2 behind (a dead zone
    of width b, the gear contact stiff)."""
    plant = _bare_actuator()
    q0 = plant.actuated_angles.copy()
    plant.amplifiers_on = True
    plant.volts[:] = (0.3, 0.0, 0.0)
    crossed_at = None
    for _ in range(400):  # 0.4 s in 1 ms steps
        plant.advance(1e-3)
        gap = plant.motor_angles[0] - plant.actuated_angles[0]
        moved = abs(plant.actuated_angles[0] - q0[0])
        assert abs(gap) <= 0.5 * BACKLASH + 2e-4
        if crossed_at is None:
            if gap < 0.5 * BACKLASH - 1e-4:
                assert moved < 1e-9  # nothing reaches the output inside the gap
            else:
                crossed_at = plant.time
    assert crossed_at is not None and crossed_at > 2e-3
    assert plant.actuated_angles[0] - q0[0] > 0.01  # taken along once the play is closed
    # the other two joints saw no voltage and do not move
    assert np.allclose(plant.actuated_angles[1:], q0[1:], atol=1e-12)


def test_rigid_gear_has_no_motor_side_and_reads_the_output():
    """With zero backlash the encoder's motor-side angle is the output angle."""
    plant = _bare_actuator(backlash=0.0)
    plant.amplifiers_on = True
    plant.volts[:] = (0.3, -0.2, 0.1)
    plant.advance(0.05)
    assert np.array_equal(plant.motor_angles, plant.actuated_angles)
    assert "m_e1" not in plant.xml


# The conditioners' Butterworth filter: tests/runtime/machines/test_sim_conditioner.py.


def test_voltages_reach_the_motors_one_cycle_after_they_are_written():
    """With the lab's one-cycle latency a write takes effect at the next latch, not before."""
    robot = ro.RPPM(mechanism="6bar", actuated=("e1", "s2", "e2"))
    m = SimulatedMachine(robot, start_pose(robot), sensors=SensorParams(latency_cycles=1))
    m.configure()
    m.activate()
    m.read()
    m.write(np.array([1.0, -2.0, 0.5]))
    assert np.all(m.plant.volts == 0.0)
    m.advance(1e-3)
    m.read()
    assert np.allclose(m.plant.volts, [1.0, -2.0, 0.5])
    ideal = SimulatedMachine(robot, start_pose(robot), sensors=SensorParams.ideal())
    ideal.configure()
    ideal.activate()
    ideal.read()
    ideal.write(np.array([1.0, -2.0, 0.5]))
    assert np.allclose(ideal.plant.volts, [1.0, -2.0, 0.5])


def test_impossible_machine_parameters_are_named_errors():
    """Negative backlash, a bad filter or latency are refused with the field and value named."""
    with pytest.raises(PlantParameterError, match=r"backlash_rad.*-0\.1"):
        PlantParams(backlash_rad=-0.1)
    with pytest.raises(PlantParameterError, match="cell_filter_hz"):
        SensorParams(cell_filter_hz=float("nan"))
    with pytest.raises(PlantParameterError, match="latency_cycles"):
        SensorParams(latency_cycles=3)


def test_measured_figures_read_the_maxima_and_their_times():
    """The figures of a short actuators-only run are the log's maxima at the logged times."""
    run = run_thesis_experiment("actuators", duration=2.0)
    figs = measured_figures(run)
    log = run.log
    e = log[["qd_e1", "qd_s2", "qd_e2"]].to_numpy() - log[["q_e1", "q_s2", "q_e2"]].to_numpy()
    k, j = np.unravel_index(np.argmax(np.abs(e)), e.shape)
    assert figs["joint_error"].value == pytest.approx(abs(e[k, j]))
    assert figs["joint_error"].at_s == pytest.approx(log.t[k])
    assert figs["joint_error"].where == ("e1", "s2", "e2")[j]
    assert np.isnan(log.x_true).all()  # bare actuators have no true pose
    rows = compare("actuators", figs)
    assert [r.quantity for r in rows] == ["joint_error", "voltage", "x_error", "orientation_error"]


def test_thesis_figures_are_the_published_ones():
    """THESIS_PID and THESIS_HYBRID (derived from EXPERIMENTS) are the thesis's results as
    docs/reference.md section 7 lists them, typed here from that page."""
    from rppm_opt.studies.lab.experiments import THESIS_HYBRID, THESIS_PID

    assert THESIS_PID == {
        "max_joint_error_rad": 0.025, "max_x_error_m": 0.0045, "max_y_error_m": 0.006,
        "max_orientation_error_rad": 0.045, "max_wrist_force_n": 4.0, "max_voltage_v": 4.0,
    }  # fmt: skip
    assert THESIS_HYBRID == {
        "max_joint_error_rad": 0.035, "max_x_error_m": 0.004, "max_y_error_m": 0.007,
        "max_orientation_error_rad": 0.04, "max_wrist_force_n": 3.0, "max_voltage_v": 2.7,
        "max_sensed_torque_nm": 0.52,
    }  # fmt: skip


def test_default_machine_simulates_the_calibrated_friction_and_backlash():
    """The MuJoCo model of the default machine carries MassParams.calibrated()'s friction
    (drive hinges, wrist tendons) and the calibrated dead zone, read back from MuJoCo; the
    ideal machine has frictionless wrists (no wrist tendon) and rigid gears."""
    from rppm_opt.models.mass_params import MassParams
    from rppm_opt.runtime.machines.sim.plant import CALIBRATED

    robot = ro.RPPM(mechanism="6bar", actuated=("s1", "e1", "s2", "e2"))
    cal = MassParams.calibrated()
    assert PlantParams().mass.gear_coulomb.tolist() == cal.gear_coulomb.tolist()
    for backlash in (CALIBRATED["backlash_rad"], 0.004):  # as calibrated, and with play
        m = Plant(robot, PlantParams(backlash_rad=backlash), start_pose(robot)).model
        for j in robot.actuated:
            drive = m.jnt_dofadr[m.joint(f"m_{j}" if backlash > 0 else j).id]
            assert m.dof_frictionloss[drive] == pytest.approx(CALIBRATED["gear_coulomb"])
            assert m.dof_damping[drive] == pytest.approx(CALIBRATED["gear_viscous"])
            if backlash > 0:
                lo, hi = m.tendon_range[m.tendon(f"play_{j}").id]
                assert hi - lo == pytest.approx(backlash)
        for j in robot.branches:
            assert m.tendon_frictionloss[m.tendon(f"wrist_{j}").id] == pytest.approx(
                CALIBRATED["wrist_coulomb"]
            )
    passive = ro.RPPM(mechanism="6bar", actuated=("e1", "s2", "e2"))
    m = Plant(passive, PlantParams(), start_pose(passive)).model
    assert m.dof_frictionloss[m.jnt_dofadr[m.joint("s1").id]] == pytest.approx(
        CALIBRATED["passive_coulomb"]
    )
    ideal = Plant(robot, PlantParams.ideal(), start_pose(robot))
    assert '<fixed name="wrist_' not in ideal.xml and "m_e1" not in ideal.xml


def test_run_cache_key_covers_every_machine_parameter():
    """Changing any one friction, mass, backlash or sensor field changes the cache key, so a
    cached run is never reused for another machine."""
    from dataclasses import fields, replace

    from rppm_opt.models.mass_params import MassParams
    from rppm_opt.studies.lab.calibrate import _key

    plant, sensors = PlantParams(), SensorParams()
    base = _key("pid", plant, sensors, 59.0, 0, 0.875)
    mass = plant.mass
    for f in fields(MassParams):
        value = getattr(mass, f.name)
        if f.name == "motors":
            continue  # a label; the rotor inertia it sets is a field of its own
        changed = mass.replace(**{f.name: np.asarray(value) * 1.1 + 1e-3})
        other = PlantParams(mass=changed, backlash_rad=plant.backlash_rad)  # motor from mass
        assert _key("pid", other, sensors, 59.0, 0, 0.875) != base, f.name
    for name in ("backlash_rad", "gear_timeconst", "hub_inertia", "timestep"):
        other = replace(plant, **{name: getattr(plant, name) * 1.5 + 1e-4})
        assert _key("pid", other, sensors, 59.0, 0, 0.875) != base, name
    assert _key("pid", plant, replace(sensors, cell_filter_hz=22.0), 59.0, 0, 0.875) != base
    assert _key("pid", plant, sensors, 59.0, 1, 0.875) != base
    # the hybrid's clamp: a new key unless it is the default (older entries keep theirs)
    assert _key("hybrid", plant, sensors, 59.0, 0, 0.875, 4.2) == _key(
        "hybrid", plant, sensors, 59.0, 0, 0.875
    )
    assert _key("hybrid", plant, sensors, 59.0, 0, 0.875, 2.0) != _key(
        "hybrid", plant, sensors, 59.0, 0, 0.875
    )
    # the PID's clamp likewise
    assert _key("pid", plant, sensors, 59.0, 0, 0.875, None, 1.0) == base
    assert _key("pid", plant, sensors, 59.0, 0, 0.875, None, 2.0) != base


def test_sweeps_refuse_bad_settings_by_name():
    """An unknown experiment or a clamp that is not a positive number is a named error."""
    from rppm_opt.errors import InvalidSettingError
    from rppm_opt.studies.lab.calibrate import clamp_sweep

    with pytest.raises(InvalidSettingError, match="'pidd'"):
        clamp_sweep(experiment="pidd")
    with pytest.raises(InvalidSettingError, match=r"clamps.*-1\.0"):
        clamp_sweep(clamps=(1.0, -1.0))


def test_hybrid_force_term_is_the_logged_torque_error_integrated_over_time():
    """On a run of the hybrid experiment (the calibrated machine holding its start pose,
    a clamp it never reaches), each cycle's force term is the last one plus ``K_F dt``
    times the logged ``tau_des - tau_sensed`` of that cycle: Eq. 3.14 with its ``dt``,
    checked against the run's own log summed independently of the controller."""
    kf, period = 0.875, 1e-3
    run = run_thesis_experiment("hybrid", duration=1.0, trajectory="hold", force_limit_nm=50.0)
    assert run.stop_reason == "completed"
    log = run.log
    joints = EXPERIMENTS["hybrid"].actuated
    force = log[[f"tau_force_{j}" for j in joints]].to_numpy()
    err = (log[[f"tau_des_{j}" for j in joints]].to_numpy()
           - log[[f"tau_sensed_{j}" for j in joints]].to_numpy())  # fmt: skip
    assert np.isfinite(err).all() and np.abs(force).max() < 50.0  # never clamped
    t = log.t.to_numpy()
    assert np.allclose(np.diff(t), period, atol=1e-9)
    expected = force[0] + kf * period * np.cumsum(err[1:], axis=0)  # from the bumpless start
    assert np.allclose(force[1:], expected, rtol=0.0, atol=1e-9)
    assert np.abs(force[-1] - force[0]).max() > 1e-4  # the cells moved it: a real check


# -- the calibrated machine against the thesis (full runs) ---------------------------------


def _rows(name, seed=0, **kw):
    run = run_thesis_experiment(name, duration=40.0 if name == "actuators" else 59.0,
                                seed=seed, **kw)  # fmt: skip
    assert run.stop_reason == "completed"
    return compare(name, measured_figures(run))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("name", ["actuators", "pid", "hybrid"])
def test_calibrated_machine_reproduces_the_thesis_figures(name, seed):
    """On each of four sensor seeds: each PID figure within a factor 1.5 of the thesis
    (calibration experiments, fitted on seed 0), each hybrid figure within a factor 2
    (validation, never fitted), but the known mismatches (tested apart)."""
    rows = _rows(name, seed)
    bad = [(r.quantity, round(r.ratio, 2)) for r in rows
           if not r.within and (name, r.quantity) not in KNOWN_MISMATCHES]  # fmt: skip
    assert not bad, f"{name}, seed {seed}: outside x{EXPERIMENTS[name].factor}: {bad}"


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="hybrid y error 0.40-0.60x the thesis's over seeds 0-3")
def test_calibrated_machine_reproduces_the_hybrid_y_error_on_every_seed():
    """The hybrid run's y error within a factor 2 of the thesis on seeds 1 and 3 (known to
    fail: 0.40x and 0.44x; it flags the day the machine or the law's reading changes it)."""
    rows = [r for s in (1, 3) for r in _rows("hybrid", s) if r.quantity == "y_error"]
    assert all(r.within for r in rows)


@pytest.mark.slow
def test_hybrid_position_errors_grow_with_the_force_gain_above_about_one():
    """The thesis's remark, as a position-error statement: on the calibrated machine the
    hybrid run's largest joint error at K_F = 2 and 10 1/s exceeds the one at the thesis's
    0.875 1/s (by more than 10 % and by more than half), and every run completes."""
    sweep = kf_sweep((0.875, 2.0, 10.0))
    assert all(r == "completed" for r in sweep.stop_reasons)
    e = sweep.joint_error
    assert e[1] > 1.1 * e[0] and e[2] > 1.5 * e[0], e
