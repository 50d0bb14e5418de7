"""Plans that pass their own model: resampled, the model's inverse dynamics is feasible.

A plan from :func:`plan_path` and one from :func:`plan_move`, with every friction term of
the model (the default ``friction=True``), are resampled at 20 instants per grid interval
(not the planners' own 16, and not the grid they were re-solved on) and at every sample
the model's own ``Dynamics.inverse_dynamics`` (smooth friction, the drives' command within
4.2 N m, its own min-max distribution) is feasible. The plans are tight (some sample within
1e-3 of the limit), so the check is not vacuous.

The path problem's pieces against another solver: the SOCP's bearings' viscous wrench
(linear in ``sdot``, taken through tangents) against IPOPT's exact form, and the torque
limits at points inside the intervals checked by HiGHS's LP; and the check's bound between
its samples against a brute-force resampling.
"""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.planning import MovePlanner, Path, plan_path
from rppm_opt.problems import distribute
from rppm_opt.problems.topp import PathDynamics, solve_topp, solve_topp_nlp

TAU = 4.2
SAMPLES = 20


@pytest.fixture(scope="module")
def six():
    return ro.RPPM.preset("6bar")


def _resampled(plan, samples=SAMPLES):
    sub = np.arange(samples) / samples
    t = np.append((plan.t[:-1, None] + np.diff(plan.t)[:, None] * sub).ravel(), plan.duration)
    return t, *plan.state(t)


def _assert_feasible(robot, plan):
    dyn = robot.dynamics()
    t, x, v, u = _resampled(plan)
    worst = 0.0
    for k in range(t.size):
        r = dyn.inverse_dynamics(x[k], v[k], u[k], limits=TAU)
        assert r.ok, (t[k], r.status, r.scale)
        assert np.abs(r.command).max() <= TAU * (1 + 1e-12)
        worst = max(worst, r.max_ratio)
    assert worst > 0.999, worst  # the plan is at its limits somewhere


def test_path_plan_is_feasible_under_the_model_between_its_grid_points(six):
    # out and back along a spline: the motion reverses, every bearing's friction flips
    path = Path.waypoints([(0.30, 0.22, 0.0), (0.31, 0.25, 0.1), (0.30, 0.22, 0.0)])
    plan = plan_path(six, path, grid=24)
    assert plan.ok and plan.check.ok
    _assert_feasible(six, plan)


def test_move_plan_is_feasible_under_the_model_between_its_grid_points(six):
    plan = MovePlanner(six, intervals=10).plan((0.28, 0.22, 0.0), (0.31, 0.24, 0.1))
    assert plan.ok and plan.check.ok
    _assert_feasible(six, plan)


def _line(N=40, viscous=0.0):
    """A point mass of 2 kg pushed along 0.3 m by two unit forces, a viscous wrench."""
    s = np.linspace(0.0, 1.0, N + 1)
    m = np.tile([0.6, 0.0], (N + 1, 1))
    A = np.tile(np.eye(2), (N + 1, 1, 1))
    d = np.tile([viscous, 0.0], (N + 1, 1))
    return PathDynamics(s, m, np.zeros((N + 1, 2)), np.zeros((N + 1, 2)), A,
                        rate=np.zeros((N + 1, 2)), viscous=d)  # fmt: skip


def test_bearing_viscous_wrench_in_the_socp_matches_ipopt_exact_form():
    free = solve_topp(_line(), 1.0)
    socp = solve_topp(_line(viscous=0.5), 1.0)
    nlp = solve_topp_nlp(_line(viscous=0.5), 1.0)
    assert socp.ok and nlp.ok
    assert socp.duration > free.duration * 1.01  # the friction costs time
    assert socp.duration == pytest.approx(nlp.duration, rel=1e-4)
    assert socp.duration >= nlp.duration * (1 - 1e-7)  # the tangents are conservative
    # the returned torques carry the friction: A tau = m a + c b + d sdot + g, within 1
    dyn = _line(viscous=0.5)
    w = dyn.wrench(np.append(socp.a, socp.a[-1]), socp.b)
    assert np.allclose(socp.tau[:-1], w[:-1], atol=1e-6)
    # (at the last point, at rest, the cone e^2 <= b = 0 holds to the solver's tolerance,
    # whose square root is ~1e-6 of e: the planners keep SOLVE_MARGIN and re-check)
    assert np.abs(socp.tau[:-1]).max() <= 1 + 1e-6


def test_interior_points_hold_the_limits_inside_the_intervals(six):
    from rppm_opt.planning.time_optimal import _points, path_dynamics

    path = Path.waypoints([(0.27, 0.20, 0.0), (0.31, 0.24, 0.1), (0.34, 0.21, 0.0)])
    s = path.grid(8)
    pd = path_dynamics(six, path, s)
    mid = 0.5 * (s[:-1] + s[1:])
    inner = (np.arange(mid.size), _points(six, path, mid, None, None, False))
    plain, res = solve_topp(pd, TAU), solve_topp(pd, TAU, interior=inner)
    assert res.ok and res.duration >= plain.duration * (1 - 1e-9)
    b_mid = res.b[:-1] + 2 * res.a * (mid - s[:-1])
    x, dx, ddx = path(mid)
    dyn = six.dynamics()
    for i in range(mid.size):
        sd = np.sqrt(b_mid[i])
        w = dyn.required_wrench(x[i], dx[i] * sd, dx[i] * res.a[i] + ddx[i] * b_mid[i],
                                friction=False)  # fmt: skip
        d = distribute(six.wrench_matrix(x[i]), w, TAU, backend="highs")
        assert d.max_ratio <= 1 + 1e-6, (i, d.max_ratio)


@pytest.mark.parametrize("friction", [False, True])
def test_check_bounds_the_ratio_between_its_samples(six, friction):
    """An unchecked coarse plan: the check's bound from 16 samples per interval is at
    least the largest ratio found by brute force at 400 (which the 16 samples alone miss),
    and conservative by little (under 1e-4 of the limit)."""
    from rppm_opt.planning import check_plan

    path = Path.waypoints([(0.30, 0.22, 0.0), (0.31, 0.25, 0.1), (0.30, 0.22, 0.0)])
    plan = plan_path(six, path, grid=6, friction=friction, check=False)
    assert plan.ok
    chk = check_plan(plan)
    fine = check_plan(plan, 400, between=False).max_torque_ratio
    assert chk.sampled_torque_ratio < fine  # the samples alone miss the peak
    assert chk.max_torque_ratio >= fine
    assert chk.max_torque_ratio - fine < 1e-4
