"""Model feed-forward and trajectory speed scaling against the simulator and finite differences."""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import NonFiniteInputError
from rppm_opt.planning.feedforward import ModelFeedforward, feedforward_table
from rppm_opt.planning.trajectory import (
    ThesisTrajectory,
    Trajectory,
    WaypointTrajectory,
    start_pose,
)
from rppm_opt.runtime import (
    FaultPolicy,
    HybridController,
    PIDController,
    PIDGains,
    PlantParams,
    SensorParams,
    simulate,
)
from tests.models.test_dynamics import lagrange_wrench_of_model_energy

SIX = ("e1", "s2", "e2")


def _six():
    return ro.RPPM(mechanism="6bar", actuated=SIX)


def _move(robot, t_move=1.0):
    """A short minimum-jerk move from the start pose and back."""
    s = start_pose(robot)
    far = ro.Pose(s.x - 0.04, s.y - 0.03, s.phi + 0.15)
    return WaypointTrajectory([s, far, s], [0.1, 0.1 + t_move / 2, 0.1 + t_move])


def _joint_error(run, robot):
    log = run.log
    e = np.column_stack([log[f"qd_{j}"] - log[f"q_{j}"] for j in robot.actuated])
    return float(np.abs(e).max())


@pytest.mark.parametrize("speed", [1.0, 2.5])
def test_trajectory_rates_match_finite_differences(speed):
    """velocity() and acceleration() equal central differences of sample() (thesis, waypoints)."""
    robot = _six()
    trajs = [ThesisTrajectory(start_pose(robot)), _move(robot)]
    for traj in (t.scaled(speed) if speed != 1.0 else t for t in trajs):
        h = 1e-5
        for t in np.linspace(0.05, traj.duration - 0.05, 97):
            fd_v = (traj.sample(t + h) - traj.sample(t - h)) / (2 * h)
            fd_a = (traj.sample(t + h) - 2 * traj.sample(t) + traj.sample(t - h)) / h**2
            np.testing.assert_allclose(traj.velocity(t), fd_v, atol=1e-7)
            np.testing.assert_allclose(traj.acceleration(t), fd_a, atol=2e-3)


def test_speed_scaling_same_path_compressed_time():
    """scaled(k): the same poses k times sooner, duration / k, velocity x k, acceleration x k^2."""
    traj = ThesisTrajectory(start_pose(_six()))
    fast = traj.scaled(3.0)
    assert fast.duration == pytest.approx(59.0 / 3)
    for t in np.linspace(0.1, 19.0, 37):
        np.testing.assert_allclose(fast.sample(t), traj.sample(3 * t))
        np.testing.assert_allclose(fast.velocity(t), 3 * traj.velocity(3 * t))
        np.testing.assert_allclose(fast.acceleration(t), 9 * traj.acceleration(3 * t))
    with pytest.raises(ValueError, match="speed"):
        traj.scaled(0.0)


def test_feedforward_alone_drives_the_frictionless_machine():
    """With every feedback gain zero, the model's torques alone move the frictionless simulator
    along the desired path (without them the machine does not move at all)."""
    robot = _six()
    plant = PlantParams.frictionless()
    traj = _move(robot, 0.8)
    ctrl = PIDController(PIDGains(0.0, 0.0, 0.0), feedforward="model")
    run = simulate(robot, ctrl, traj, duration=1.0, plant=plant, sensors=SensorParams.ideal())
    assert run.stop_reason == "completed"
    travel = np.abs(np.diff(run.log[[f"qd_{j}" for j in SIX]].values, axis=0)).sum(axis=0).max()
    # open loop for 0.9 s: the error stays a few per cent of the joints' travel (0.3 rad)
    assert _joint_error(run, robot) < 0.03 * travel


def test_feedforward_cuts_tracking_error_on_a_fast_move():
    """PID with model feed-forward tracks a fast move with much less joint error than without."""
    robot = _six()
    traj = _move(robot, 0.6)
    kw = dict(duration=0.9, sensors=SensorParams.ideal())
    plain = simulate(robot, "pid", traj, **kw)
    model = simulate(robot, "pid", traj, feedforward="model", **kw)
    assert model.summary["feedforward_status"] == "ok"
    assert _joint_error(model, robot) < 0.5 * _joint_error(plain, robot)


@pytest.mark.slow
@pytest.mark.parametrize("speed", [1.0, 2.0, 3.0])
def test_feedforward_thesis_trajectory_at_speed(speed):
    """The thesis trajectory's first line and rotation at 1x-3x on the calibrated machine:
    feed-forward lowers the PID's max joint error; at 2x and 3x its orientation error too.
    At 1x the orientation is set by the wrists' friction at the reversals, which the
    compensation (flipping with the desired rate) does not lower (0.057 -> 0.060 rad over
    the whole run, docs/guide/dynamics.md)."""
    robot = _six()
    kw = dict(duration=28.0, speed=speed, seed=0)
    plain = simulate(robot, "pid", "thesis", **kw).summary
    model = simulate(robot, "pid", "thesis", feedforward="model", **kw).summary
    assert model["max_joint_error_rad"] < plain["max_joint_error_rad"]
    if speed > 1.0:
        assert model["max_orientation_error_rad"] < plain["max_orientation_error_rad"]


def test_hybrid_with_model_feedforward():
    """The thesis's hybrid law with model feed-forward (torque, and the platform's inertial
    wrench as desired wrench) tracks a fast move better than without."""
    robot = ro.RPPM(mechanism="6bar", actuated=("s1", "e1", "s2", "e2"))
    traj = _move(robot, 0.6)
    policy = FaultPolicy(stale_cycles=None)  # noise-free cells never change at rest
    # the ideal machine: the figures below were measured without backlash, cell filter or
    # latency (on the calibrated machine: 0.024 rad without, 0.013 rad with)
    kw = dict(duration=0.9, plant=PlantParams.ideal(), sensors=SensorParams.ideal(),
              overrun_burst=None)  # fmt: skip
    plain = simulate(robot, HybridController(policy=policy), traj, **kw)
    model = simulate(robot, HybridController(policy=policy, feedforward="model"), traj, **kw)
    assert model.stop_reason == "completed"
    # measured: 9.1e-4 rad without, 2.9e-4 rad with. (With the force integral read as a
    # per-cycle sum, 1000x Eq. 3.14, it was 0.023 rad without, where that fast integral
    # fought the platform's inertial forces at the cells, and 0.0016 rad with; Eq. 3.14 as
    # written, K_F = 0.875 1/s, is slow enough that the plain run is 25x better itself.)
    assert _joint_error(model, robot) < 0.5 * _joint_error(plain, robot)


def test_torque_limit_exceeded_is_a_status_with_its_time():
    """A motion beyond the torque limits gives status torque_limit_exceeded, the first time
    and joint; the single-instant inverse dynamics agrees that the limit is passed there."""
    robot = _six()
    dyn = robot.dynamics()
    traj = ThesisTrajectory(start_pose(robot)).scaled(20.0)
    tab = feedforward_table(dyn, traj, 1e-3, limits=1.0)
    assert tab.status == "torque_limit_exceeded" and not tab.ok
    t = tab.exceeded_at
    assert 8.0 / 20 <= t < 16.0 / 20  # during the first line segment
    i = robot.actuated.index(tab.exceeded_joint)

    def need(tk):
        res = dyn.inverse_dynamics(traj.sample(tk), traj.velocity(tk), traj.acceleration(tk),
                                   limits=1e3)  # fmt: skip
        return abs(res.tau[i])

    assert need(t) > 1.0 - 1e-6
    assert all(need(tk) <= 1.0 for tk in np.arange(0.0, t - 1e-3, 1e-3) if tk > 0.39)
    ok = feedforward_table(dyn, ThesisTrajectory(start_pose(robot)), 1e-2, duration=20.0)
    assert ok.ok and ok.exceeded_at is None and ok.max_ratio < 0.2


class _BadTrajectory(Trajectory):
    duration = 1.0

    def sample(self, t):
        return np.array([0.3, 0.22, np.nan if t > 0.5 else 0.0])


def test_nonfinite_trajectory_is_named():
    """A trajectory that turns NaN raises NonFiniteInputError naming the time."""
    with pytest.raises(NonFiniteInputError, match=r"t = 0\.5"):
        feedforward_table(_six().dynamics(), _BadTrajectory(), 1e-3)


def test_model_feedforward_needs_a_table():
    """feedforward='model' without Desired.tau_ff stops the run with a named cause."""
    robot = _six()
    from rppm_opt.runtime.loop import ControlLoop
    from rppm_opt.runtime.machines.sim.machine import SimulatedMachine

    start = start_pose(robot)
    machine = SimulatedMachine(robot, start, sensors=SensorParams.ideal())
    ctrl = PIDController(feedforward="model")
    run = ControlLoop(robot, machine, ctrl, _move(robot), duration=0.05, start_guess=start).run()
    assert run.stop_reason == "exception" and "tau_ff" in run.summary["stop_detail"]
    assert isinstance(ModelFeedforward(_move(robot), robot.dynamics()).feedforward(0.0), type(None))


def test_table_rows_match_single_instant_inverse_dynamics():
    """The batch table (mapped CasADi, stacked solves) equals inverse_dynamics per instant;
    in a redundant layout its torques produce the required wrench."""
    robot = _six()
    dyn = robot.dynamics()
    traj = ThesisTrajectory(start_pose(robot))
    tab = feedforward_table(
        dyn, traj, 1e-2, duration=30.0, efficiency=False, passive_friction_rate=None
    )  # the model's own friction term
    for k in (850, 1000, 1234, 2150, 2345):
        t = tab.t[k]
        res = dyn.inverse_dynamics(traj.sample(t), traj.velocity(t), traj.acceleration(t))
        np.testing.assert_allclose(tab.tau[k], res.tau, atol=1e-12)
    eight = ro.RPPM.thesis()
    traj8 = ThesisTrajectory(start_pose(eight))
    tab8 = feedforward_table(
        eight.dynamics(), traj8, 1e-2, duration=30.0, passive_friction_rate=None
    )
    for k in (850, 1234, 2345):
        A = eight.wrench_matrix(traj8.pose(tab8.t[k]))
        np.testing.assert_allclose(A @ tab8.tau_dynamic[k], tab8.wrench[k], atol=1e-9)


def test_passive_friction_band_is_the_model_built_with_that_smoothing():
    """The table's passive-bearing friction ramped over ``passive_friction_rate`` equals the
    required wrench of a model whose own smoothing (``coulomb_velocity``) is that rate (the
    symbolic term, not the numeric swap the table makes); the drives' friction keeps the
    model's sharp sign."""
    from rppm_opt.models.mass_params import MassParams

    robot = ro.RPPM(mechanism="6bar", actuated=("e1", "s2", "e2"))
    mass = MassParams.calibrated()
    traj = ThesisTrajectory(start_pose(robot))
    tab = feedforward_table(robot.dynamics(mass), traj, 1e-2, duration=30.0,
                            passive_friction_rate=0.3)  # fmt: skip
    wide = robot.dynamics(mass.replace(coulomb_velocity=0.3))
    sharp = feedforward_table(robot.dynamics(mass), traj, 1e-2, duration=30.0,
                              passive_friction_rate=None)  # fmt: skip
    for k in (850, 1000, 1234, 2150, 2345):
        t = tab.t[k]
        w = wide.required_wrench(traj.sample(t), traj.velocity(t), traj.acceleration(t))
        np.testing.assert_allclose(tab.wrench[k], w, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(tab.tau_friction, sharp.tau_friction)
    assert np.abs(tab.wrench - sharp.wrench).max() > 0.1  # the wrists' 0.3 N m do differ
    with pytest.raises(ValueError, match="passive_friction_rate must be positive"):
        feedforward_table(robot.dynamics(mass), traj, 1e-2, 1.0, passive_friction_rate=0.0)


@pytest.mark.parametrize("actuated", [SIX, ("s1", "e1", "s2", "e2")])
def test_table_equals_per_sample_model_evaluation_self_consistent(actuated):
    """Self-consistency of the batch against the model: the table (vectorised trajectory
    sampling, one mapped call, body-by-body dynamics) equals a per-sample evaluation of the
    same model in another form, h from Lagrange's equations of the model's own kinetic
    energy (``tests.models.test_dynamics.lagrange_wrench_of_model_energy``), the trajectory
    called instant by instant and the distribution solved cycle by cycle, to 1e-12 (relative
    to the wrench's size, N m for the torques). It checks the batching, not the physics: the
    model's wrench is held against the link-by-link energy in tests/models/test_dynamics.py
    and against MuJoCo in tests/models/test_rotor_coupling.py."""
    from rppm_opt.problems import DistributionSolver, torque_limits

    robot = ro.RPPM(mechanism="6bar", actuated=actuated)
    dyn = robot.dynamics(PlantParams().mass)  # the calibrated machine's friction
    traj = ThesisTrajectory(start_pose(robot)).scaled(2.0)
    tab = feedforward_table(
        dyn, traj, 2e-3, duration=29.5, efficiency=False, passive_friction_rate=None
    )  # the model's own friction term
    w_ref = lagrange_wrench_of_model_energy(dyn, friction=True)
    solver = DistributionSolver(dyn.n, torque_limits(4.2, dyn.n), "minmax", n_rows=3)
    ks = range(0, tab.t.size, 7)
    for k in ks:
        t = tab.t[k]
        x, v, a = traj.sample(t), traj.velocity(t), traj.acceleration(t)
        w = np.array(w_ref(x, v, a)).ravel()
        np.testing.assert_allclose(tab.wrench[k], w, rtol=0, atol=1e-12 * max(1, abs(w).max()))
        A = robot.wrench_matrix(traj.pose(t))
        tau = np.linalg.solve(A, w) if dyn.n == 3 else solver.solve(A, w).tau
        tau = tau + dyn.actuated_friction(dyn.actuated_rates(x, v))
        np.testing.assert_allclose(tab.tau[k], tau, rtol=0, atol=1e-12)
    assert np.abs(tab.wrench).max() > 0.05  # the comparison saw a real motion


def test_vectorised_trajectory_samples_equal_per_instant_calls():
    """trajectory_samples on a grid equals sample/velocity/acceleration per instant, for the
    thesis trajectory (plain and time-scaled), waypoints, a hold and a generic trajectory."""
    from rppm_opt.planning.feedforward import trajectory_samples
    from rppm_opt.planning.trajectory import Hold

    robot = _six()
    s = start_pose(robot)

    class Generic(Trajectory):
        duration = 2.0

        def sample(self, t):
            return np.array([0.3 + 0.01 * np.sin(t), 0.22, 0.0])

    trajs = [ThesisTrajectory(s), ThesisTrajectory(s).scaled(3.0), _move(robot),
             _move(robot).scaled(1.7), Hold(s), Generic()]  # fmt: skip
    for traj in trajs:
        end = min(traj.duration, 60.0)
        t = np.concatenate([np.linspace(-0.5, end + 0.5, 4001), [0.1, 8.0, 20.0, 56.0]])
        x, v, a = trajectory_samples(traj, t)
        for got, call, tol in ((x, traj.sample, 1e-15), (v, traj.velocity, 1e-15),
                               (a, traj.acceleration, 1e-13)):  # fmt: skip
            np.testing.assert_allclose(got, [call(tk) for tk in t], rtol=0, atol=tol)


def test_feedforward_comparison_rows_are_the_runs_and_cached(tmp_path):
    """A comparison row holds the figures of the same simulate() run, and a second call
    reads the row back from its JSON file without running (the file is what it returns)."""
    from rppm_opt.studies.lab.calibrate import FF_KEYS, feedforward_comparison

    kw = dict(speeds=(3.0,), feedforwards=("model",), duration=8.6, cache_dir=tmp_path)
    (row,) = feedforward_comparison("pid", **kw)
    run = simulate(ro.RPPM(mechanism="6bar", actuated=SIX), "pid", "thesis", duration=8.6,
                   speed=3.0, feedforward="model", overrun_burst=None)  # fmt: skip
    for k in FF_KEYS:
        assert row[k] == pytest.approx(run.summary[k], rel=1e-12)
    (path,) = tmp_path.glob("feedforward-*.json")
    import json

    path.write_text(json.dumps({**json.loads(path.read_text()), "row": {**row, "stop": "x"}}))
    assert feedforward_comparison("pid", **kw)[0]["stop"] == "x"


def test_one_redundancy_batch_equals_the_solver_beyond_the_limits():
    """Where the 1-DOR layout's feed-forward exceeds tight limits, the batched min-max
    (crossings of the ratio lines) gives the per-cycle solver's reachable fraction and
    torques, to 1e-12, and the table reports the first time."""
    from rppm_opt.problems import DistributionSolver, torque_limits

    robot = ro.RPPM(mechanism="6bar", actuated=("s1", "e1", "s2", "e2"))
    dyn = robot.dynamics()
    traj = ThesisTrajectory(start_pose(robot)).scaled(3.0)
    lim = (np.array([-0.02, -0.03, -0.02, -0.05]), np.array([0.03, 0.02, 0.04, 0.02]))
    tab = feedforward_table(dyn, traj, 5e-3, duration=10.0, limits=lim, efficiency=False)
    assert not tab.ok and 8.0 / 3 < tab.exceeded_at < 16.0 / 3
    solver = DistributionSolver(4, torque_limits(lim, 4), "minmax", n_rows=3)
    beyond = 0
    for k in range(0, tab.t.size, 3):
        d = solver.solve(robot.wrench_matrix(traj.pose(tab.t[k])), tab.wrench[k])
        np.testing.assert_allclose(tab.tau_dynamic[k], d.tau, rtol=0, atol=1e-12)
        beyond += d.scale < 1
    assert beyond > 10
