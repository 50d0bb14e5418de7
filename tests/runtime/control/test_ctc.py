"""Computed-torque control in task space: its gains, its wrench, its distribution, its runs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

import rppm_opt as ro
from rppm_opt.errors import InvalidSettingError
from rppm_opt.models.mass_params import MassParams
from rppm_opt.planning.trajectory import WaypointTrajectory, start_pose
from rppm_opt.runtime import simulate
from rppm_opt.runtime.control.ctc import CTCController, CTCGains
from rppm_opt.runtime.machines.sim.machine import SensorParams
from rppm_opt.runtime.machines.sim.plant import PlantParams
from rppm_opt.runtime.run import controller_names, make_controller, make_machine

IDEAL = {"plant": PlantParams.ideal(), "sensors": SensorParams.ideal(), "overrun_burst": None}


def _move(robot, t0=0.1, t1=0.6):
    p0 = start_pose(robot)
    return WaypointTrajectory(
        [(p0.x, p0.y, p0.phi), (p0.x + 0.03, p0.y - 0.02, p0.phi + 0.1)], [t0, t1]
    )


def _configured(robot, **kw) -> CTCController:
    ctrl = CTCController(**kw)
    ctrl.configure(robot, 1e-3, make_machine(robot).motor)
    return ctrl


# -- settings -------------------------------------------------------------------------------


def test_gains_follow_the_critically_damped_rule():
    """Kp = wn^2 and Kd = 2 zeta wn, wn = 2 pi f: the error dynamics' poles (roots of
    s^2 + Kd s + Kp) are a double root at -wn for zeta = 1."""
    g = CTCGains(bandwidth_hz=7.0)
    roots = np.roots([1.0, g.kd, g.kp])
    assert np.allclose(roots, -2 * np.pi * 7.0, rtol=1e-6)
    assert CTCGains(3.0, damping=0.5).kd == pytest.approx(2 * 0.5 * 2 * np.pi * 3.0)


@pytest.mark.parametrize(
    ("kwargs", "quoted"),
    [({"bandwidth_hz": 0.0}, "0.0"), ({"bandwidth_hz": -2.0}, "-2.0"),
     ({"bandwidth_hz": float("nan")}, "nan"), ({"damping": 0}, "0")],
)  # fmt: skip
def test_non_positive_gains_are_named(kwargs, quoted):
    with pytest.raises(InvalidSettingError, match=quoted):
        CTCGains(**kwargs)


def test_unknown_controller_lists_the_names():
    with pytest.raises(InvalidSettingError) as info:
        make_controller("computed-torque")
    for name in ("ctc", "preload", "hybrid-internal", "pid", "hybrid"):
        assert name in str(info.value)
    assert {"ctc", "preload", "hybrid-internal"} <= set(controller_names())


def test_bad_settings_are_named():
    with pytest.raises(InvalidSettingError, match="'fast'"):
        CTCController(feedforward="fast")
    with pytest.raises(InvalidSettingError, match="-5"):
        CTCController(rate_cutoff_hz=-5)


# -- the law's wrench against the model ----------------------------------------------------


def test_wrench_is_the_models_inverse_dynamics_on_the_desired_motion():
    """With the platform on its desired motion (e = 0, edot = 0) the law's wrench is the
    model's required wrench ``M a + h + w_f`` (Dynamics.required_wrench): constant
    acceleration, so the desired poses' second difference is exact; frictionless model so
    the lagged first difference in the bearings' term does not enter."""
    robot = ro.RPPM.preset("6bar-1dor")
    mass = MassParams.thesis(robot.geometry).frictionless()
    ctrl = _configured(robot, mass=mass)
    dyn = robot.dynamics(mass)
    T = 1e-3
    x0, v, a = np.array([0.25, 0.2, -0.1]), np.array([0.05, -0.03, 0.2]), np.array([0.4, 0.3, -1.0])
    traj = [x0 + v * (-k * T) + 0.5 * a * (k * T) ** 2 for k in range(4)]  # t = 0, -T, ...
    vel = v  # the twist at t = 0
    A = robot.wrench_matrix(x0)
    qdot = A.T @ vel  # J_a xdot
    vdf = (traj[0] - traj[1]) / T  # the filter settled on the first difference
    out = ctrl.terms(x0, qdot, qdot, traj[0], traj[1], traj[2], traj[3], vdf, 3.0)
    w = np.asarray(out[1]).ravel()
    e = np.asarray(out[4]).ravel()
    assert np.allclose(e, 0.0, atol=1e-15)
    assert np.allclose(np.asarray(out[6]).ravel(), vel, rtol=1e-9)  # twist from the rates
    # the desired twist enters only through edot = vdf_new - twist, here v(-T/2) - v
    edot = (traj[0] - traj[1]) / T - vel
    ref = dyn.required_wrench(x0, vel, a + ctrl.gains.kd * edot)
    assert np.allclose(w, ref, rtol=1e-6, atol=1e-9)


def test_distribution_is_the_min_max_lp_and_delivers_the_wrench():
    """A short run on the 1-DOR 6-bar: the logged distributed torques deliver the logged
    wrench (A tau = w at the FDS pose) and their largest ratio to the bounds equals the
    min-max LP's optimum (scipy's HiGHS) on sampled cycles."""
    robot = ro.RPPM.preset("6bar-1dor")
    run = simulate(robot, "ctc", _move(robot), duration=0.8, **IDEAL)
    assert run.stop_reason == "completed"
    probe = _configured(robot)
    lo, hi = probe.bounds
    L = run.log_table
    pose, w = (
        L.block("pose"),
        np.column_stack([L.column(c) for c in ("wrench_fx", "wrench_fy", "wrench_mz")]),
    )
    tau = np.column_stack([L.column(f"tau_dist_{j}") for j in robot.actuated])
    n = len(robot.actuated)
    for k in range(50, L.rows, 97):
        A = robot.wrench_matrix(pose[k])
        assert np.allclose(A @ tau[k], w[k], atol=1e-9 * max(1.0, np.abs(w[k]).max()))
        # min s  s.t.  A tau = w, s lo <= tau <= s hi
        c = np.r_[np.zeros(n), 1.0]
        A_ub = np.block([[np.eye(n), -hi[:, None]], [-np.eye(n), lo[:, None]]])
        res = linprog(c, A_ub, np.zeros(2 * n), np.c_[A, np.zeros(3)], w[k],
                      bounds=[(None, None)] * n + [(0, None)], method="highs")  # fmt: skip
        ratio = max(np.max(tau[k] / hi), np.max(tau[k] / lo))
        assert ratio == pytest.approx(res.fun, rel=1e-6, abs=1e-9)


# -- runs -------------------------------------------------------------------------------


def _max_error(run):
    return run.summary["max_joint_error_rad"]


def test_ctc_on_the_ideal_machine_tracks_far_better_than_the_pid():
    """On the ideal machine with the exact model the task-space law's joint error is more
    than ten times below the thesis PID's (the PID on the same move, same machine)."""
    robot = ro.RPPM.preset("6bar")
    traj = _move(robot)
    exact = MassParams.thesis(robot.geometry)  # the ideal plant's masses
    ctc = simulate(robot, CTCController(mass=exact), traj, duration=0.8, **IDEAL)
    pid = simulate(robot, "pid", traj, duration=0.8, **IDEAL)
    assert ctc.stop_reason == pid.stop_reason == "completed"
    assert _max_error(ctc) < 0.1 * _max_error(pid)
    assert ctc.summary["true_max_position_error_m"] < 0.1 * pid.summary["true_max_position_error_m"]


def test_ctc_error_shrinks_with_the_period_and_with_the_models_exactness():
    """At a low bandwidth (5 Hz, where the law's own discretisation dominates the error)
    halving the period shrinks the error; a model with the wrong friction (the calibrated
    machine's gears on the ideal plant) makes it larger."""
    robot = ro.RPPM.preset("6bar")
    traj = _move(robot)
    exact = MassParams.thesis(robot.geometry)
    errs = [
        _max_error(simulate(robot, CTCController(CTCGains(5.0), mass=exact), traj,
                            duration=0.8, period=period, **IDEAL))
        for period in (2e-3, 1e-3, 5e-4)
    ]  # fmt: skip
    assert errs[0] > errs[1] > errs[2]
    wrong = simulate(robot, CTCController(CTCGains(5.0)), traj, duration=0.8, **IDEAL)
    assert _max_error(wrong) > 2 * errs[1]


def test_fused_cycle_equals_step_by_step():
    """The fused law (warm facet check, the solver on a miss) and compute() give the same
    commands over a run (to rounding)."""
    robot = ro.RPPM.preset("6bar-1dor")
    traj = _move(robot)
    runs = [simulate(robot, "ctc", traj, duration=0.5, fused=f, **IDEAL) for f in (False, True)]
    assert runs[0].summary["cycle"] == "python" and runs[1].summary["cycle"] == "fused-casadi"
    a, b = (r.log_table.block("v") for r in runs)
    assert a.shape == b.shape
    assert np.allclose(a, b, rtol=1e-9, atol=1e-9)
