"""The reachability TOPP on the facets against the SOCP, closed forms and LPs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

import rppm_opt as ro
from rppm_opt.planning.drive_limits import _dynamics, _plan_limits
from rppm_opt.planning.path import Path
from rppm_opt.planning.time_optimal import path_dynamics
from rppm_opt.problems import reachability
from rppm_opt.problems.kernels import python_of
from rppm_opt.problems.reachability import solve_topp_ra, stage_rows
from rppm_opt.problems.topp import MotionStatus, PathDynamics, solve_topp

from .test_topp import LENGTH, MASS, line_dynamics

#: the smooth spline of the peer comparison (benchmarks/bench_planning.py)
PEER_POSES = [(0.27, 0.20, 0.0), (0.31, 0.24, 0.1), (0.34, 0.21, 0.0), (0.30, 0.18, -0.1),
              (0.27, 0.22, 0.05)]  # fmt: skip


@pytest.fixture(scope="module")
def six_bar():
    robot = ro.RPPM.preset("6bar")
    return robot, _dynamics(robot)


def _problem(robot, dm, path, N, friction=False, load=None):
    pd = path_dynamics(robot, path, path.grid(N), load, None, friction)
    lim, _ = _plan_limits(robot, 4.2, dm, friction)
    return pd, lim


def _feasible_everywhere(pd: PathDynamics, lim, res, viscous=None, rtol=1e-7) -> bool:
    """Every interval end admits torques within the limits: one HiGHS LP per point (with
    viscous friction the drives' torque ``b qdot`` inside the limits, the bearings' wrench
    in ``w``)."""
    sd = res.sdot
    n = pd.n
    for end, pts in ((0, np.arange(pd.size - 1)), (1, np.arange(1, pd.size))):
        m_, c_, g_ = pd.coefficients(end, pts)
        w = m_ * res.a[:, None] + c_ * res.b[pts][:, None] + g_ + pd.viscous[pts] * sd[pts][:, None]
        for k, p in enumerate(pts):
            shift = np.zeros(n) if viscous is None else viscous * pd.rate[p] * sd[p]
            slack = rtol * np.maximum(np.abs(lim.hi), np.abs(lim.lo))
            bounds = list(zip(lim.lo - shift - slack, lim.hi - shift + slack, strict=True))
            lp = linprog(np.zeros(n), A_eq=pd.A[p], b_eq=w[k], bounds=bounds, method="highs")
            if lp.status != 0:
                return False
    return True


def test_bang_bang_closed_form():
    """Line at rest to rest: T = 2 sqrt(L m / F), F = 2 (two x actuators at 1 N m)."""
    res = solve_topp_ra(line_dynamics(), 1.0)
    assert res.ok and res.stats.solver == "reachability"
    assert res.duration == pytest.approx(2 * np.sqrt(LENGTH * MASS / 2.0), rel=1e-6)


def test_nonzero_boundary_speeds_and_cap_against_socp():
    dyn = line_dynamics(200)
    for kw in ({"sdot_start": 0.5}, {"sdot_end": 0.8}, {"sdot_max": 1.5, "sdot_start": 0.3}):
        ra, socp = solve_topp_ra(dyn, 1.0, **kw), solve_topp(dyn, 1.0, **kw)
        assert ra.ok and socp.ok
        assert ra.duration == pytest.approx(socp.duration, rel=1e-6), kw
        assert ra.sdot[0] == pytest.approx(kw.get("sdot_start", 0.0))
        assert ra.sdot[-1] == pytest.approx(kw.get("sdot_end", 0.0))
        if "sdot_max" in kw:
            assert ra.sdot.max() <= kw["sdot_max"] * (1 + 1e-12)


def test_smooth_path_equals_the_socp(six_bar):
    """On the peer spline the stages keep the lattice property: the same optimum as the SOCP
    (to its interior-point tolerance), and every interval end feasible by an LP."""
    robot, dm = six_bar
    path = Path.waypoints(PEER_POSES)
    for N in (100, 200):
        pd, lim = _problem(robot, dm, path, N)
        ra, socp = solve_topp_ra(pd, lim), solve_topp(pd, lim)
        assert ra.ok and socp.ok
        assert ra.duration == pytest.approx(socp.duration, rel=1e-5)
        assert np.max(np.abs(ra.b - socp.b)) < 1e-2 * socp.b.max()
        assert _feasible_everywhere(pd, lim, ra)
        # the torques returned produce the wrench within the limits
        a_pt = np.append(ra.a, ra.a[-1])
        w = pd.wrench(a_pt, ra.b)
        np.testing.assert_allclose(np.einsum("pkn,pn->pk", pd.A, ra.tau)[:-1], w[:-1],
                                   atol=1e-9 * np.abs(w).max())  # fmt: skip
        assert np.abs(ra.tau).max() <= lim.hi.max() * (1 + 1e-9)


def test_thesis_path_loss_is_bounded_and_falls_with_the_grid(six_bar):
    """With the path's breakpoints and dynamic singularities the greedy profile stays
    feasible, is never better than the SOCP's optimum of the same discretisation, and loses
    less than 0.2 % at N = 200 and less again on a finer grid."""
    robot, dm = six_bar
    path = Path.thesis(robot)
    losses = []
    for N in (200, 400):
        pd, lim = _problem(robot, dm, path, N)
        ra, socp = solve_topp_ra(pd, lim), solve_topp(pd, lim)
        assert ra.ok and socp.ok
        loss = ra.duration / socp.duration - 1
        assert -1e-6 < loss < 2e-3
        losses.append(loss)
    assert losses[1] < 0.5 * losses[0]
    assert _feasible_everywhere(pd, lim, ra)


def test_friction_and_load_feasible_and_close_to_the_socp(six_bar):
    """Bearings' Coulomb and viscous friction, the drives' viscous friction and a payload:
    the torques at every interval end fit by an LP, and the duration is the SOCP's within
    the greedy's loss."""
    robot, dm = six_bar
    path = Path.thesis(robot)
    pd, lim = _problem(robot, dm, path, 200, friction=True, load=(1.0, -2.0, 0.05))
    bv = dm.drive_viscous
    ra, socp = solve_topp_ra(pd, lim, viscous=bv), solve_topp(pd, lim, viscous=bv)
    assert ra.ok and socp.ok
    assert ra.duration == pytest.approx(socp.duration, rel=2e-3)
    assert _feasible_everywhere(pd, lim, ra, viscous=bv)


def test_interior_points_and_point_scale_hold_exactly(six_bar):
    """Constraint points inside intervals: the limits hold there too (LP at each), as in the
    SOCP; scaled limits at some grid points are kept."""
    robot, dm = six_bar
    path = Path.waypoints(PEER_POSES)
    pd, lim = _problem(robot, dm, path, 120)
    s_e = np.array([0.101, 0.305, 0.52, 0.77])
    idx = np.searchsorted(pd.s, s_e, side="right") - 1
    pe = path_dynamics(robot, path, np.append(s_e, 0.9))  # a guard point after the last
    pe = PathDynamics(pe.s[:-1], pe.m[:-1], pe.c[:-1], pe.g[:-1], pe.A[:-1], pe.rate[:-1])
    ps = np.ones(pd.size)
    ps[40:60] = 0.8
    ra = solve_topp_ra(pd, lim, interior=(idx, pe), point_scale=ps)
    socp = solve_topp(pd, lim, interior=(idx, pe), point_scale=ps)
    assert ra.ok and socp.ok
    # the greedy's loss on this grid without either (1.3e-5) is all there is
    assert -1e-6 < ra.duration / socp.duration - 1 < 3e-5
    b_e = ra.b[idx] + 2 * ra.a[idx] * (s_e - pd.s[idx])
    w_e = pe.m * ra.a[idx][:, None] + pe.c * b_e[:, None] + pe.g
    box = [(lo * (1 + 1e-7), hi * (1 + 1e-7)) for lo, hi in zip(lim.lo, lim.hi, strict=True)]
    for k in range(s_e.size):
        lp = linprog(np.zeros(pd.n), A_eq=pe.A[k], b_eq=w_e[k], bounds=box, method="highs")
        assert lp.status == 0
    scaled = pd.A[40:60], pd.wrench(np.append(ra.a, ra.a[-1]), ra.b)[40:60]
    for A, w in zip(*scaled, strict=True):
        lp = linprog(np.zeros(pd.n), A_eq=A, b_eq=w, bounds=[(0.8 * lim.lo[0] * (1 + 1e-7),
                     0.8 * lim.hi[0] * (1 + 1e-7))] * pd.n, method="highs")  # fmt: skip
        assert lp.status == 0


def test_compiled_and_python_kernels_agree():
    """The stage recursion gives the same profile compiled and as plain Python."""
    dyn = line_dynamics(40)
    rows = stage_rows(dyn, reachability.torque_limits(1.0, 3), sdot_max=1.2)
    out = []
    for fn in (reachability._reach, python_of(reachability._reach)):
        klo, khi, b, a = np.empty(41), np.empty(41), np.empty(41), np.empty(40)
        code = fn(rows.alpha, rows.beta, rows.r, rows.ds, 0.04, 0.0, klo, khi, b, a)
        out.append((tuple(code), b, a, klo, khi))
    assert out[0][0] == out[1][0] == (-1, -1)
    for x, y in zip(out[0][1:], out[1][1:], strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-13, atol=1e-15)


def test_infeasible_statuses_name_where():
    """A static load beyond the limits and a start speed above the limit curve: status
    infeasible with the grid point and the value, as the SOCP's."""
    N = 50
    g = np.zeros((N + 1, 2))
    g[30:, 1] = 5.0  # the y actuator holds at most 1 N m
    res = solve_topp_ra(line_dynamics(N, g=g), 1.0)
    assert res.status is MotionStatus.INFEASIBLE
    assert "grid point 30" in res.message and res.infeasible_at == pytest.approx(0.6)
    fast = solve_topp_ra(line_dynamics(N), 1.0, sdot_start=50.0, sdot_max=10.0)
    assert fast.status is MotionStatus.INFEASIBLE and not np.isfinite(fast.duration)
    assert "50" in fast.message or "start" in fast.message


def test_bad_speed_cap_is_named():
    from rppm_opt.errors import NonFiniteInputError, NotNumericError

    with pytest.raises(NotNumericError, match="maximum"):
        solve_topp_ra(line_dynamics(10), 1.0, sdot_max="fast")
    with pytest.raises(NonFiniteInputError, match="maximum"):
        solve_topp_ra(line_dynamics(10), 1.0, sdot_max=float("nan"))
