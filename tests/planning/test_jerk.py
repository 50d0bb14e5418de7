"""Jerk-limited path following (:func:`rppm_opt.planning.jerk.plan_path_jerk`).

Each property against something the solver does not give: the path jerk by third
differences of ``s(t)`` recovered from the sampled poses of a straight line (where ``s``
is the pose's projection on the line); the closed-form least time of a pure jerk limit,
``(32 / J)^(1/3)``, which a small bound must approach (second order in the grid step);
the torque rate by finite differences of the model's own ``Dynamics.inverse_dynamics``
on a uniform re-sampling, and the torque limits by the same inverse dynamics between the
grid points (as ``test_plans_feasible.py`` does); the acceleration, which steps at every
grid point of the time-optimal plan and is continuous in the jerk-limited one.
"""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import InvalidSettingError
from rppm_opt.planning import Path, plan_path
from rppm_opt.planning.jerk import measure_motion, min_jerk_duration, plan_path_jerk

TAU = 4.2
A, B = np.array([0.28, 0.20, 0.0]), np.array([0.33, 0.24, 0.1])
PEER = [(0.27, 0.20, 0.0), (0.31, 0.24, 0.1), (0.34, 0.21, 0.0), (0.30, 0.18, -0.1),
        (0.27, 0.22, 0.05)]  # fmt: skip


@pytest.fixture(scope="module")
def six():
    return ro.RPPM.preset("6bar")


@pytest.fixture(scope="module")
def line():
    return Path.line(tuple(A), tuple(B))


def _s_of_poses(x: np.ndarray) -> np.ndarray:
    """The path parameter of poses on the line from A to B (their projection)."""
    d = B - A
    return (x - A) @ d / (d @ d)


def test_jerk_bound_holds_on_the_poses_third_differences(six, line):
    J = 1500.0
    plan = plan_path_jerk(six, line, jerk=J, grid=30)
    assert plan.ok, plan.message
    t = np.linspace(0.0, plan.duration, 3001)
    x = plan.state(t)[0]
    s = _s_of_poses(x)
    assert np.allclose(x, A + s[:, None] * (B - A), atol=1e-12)  # on the line
    d3 = np.diff(s, 3) / (t[1] - t[0]) ** 3
    assert np.abs(d3).max() <= J * (1 + 1e-4)  # rounding of s at this step: ~1e-5 of J
    assert np.abs(d3).max() >= 0.99 * J  # the bound is active somewhere
    # the acceleration is continuous: its change over a step shrinks with the step
    du = [np.abs(np.diff(plan.state(np.linspace(0, plan.duration, m))[2], axis=0)).max()
          for m in (1001, 4001)]  # fmt: skip
    assert du[1] < 0.3 * du[0]
    # the time-optimal plan's steps at its grid points: no such shrinking
    free = plan_path(six, line, grid=30)
    dv = [np.abs(np.diff(free.state(np.linspace(0, free.duration, m))[2], axis=0)).max()
          for m in (1001, 4001)]  # fmt: skip
    assert dv[1] > 0.9 * dv[0]
    # the planner's own measurement agrees with the poses'
    assert plan.rates.max_jerk == pytest.approx(np.abs(d3).max(), rel=1e-3)


def test_small_jerk_bound_approaches_the_closed_form_at_second_order(six, line):
    """Far below what the torques allow, only the jerk limits: the bang-bang optimum
    ``+J, -J, +J`` over ``T/4, T/2, T/4`` takes ``(32 / J)^(1/3)``."""
    J = 20.0
    exact = min_jerk_duration(J)
    assert exact == pytest.approx((32 / J) ** (1 / 3))
    err = []
    for grid in (20, 40):
        plan = plan_path_jerk(six, line, jerk=J, grid=grid)
        assert plan.ok, plan.message
        assert plan.duration >= exact * (1 - 1e-9)  # no motion is faster
        assert plan.check.max_torque_ratio < 0.1  # the torques are far from their limits
        err.append(plan.duration / exact - 1)
    assert err[1] < 1e-3
    assert err[1] < err[0] / 3  # second order: a quarter, with the switching points' share


def test_limited_duration_is_at_least_the_unlimited_and_tends_to_it(six):
    path = Path.waypoints(PEER)
    durations = []
    for J in (300.0, 3000.0, 3e4):
        plan = plan_path_jerk(six, path, jerk=J, grid=40)
        assert plan.ok, plan.message
        assert plan.rates.max_jerk <= J
        assert plan.duration >= min_jerk_duration(J)
        durations.append(plan.duration)
        unlimited = plan.unlimited_duration
    assert unlimited == pytest.approx(plan_path(six, path, grid=40).duration, rel=1e-9)
    assert durations[0] > durations[1] > durations[2]
    assert durations[1] > unlimited
    # a large bound: within 1 % of the unlimited plan (the rest is the two grids' error)
    assert abs(durations[2] / unlimited - 1) < 0.01


def test_torques_within_limits_between_grid_points_by_inverse_dynamics(six):
    plan = plan_path_jerk(six, Path.waypoints(PEER), jerk=2000.0, grid=30)
    assert plan.ok and plan.check.ok
    dyn = six.dynamics()
    sub = np.arange(20) / 20
    t = np.append((plan.t[:-1, None] + np.diff(plan.t)[:, None] * sub).ravel(), plan.duration)
    x, v, u = plan.state(t)
    worst = 0.0
    for k in range(t.size):
        r = dyn.inverse_dynamics(x[k], v[k], u[k], limits=TAU)
        assert r.ok, (t[k], r.status, r.scale)
        assert np.abs(r.command).max() <= TAU * (1 + 1e-12)
        worst = max(worst, r.max_ratio)
    assert worst > 0.999, worst  # at its limits somewhere


def test_torque_rate_bound_holds_by_inverse_dynamics_differences(six):
    R = 100.0
    path = Path.waypoints(PEER)
    plan = plan_path_jerk(six, path, torque_rate=R, grid=30, friction=False)
    assert plan.ok, plan.message
    dyn = six.dynamics()
    t = np.linspace(0.0, plan.duration, 1501)
    x, v, u = plan.state(t)
    tau = np.array([dyn.inverse_dynamics(x[k], v[k], u[k], limits=TAU, friction=False).tau
                    for k in range(t.size)])  # fmt: skip
    rate = np.abs(np.diff(tau, axis=0)) / np.diff(t)[:, None]
    # a difference quotient is the mean rate over its step: at most the largest rate
    assert rate.max() <= R * (1 + 1e-6)
    assert rate.max() >= 0.98 * R  # the bound is active
    assert plan.duration > plan.unlimited_duration * 1.05  # and it costs time
    # the time-optimal plan's torques step at its grid points
    free = plan_path(six, path, grid=30, friction=False)
    assert np.isinf(measure_motion(free).max_jerk)
    assert measure_motion(free).accel_jump > 10 * plan.rates.accel_jump


@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf"), "10", True])
@pytest.mark.parametrize("name", ["jerk", "torque_rate"])
def test_a_bound_that_is_not_positive_and_finite_is_refused(six, line, name, value):
    with pytest.raises(InvalidSettingError, match=name.replace("_", " ")) as exc:
        plan_path_jerk(six, line, **{name: value})
    assert repr(value) in str(exc.value)


def test_no_bound_or_a_redundant_layout_for_the_torque_rate_is_refused(six, line):
    with pytest.raises(InvalidSettingError, match="needs a jerk or a torque_rate"):
        plan_path_jerk(six, line)
    with pytest.raises(InvalidSettingError, match="non-redundant"):
        plan_path_jerk(ro.RPPM.preset("6bar-1dor"), line, torque_rate=10.0)
    with pytest.raises(InvalidSettingError, match="max_duration"):
        plan_path_jerk(six, line, jerk=10.0, max_duration=-1.0)


def test_a_bound_no_motion_meets_in_time_is_infeasible(six, line):
    # the first stage's verdict passes through: a load the limits cannot hold
    held = plan_path_jerk(six, line, jerk=100.0, load=(200.0, 0.0, 0.0), grid=20)
    assert held.status == "infeasible" and "cannot hold the load" in held.message
    # the closed form alone: 10 1/s^3 needs 1.474 s
    plan = plan_path_jerk(six, line, jerk=10.0, max_duration=1.0, grid=20)
    assert plan.status == "infeasible" and not plan.ok
    assert "jerk bound 10 1/s^3" in plan.message and "1.474" in plan.message
    assert "max_duration 1 s" in plan.message
    # the solved motion: the torque limits and the jerk together
    free = plan_path(six, line, grid=20)
    J = 3.0 * 32 / free.duration**3  # its closed form is shorter than the plan
    ok = plan_path_jerk(six, line, jerk=J, grid=20)
    assert ok.ok and ok.duration > min_jerk_duration(J)
    late = plan_path_jerk(six, line, jerk=J, grid=20, max_duration=0.999 * ok.duration)
    assert late.status == "infeasible"
    assert f"{ok.duration:.4g} s" in late.message and "max_duration" in late.message


@pytest.mark.slow
def test_jerk_limited_duration_converges_as_the_grid_refines(six):
    """On the peer path, 1000 1/s^3: the duration's change shrinks by more than half when
    the grid step halves, and the bound holds by measurement on every grid."""
    path = Path.waypoints(PEER)
    d = []
    for grid in (40, 80, 160):
        plan = plan_path_jerk(six, path, jerk=1000.0, grid=grid)
        assert plan.ok, plan.message
        assert plan.rates.max_jerk <= 1000.0
        d.append(plan.duration)
    steps = np.abs(np.diff(d))
    assert steps[1] < 0.5 * steps[0], (d, steps)


def test_redundant_layout_keeps_the_jerk_bound_and_the_limits(line):
    """Four drives on three degrees of freedom: the torques are variables of the problem;
    the model's own min-max inverse dynamics is feasible at the re-sampled motion."""
    robot = ro.RPPM.preset("6bar-1dor")
    J = 1000.0
    plan = plan_path_jerk(robot, line, jerk=J, grid=20)
    assert plan.ok and plan.check.ok, plan.message
    assert plan.rates.max_jerk <= J and np.all(np.isnan(plan.rates.max_torque_rate))
    s = _s_of_poses(plan.state(np.linspace(0.0, plan.duration, 2001))[0])
    assert np.abs(np.diff(s, 3)).max() / (plan.duration / 2000) ** 3 <= J * (1 + 1e-4)
    dyn = robot.dynamics()
    t = np.linspace(0.0, plan.duration, 201)
    x, v, u = plan.state(t)
    for k in range(t.size):
        r = dyn.inverse_dynamics(x[k], v[k], u[k], limits=TAU)
        assert r.ok and np.abs(r.command).max() <= TAU * (1 + 1e-12), (t[k], r.status)


def test_voltage_range_holds_by_the_motor_law_at_the_resampled_motion(six):
    """With the amplifiers' 12 V: the motor law ``V = k_v qdot + k_t command`` of the
    model's inverse dynamics within the range at a uniform re-sampling, the jerk bound kept,
    and the range costs time over the torque limits alone."""
    from rppm_opt.planning import voltage_range

    path = Path.waypoints(PEER)
    J = 1000.0
    plan = plan_path_jerk(six, path, jerk=J, grid=30, voltage=12)
    assert plan.ok and plan.check.ok, plan.message
    assert plan.rates.max_jerk <= J
    law = voltage_range(six, 12)
    dyn = six.dynamics()
    t = np.linspace(0.0, plan.duration, 601)
    x, v, u = plan.state(t)
    volts = np.array([law.voltage(dyn.actuated_rates(x[k], v[k]),
                                  dyn.inverse_dynamics(x[k], v[k], u[k], limits=TAU).command)
                      for k in range(t.size)])  # fmt: skip
    assert np.abs(volts).max() <= 12.0
    assert np.abs(volts).max() > 0.95 * 12.0, np.abs(volts).max()  # the range is active
    torque_only = plan_path_jerk(six, path, jerk=J, grid=30)
    assert plan.duration > torque_only.duration * 1.02
