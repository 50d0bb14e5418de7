"""Hybrid position/force control: sign conventions, the thesis experiment, loads, faults."""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.models.drives import DCMotor, MotorLaw
from rppm_opt.models.mass_params import BEARINGS
from rppm_opt.planning.trajectory import start_pose
from rppm_opt.problems import DistributionSolver
from rppm_opt.problems.distribution import Distribution, Status
from rppm_opt.runtime import simulate
from rppm_opt.runtime.control.base import Command, Controller, ControlState, Desired
from rppm_opt.runtime.control.hybrid import (
    FAULTS,
    FaultPolicy,
    HybridController,
    HybridGains,
    sensed_joint_torques,
)
from rppm_opt.runtime.control.wrench_profile import (
    ConstantWrench,
    RampWrench,
    StepWrench,
    WrenchProfile,
)
from rppm_opt.runtime.machines.scaling import LoadCellCalibration
from rppm_opt.runtime.machines.sim.machine import Faults, SensorParams
from rppm_opt.runtime.machines.sim.plant import PlantParams
from rppm_opt.studies.lab.experiments import THESIS_HYBRID

# The ideal machine (rigid gears, light friction, no cell filter or latency): these tests check
# the hybrid law against exact statics and its pre-calibration figures; the calibrated
# machine's hybrid run is in tests/studies/lab/test_calibrate.py.
IDEAL = {"plant": PlantParams.ideal(), "sensors": SensorParams.uncalibrated()}

SIX_BAR_1DOR = ("s1", "e1", "s2", "e2")
LOAD = np.array([20.0, 0.0, 0.5])  # external load on the platform: 20 N along x, 0.5 N m


def six_bar() -> ro.RPPM:
    return ro.RPPM(mechanism="6bar", actuated=SIX_BAR_1DOR)


class ConstantTorque(Controller):
    """Test controller: constant motor voltages, remembers the last state it saw."""

    name = "constant"

    def __init__(self, volts: np.ndarray) -> None:
        self.volts = np.asarray(volts, dtype=float)

    def configure(self, robot, period, motor) -> None:
        self.last = None

    def reset(self, state) -> None:
        pass

    def compute(self, state, desired) -> Command:
        self.last = state
        return Command(np.zeros_like(self.volts), self.volts.copy())


# -- profiles ----------------------------------------------------------------------------


def test_wrench_profiles_match_their_closed_forms():
    """Constant, step and ramp profiles give the wrench their definitions give."""
    w = np.array([3.0, -2.0, 0.5])
    assert np.array_equal(ConstantWrench(w)(7.0), w)
    assert np.array_equal(WrenchProfile.hold(w)(0.0), -w)
    step = StepWrench(1.0, w)
    assert np.array_equal(step(0.999), np.zeros(3)) and np.array_equal(step(1.0), w)
    ramp = RampWrench(1.0, 3.0, w, start=-w)
    assert np.allclose(ramp(0.0), -w) and np.allclose(ramp(5.0), w)
    assert np.allclose(ramp(2.5), -w + (w - -w) * 0.75)
    with pytest.raises(ValueError):
        RampWrench(2.0, 1.0, w)


# -- sign conventions --------------------------------------------------------------------


def test_sensed_torques_equal_the_motor_torques_at_rest():
    """At rest under constant torques and a balancing load, the cells give back the torques."""
    robot = ro.RPPM.thesis()
    start = start_pose(robot)
    plant = PlantParams.frictionless()
    motor = plant.motor
    tau_cmd = np.array([0.6, -0.4, 0.3, 0.5, -0.2, 0.35])  # has an internal-force part
    volts = MotorLaw.of(motor).voltage(np.zeros(6), tau_cmd)
    tau_true = motor.output_torque(motor.steady_current(volts, np.zeros(6)))  # eta = 0.8
    A = robot.wrench_matrix(start)
    load = -A @ tau_true  # the platform stays at rest
    ctrl = ConstantTorque(volts)
    run = simulate(
        robot, ctrl, "hold", duration=0.3, plant=plant, sensors=SensorParams.ideal(),
        external_wrench=load, overrun_burst=None,
    )  # fmt: skip
    assert run.stop_reason == "completed"
    state = ctrl.last
    tau_sensed = sensed_joint_torques(robot, state.pose, state.wrist_forces)
    assert np.allclose(tau_sensed, tau_true, atol=5e-3)
    # the resultant of the cells (force of the branches on the platform) balances the load
    assert np.allclose(state.wrist_forces.sum(axis=0), -load[:2], atol=0.03)


def test_internal_force_stays_in_the_null_space():
    """A requested internal force changes the torques but not the wrench they apply."""
    robot = ro.RPPM.thesis()
    pose = start_pose(robot)
    wrench = np.array([-5.0, 2.0, 0.1])
    internal = np.array([0.3, -0.1, 0.2, 0.0, 0.4, -0.2])
    ctrl = HybridController(wrench=wrench, internal=internal, policy=FaultPolicy(stale_cycles=None))
    ctrl.configure(robot, 1e-3, DCMotor.regular())
    q = np.array([robot.ik(pose)[j] for j in robot.actuated])
    state = ControlState(0.0, q, np.zeros(6), pose, np.zeros((3, 2)), robot.ik(pose))
    ctrl.reset(state)
    ctrl.compute(state, Desired(0.0, pose, q, np.zeros(6)))
    A = robot.wrench_matrix(pose)
    assert np.allclose(A @ ctrl.desired_torques, wrench, atol=1e-9)
    _, _, vt = np.linalg.svd(A)
    null = vt[3:].T  # independent null-space basis
    plain = DistributionSolver(6, 4.2).solve(A, wrench).tau
    assert np.allclose(null.T @ (ctrl.desired_torques - plain), null.T @ internal, atol=1e-9)


# -- the thesis experiment ---------------------------------------------------------------


def _pid_and_hybrid(duration: float, **hybrid) -> tuple[dict, dict]:
    robot = six_bar()
    kw = {"duration": duration, "seed": 0, "overrun_burst": None, **IDEAL}  # the box is shared
    pid = simulate(robot, "pid", "thesis", **kw).summary
    hyb = simulate(robot, HybridController(**hybrid), "thesis", **kw)
    return pid, hyb.summary


def test_hybrid_lowers_the_peak_wrist_force_of_the_redundant_six_bar():
    """6-bar 1-DOR, zero desired force: the hybrid squeezes the platform far less than PID."""
    pid, hyb = _pid_and_hybrid(10.0)
    assert pid["stop_reason"] == hyb["stop_reason"] == "completed"
    assert hyb["max_wrist_force_n"] < 0.5 * pid["max_wrist_force_n"]
    assert hyb["max_sensed_torque_nm"] < THESIS_HYBRID["max_sensed_torque_nm"]
    assert hyb["max_voltage_v"] < THESIS_HYBRID["max_voltage_v"]
    assert hyb["max_joint_error_rad"] < 0.05
    assert hyb["dist_status_counts"]["optimal"] == hyb["cycles"]


@pytest.mark.slow
def test_thesis_hybrid_experiment_full_run():
    """The full 59 s thesis hybrid run beside the thesis's figures and the PID run."""
    pid, hyb = _pid_and_hybrid(59.0)
    assert hyb["stop_reason"] == "completed" and hyb["cycles"] == 59001
    assert hyb["max_wrist_force_n"] < THESIS_HYBRID["max_wrist_force_n"]
    assert hyb["max_wrist_force_n"] < 0.5 * pid["max_wrist_force_n"]
    assert hyb["max_joint_error_rad"] < 1.5 * THESIS_HYBRID["max_joint_error_rad"]
    assert hyb["max_orientation_error_rad"] < 1.5 * THESIS_HYBRID["max_orientation_error_rad"]
    assert hyb["max_voltage_v"] < THESIS_HYBRID["max_voltage_v"]


# -- the 8-bar holding a load --------------------------------------------------------------


def _held(method: str, duration: float, **kw):
    robot = ro.RPPM.thesis()
    ctrl = HybridController(wrench=WrenchProfile.hold(LOAD), method=method, **kw)
    return simulate(
        robot, ctrl, "thesis", duration=duration, external_wrench=LOAD, seed=1,
        overrun_burst=None, **IDEAL,
    )  # fmt: skip


def test_eight_bar_holds_a_load_while_tracking():
    """8-bar, all six: the cells measure the load while the platform follows the trajectory.

    Two independent checks: Newton-Euler on the simulated platform (the true wrist forces
    plus the load accelerate its mass and inertia), and the measured wrench against the
    true one within the sensor model's budget, cycle by cycle (gain error on each channel's
    force, noise and quantisation twice for the tare, the FDS pose error in the arms).
    """
    run = _held("minmax", 9.5, force_space="internal")  # the uncalibrated machine, IDEAL
    s = run.summary
    assert s["stop_reason"] == "completed"
    assert s["max_joint_error_rad"] < 0.03 and s["max_position_error_m"] < 3e-3
    assert s["peak_tau_des_to_pinv_ratio"] < 0.8
    assert s["dist_solve_us"]["p99"] > 0 and s["dist_warm_hits"] > 0.99 * s["cycles"]

    log = run.log[run.log.t > 0.5]
    robot, sensors = ro.RPPM.thesis(), IDEAL["sensors"]
    mass = IDEAL["plant"].mass
    # the wrist bearings' friction torques act on the platform beside the wrist forces
    wrist_friction = sum(
        np.broadcast_to(mass.bearing_coulomb, (9,))[BEARINGS.index(f"w{j}")] for j in robot.branches
    )
    assert np.allclose(mass.platform_com, 0.0)  # centre of mass at the platform centre
    ws = [f"w{j}" for j in robot.branches]
    f_true = np.stack([log[[f"fx_true_{w}", f"fy_true_{w}"]].to_numpy() for w in ws], 1)
    pose_true = log[["x_true", "y_true", "phi_true"]].to_numpy()
    pose_fds = log[["x", "y", "phi"]].to_numpy()
    arms_true = np.array([robot.wrists(ro.Pose(*p)) - p[:2] for p in pose_true])
    arms_fds = np.array([robot.wrists(ro.Pose(*p)) - p[:2] for p in pose_fds])

    def moment(arms, f):
        return np.sum(arms[..., 0] * f[..., 1] - arms[..., 1] * f[..., 0], axis=1)

    # Newton-Euler on the platform: the true wrist forces and the load accelerate it. The
    # pose is sampled every 1 ms and the forces are those of the last 0.25 ms physics
    # step, so both sides are averaged over 10 ms windows before they are compared.
    acc = np.diff(pose_true, 2, axis=0) / 1e-6
    residual = np.column_stack(
        [
            f_true.sum(1)[1:-1] + LOAD[:2] - mass.platform_mass * acc[:, :2],
            moment(arms_true, f_true)[1:-1] + LOAD[2] - mass.platform_inertia * acc[:, 2],
        ]
    )
    n = len(residual) // 10 * 10
    windowed = residual[:n].reshape(-1, 10, 3).mean(1)
    assert np.abs(windowed[:, :2]).max() < 0.02  # N, of a 20 N load
    assert np.abs(windowed[:, 2]).max() < wrist_friction + 1e-3  # N m, of 0.5 N m

    # the cells against the truth, within the sensor model's budget: per channel the gain
    # error on its force, noise (5 sigma) and quantisation twice (reading and tare); the
    # moment also carries the FDS pose error in the arms
    measured = log[["wrench_m_fx", "wrench_m_fy", "wrench_m_mz"]].to_numpy()
    q = LoadCellCalibration().newtons_per_count
    gain = sensors.cell_gain_error * np.abs(f_true)  # (rows, wrists, 2 channels)
    eps = np.linalg.norm(gain + 2 * (5 * sensors.cell_noise_n + q), axis=2)
    f_abs, r_abs = np.linalg.norm(f_true, axis=2), np.linalg.norm(arms_true, axis=2)
    arm_error = np.linalg.norm(arms_fds - arms_true, axis=2)
    f_err = np.linalg.norm(measured[:, :2] - f_true.sum(1), axis=1)
    m_err = measured[:, 2] - moment(arms_true, f_true)
    assert np.all(f_err <= eps.sum(1))
    assert np.all(np.abs(m_err) <= np.sum(r_abs * eps + arm_error * (f_abs + eps), axis=1))
    # noise averages out over the run: the mean moment error is within the bias budget
    # (gain errors, tare quantisation, arm errors), here 3 % of the held 0.5 N m
    bias = np.sum(r_abs * (np.linalg.norm(gain, axis=2) + 2 * q) + arm_error * f_abs, axis=1)
    assert abs(m_err.mean()) <= bias.mean()
    assert abs(m_err.mean()) < 0.05 * LOAD[2]


def test_minmax_lowers_the_peak_torque_and_qp_has_no_jumps():
    """Holding the load: min-max peak torque below the pseudo-inverse's; qp changes smoothly."""
    runs = {m: _held(m, 1.0).summary for m in ("minmax", "pinv", "qp")}
    assert all(s["stop_reason"] == "completed" for s in runs.values())
    assert runs["minmax"]["max_torque_nm"] < runs["pinv"]["max_torque_nm"]
    assert runs["minmax"]["peak_tau_des_nm"] < 0.8 * runs["pinv"]["peak_tau_des_nm"]
    assert runs["qp"]["peak_tau_des_nm"] < 1.03 * runs["minmax"]["peak_tau_des_nm"]
    assert runs["qp"]["max_tau_des_step_nm"] < 0.01


@pytest.mark.slow
def test_eight_bar_full_thesis_trajectory_with_the_load():
    """The whole 59 s trajectory under the load: min-max vs pinv peaks, qp without jumps."""
    runs = {m: _held(m, 59.0, force_space="internal").summary for m in ("minmax", "pinv", "qp")}
    assert all(s["stop_reason"] == "completed" for s in runs.values())
    mm, pv, qp = runs["minmax"], runs["pinv"], runs["qp"]
    assert mm["max_joint_error_rad"] < 0.03 and mm["max_position_error_m"] < 3e-3
    assert mm["peak_tau_des_nm"] < 0.8 * pv["peak_tau_des_nm"]
    assert mm["max_torque_nm"] < 0.85 * pv["max_torque_nm"]
    assert mm["max_tau_des_step_nm"] > 0.1  # the LP's vertex switches jump ...
    assert qp["max_tau_des_step_nm"] < 0.02  # ... the regularised QP's do not
    assert qp["peak_tau_des_nm"] < 1.03 * mm["peak_tau_des_nm"]


# -- faults --------------------------------------------------------------------------------


def _fault_run(ctrl, **kw):
    return simulate(six_bar(), ctrl, "thesis", duration=1.0, overrun_burst=None, **kw)


def _assert_named_stop(run, reason: str, at: float):
    s = run.summary
    assert s["stop_reason"] == reason, s["stop_detail"]
    assert not s["amplifiers_enabled_at_end"]
    assert not run.machine.plant.amplifiers_on
    t = run.log.t.to_numpy()
    assert np.isfinite(t).all() and t[-1] >= at and np.allclose(np.diff(t), 1e-3)


def test_load_cell_dropout_falls_back_then_stops():
    """A cell that reads 0 V: force loop frozen for the grace period, then a named stop."""
    ctrl = HybridController(policy=FaultPolicy(grace_cycles=40, stale_cycles=30))
    run = _fault_run(ctrl, faults=Faults(cell_dropout_at=0.3, cell_channel=2))
    _assert_named_stop(run, "load_cell_dropout", 0.3)
    log = run.log
    fault = log.fault.to_numpy()
    assert np.sum(fault == 1 + FAULTS.index("load_cell_dropout")) == 39  # then the stop
    frozen = log[fault > 0][[f"tau_force_{j}" for j in SIX_BAR_1DOR]].to_numpy()
    assert np.ptp(frozen, axis=0).max() == 0.0  # the force term held, not integrating


def test_saturated_load_cell_stops_at_once():
    """A cell at the conditioner rail never reaches the controller: the loop stops."""
    run = _fault_run(HybridController(), faults=Faults(cell_saturate_at=0.2, cell_channel=1))
    _assert_named_stop(run, "saturated_reading", 0.199)
    assert run.log.t.iloc[-1] < 0.2015


def test_wrench_beyond_capacity_is_scaled_then_stops():
    """A push beyond the layout's reach: torques scaled within limits, then a named stop."""
    ctrl = HybridController(wrench=StepWrench(0.2, [400.0, 0.0, 0.0]))
    run = _fault_run(ctrl)
    _assert_named_stop(run, "wrench_beyond_capacity", 0.2)
    log = run.log
    over = log[log.fault > 0]
    assert len(over) == FaultPolicy().grace_cycles - 1 and over.t.min() >= 0.2 - 1e-9
    tau_des = over[[f"tau_des_{j}" for j in SIX_BAR_1DOR]].to_numpy()
    assert np.abs(tau_des).max() <= 4.2 * (1 + 1e-9)
    assert np.all(over.dist_scale < 1.0) and np.allclose(over.dist_ratio, 1.0)


class _FailingSolver:
    """Wraps a solver; returns SOLVER_FAILURE in cycles [start, stop) (counted by calls)."""

    def __init__(self, inner, start: int, stop: int) -> None:
        self.inner, self.start, self.stop, self.calls = inner, start, stop, 0

    def reset(self) -> None:
        self.inner.reset()

    def solve(self, A, w) -> Distribution:
        self.calls += 1
        if self.start <= self.calls < self.stop:
            if self.calls % 2:
                raise RuntimeError("injected solver crash")
            return Distribution(np.full(A.shape[1], np.nan), np.nan, Status.SOLVER_FAILURE,
                                0.0, (), None, 0.0, "minmax", "injected")  # fmt: skip
        return self.inner.solve(A, w)

    def solve_into(self, A, w, tau) -> tuple:
        d = self.solve(A, w)  # the same injected failures on the per-cycle call
        tau[:] = d.tau
        return d.status, d.max_ratio, d.scale


class _FailingHybrid(HybridController):
    def __init__(self, start: int, stop: int, **kw) -> None:
        super().__init__(**kw)
        self.window = (start, stop)

    def _make_solver(self, n, m):
        return _FailingSolver(super()._make_solver(n, m), *self.window)


def test_solver_failure_takes_the_pseudo_inverse_then_stops():
    """A failing solver: pseudo-inverse torques for the grace period, then a named stop."""
    ctrl = _FailingHybrid(300, 10**9, wrench=[5.0, 0.0, 0.0])
    run = _fault_run(ctrl)
    _assert_named_stop(run, "distribution_failure", 0.3)
    log = run.log
    failed = log[log.fault == 1 + FAULTS.index("distribution_failure")]
    assert len(failed) == FaultPolicy().grace_cycles - 1
    robot = six_bar()
    for _, row in failed.iloc[::10].iterrows():
        A = robot.wrench_matrix(ro.Pose(row.x, row.y, row.phi))
        pinv = np.linalg.pinv(A) @ np.array([5.0, 0.0, 0.0])
        assert np.allclose(row[[f"tau_des_{j}" for j in SIX_BAR_1DOR]].to_numpy(float), pinv)


def test_a_transient_solver_failure_is_ridden_out():
    """A solver that fails for fewer cycles than the grace period does not stop the run."""
    ctrl = _FailingHybrid(300, 320, wrench=[5.0, 0.0, 0.0])
    run = _fault_run(ctrl)
    assert run.stop_reason == "completed"
    assert run.summary["fault_cycles"]["distribution_failure"] == 20


def test_gains_are_configurable():
    """Gains reach the PD and the force term; the thesis's are the default."""
    assert HybridController().hybrid_gains == HybridGains(100.0, 20.0, 0.875)
    ctrl = HybridController(HybridGains(kp=50.0, kv=10.0, kf=0.5))
    assert (ctrl.gains.kp, ctrl.gains.kv, ctrl.gains.ki) == (50.0, 10.0, 0.0)
    with pytest.raises(ValueError):
        HybridController(method="bfgs")


def test_hybrid_demo_writes_its_figures(tmp_path):
    """The demo's short run writes its figures and measures the load it holds."""
    from rppm_opt.cli.demo import DEMO_LOAD, run_hybrid_demo

    s = run_hybrid_demo(tmp_path, duration=1.5)
    assert s["stop_reason"] == "completed"
    for name in ("hybrid_sensed_torques.png", "hybrid_distribution.png", "hybrid_wrench.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    measured, load = np.asarray(s["mean_measured_wrench"]), -np.array(DEMO_LOAD)
    assert np.allclose(measured[:2], load[:2], atol=0.2)
    # the cells see forces only: up to one dry-friction torque per wrist of the held moment
    # passes through the wrist bearings of the (calibrated) demo machine instead
    mass = PlantParams().mass
    wrists = sum(mass.bearing_coulomb[BEARINGS.index(f"w{j}")] for j in (1, 2, 3))
    assert abs(measured[2] - load[2]) <= 0.2 + wrists
    assert s["peak_tau_des_to_pinv_ratio"] < 1.0


@pytest.mark.integration
def test_a_joint_limited_to_zero_holds_the_load_on_the_others():
    """8-bar, all six, e3 limited to 0 N m (a locked actuator): the held load is distributed
    over the other five for the whole run; the distribution never asks e3 for torque and its
    peak torque is the LP optimum of the five-joint problem (HiGHS, formulated here)."""
    from scipy.optimize import linprog

    limits = np.array([4.2] * 5 + [0.0])
    robot = ro.RPPM.thesis()
    ctrl = HybridController(wrench=WrenchProfile.hold(LOAD), method="minmax", limits=limits)
    run = simulate(
        robot, ctrl, "thesis", duration=0.5, external_wrench=LOAD, seed=1, overrun_burst=None
    )
    assert run.stop_reason == "completed", run.summary["stop_detail"]
    log = run.log
    tau_des = log[[f"tau_des_{j}" for j in robot.actuated]].to_numpy()
    assert np.all(tau_des[:, 5] == 0.0)
    # the last cycle's distribution against an independent LP: min s, A tau = w, |tau| <= s
    last = log.iloc[-1]
    A = robot.wrench_matrix(ro.Pose(last.x, last.y, last.phi))[:, :5]
    c = np.r_[np.zeros(5), 1.0]
    a_ub = np.block([[np.eye(5), -np.ones((5, 1))], [-np.eye(5), -np.ones((5, 1))]])
    lp = linprog(c, a_ub, np.zeros(10), np.c_[A, np.zeros(3)], LOAD, bounds=[(None, None)] * 6)
    assert lp.status == 0
    assert np.abs(tau_des[-1, :5]).max() == pytest.approx(lp.x[-1], rel=1e-9)
