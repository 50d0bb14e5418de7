"""Time-optimal path following and point-to-point OCPs on problems with known answers."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import linprog

from rppm_opt.problems.ocp import MotionModel, PointToPoint
from rppm_opt.problems.topp import (
    MotionStatus,
    PathDynamics,
    VoltageRange,
    limit_curve,
    solve_topp,
    solve_topp_nlp,
)

# A 2-D point mass driven by three actuators: columns x, y and x (redundant along x).
MASS = 2.0
LENGTH = 0.3
A3 = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]])


def line_dynamics(N: int = 100, g=None, rate=True) -> PathDynamics:
    """Straight line x = LENGTH s along +x: w = MASS LENGTH sddot."""
    s = np.linspace(0.0, 1.0, N + 1)
    m = np.tile([MASS * LENGTH, 0.0], (N + 1, 1))
    g = np.zeros((N + 1, 2)) if g is None else g
    A = np.tile(A3, (N + 1, 1, 1))
    r = np.tile([LENGTH, 0.0, LENGTH], (N + 1, 1)) if rate else None
    return PathDynamics(s, m, np.zeros((N + 1, 2)), g, A, r)


def test_socp_bang_bang_closed_form():
    """Line at rest to rest: T = 2 sqrt(L m / F) with F = 2 (two x actuators at 1 N m)."""
    res = solve_topp(line_dynamics(), 1.0)
    assert res.ok
    assert res.duration == pytest.approx(2 * np.sqrt(LENGTH * MASS / 2.0), rel=1e-6)


def test_socp_nonzero_start_speed_closed_form():
    """Start at speed v0, stop at the end: accelerate to vp then brake (kinematics)."""
    v0 = 0.2
    acc = 2.0 / MASS
    vp = np.sqrt((2 * acc * LENGTH + v0**2) / 2)
    expected = (vp - v0) / acc + vp / acc
    res = solve_topp(line_dynamics(200), 1.0, sdot_start=v0 / LENGTH)
    assert res.ok
    assert res.duration == pytest.approx(expected, rel=1e-4)
    assert res.sdot[0] == pytest.approx(v0 / LENGTH)


def test_ipopt_agrees_with_socp_without_voltage(capfd):
    """The non-convex formulation finds the convex optimum when no voltage limit binds;
    neither solver writes to stdout."""
    dyn = line_dynamics(60)
    convex = solve_topp(dyn, 1.0)
    nlp = solve_topp_nlp(dyn, 1.0, VoltageRange.uniform(0.1, 0.1, 1e3, 3))
    assert nlp.ok
    assert nlp.duration == pytest.approx(convex.duration, rel=1e-5)
    assert capfd.readouterr().out == ""


def _phase_plane_integration(vmax, kv, kt, tau_max, n=20001):
    """Reference: forward/backward numerical integration of the 1-D limit (Bobrow style)."""
    x = np.linspace(0.0, LENGTH, n)
    dx = x[1] - x[0]

    def force(v, sign):  # two x actuators, each within the torque and voltage box
        per = np.minimum(tau_max, (vmax - sign * kv * v) / kt)
        return 2 * per

    fwd = np.zeros(n)
    for i in range(n - 1):
        a = force(fwd[i], 1.0) / MASS
        fwd[i + 1] = np.sqrt(fwd[i] ** 2 + 2 * a * dx)
    bwd = np.zeros(n)
    for i in range(n - 1, 0, -1):
        a = force(bwd[i], -1.0) / MASS
        bwd[i - 1] = np.sqrt(bwd[i] ** 2 + 2 * a * dx)
    v = np.minimum(fwd, bwd)
    return float(np.sum(2 * dx / (v[1:] + v[:-1])))


def test_voltage_limited_against_phase_plane_integration():
    """With a binding voltage range, IPOPT's time matches a numerical phase-plane integral."""
    kv, kt, vmax = 2.0, 1.0, 1.2  # cruise speed cap vmax / kv = 0.6 m/s on the x joints
    res = solve_topp_nlp(line_dynamics(200), 1.0, VoltageRange.uniform(kv, kt, vmax, 3))
    assert res.ok
    assert res.duration > solve_topp(line_dynamics(200), 1.0).duration * 1.05
    assert res.duration == pytest.approx(_phase_plane_integration(vmax, kv, kt, 1.0), rel=5e-3)
    assert np.abs(res.voltages).max() <= vmax * (1 + 1e-6)


def test_static_load_beyond_limits_is_infeasible_where():
    """A load the limits cannot hold on s in [0.4, 0.6] gives INFEASIBLE at s = 0.4."""
    N = 100
    g = np.zeros((N + 1, 2))
    s = np.linspace(0, 1, N + 1)
    g[(s >= 0.4) & (s <= 0.6), 1] = 1.5  # only the y actuator, limit 1
    res = solve_topp(line_dynamics(N, g), 1.0)
    assert res.status is MotionStatus.INFEASIBLE
    assert res.infeasible_at == pytest.approx(0.4)
    assert "cannot hold" in res.message


@pytest.mark.integration
def test_limit_curve_against_lp():
    """The closed-form limit curve equals an LP's largest sdot^2 at random points."""
    rng = np.random.default_rng(3)
    N = 6
    A = rng.normal(size=(N + 1, 3, 5))
    m = rng.normal(size=(N + 1, 3))
    c = rng.normal(size=(N + 1, 3))
    g = 0.1 * rng.normal(size=(N + 1, 3))
    dyn = PathDynamics(np.linspace(0, 1, N + 1), m, c, g, A)
    curve = limit_curve(dyn, 1.0)
    for i in range(N + 1):
        # variables (a, b, tau): m a + c b - A tau = -g, |tau| <= 1, b >= 0; max b
        aeq = np.hstack([m[i][:, None], c[i][:, None], -A[i]])
        bounds = [(None, None), (0, None)] + [(-1, 1)] * 5
        lp = linprog(-np.eye(7)[1], A_eq=aeq, b_eq=-g[i], bounds=bounds, method="highs")
        if lp.status == 3:
            assert np.isinf(curve.b_hi[i])
        else:
            assert curve.b_hi[i] == pytest.approx(lp.x[1], rel=1e-7, abs=1e-9)


def _point_mass_model():
    x, v = ca.SX.sym("x", 2), ca.SX.sym("v", 2)
    return MotionModel(
        ca.Function("M", [x], [MASS * ca.SX.eye(2)]),
        ca.Function("h", [x, v], [ca.SX.zeros(2)]),
        ca.Function("A", [x], [ca.SX(ca.DM(A3))]),
        ca.Function("qdot", [x, v], [ca.DM(A3).T @ v]),
        ca.Function("c", [x], [0.2 - x[0]]),
        ("x <= 0.2",),
    )


def test_point_to_point_bang_bang_and_warm_resolve(capfd):
    """Minimum time between rest poses ~ 2 sqrt(d m / F); a warm re-solve repeats it; quiet."""
    x, v = ca.SX.sym("x", 2), ca.SX.sym("v", 2)
    model = MotionModel(
        ca.Function("M", [x], [MASS * ca.SX.eye(2)]),
        ca.Function("h", [x, v], [ca.SX.zeros(2)]),
        ca.Function("A", [x], [ca.SX(ca.DM(A3))]),
    )
    ocp = PointToPoint(model, 1.0, intervals=40)
    cold = ocp.solve([0, 0], [LENGTH, 0], initial="line")
    assert cold.ok
    assert cold.duration == pytest.approx(2 * np.sqrt(LENGTH * MASS / 2.0), rel=2e-3)
    assert cold.duration >= 2 * np.sqrt(LENGTH * MASS / 2.0) * (1 - 1e-9)  # the true minimum
    other = ocp.solve([0, 0], [0.1, 0.05])
    warm = ocp.solve([0, 0], [LENGTH, 0], initial=other)
    assert warm.ok and warm.duration == pytest.approx(cold.duration, rel=1e-6)
    out = capfd.readouterr()
    assert out.out == ""


def test_point_to_point_infeasible_names_the_constraint():
    """A goal beyond a path constraint x <= 0.2 is infeasible, and the message names it."""
    ocp = PointToPoint(_point_mass_model(), 1.0, intervals=20)
    res = ocp.solve([0, 0], [LENGTH, 0])
    assert res.status is MotionStatus.INFEASIBLE
    assert "x <= 0.2" in res.message or "goal" in res.message


def _free_point_mass():
    x, v = ca.SX.sym("x", 2), ca.SX.sym("v", 2)
    return MotionModel(
        ca.Function("M", [x], [MASS * ca.SX.eye(2)]),
        ca.Function("h", [x, v], [ca.SX.zeros(2)]),
        ca.Function("A", [x], [ca.SX(ca.DM(A3))]),
    )


def test_point_to_point_nonzero_start_twist_closed_form():
    """Starting at v0 towards the goal, the minimum time is the bang-bang kinematics'."""
    v0 = 0.2
    acc = 2.0 / MASS
    vp = np.sqrt((2 * acc * LENGTH + v0**2) / 2)
    ocp = PointToPoint(_free_point_mass(), 1.0, intervals=40)
    res = ocp.solve([0, 0], [LENGTH, 0], v_start=[v0, 0], initial="line")
    assert res.ok
    assert res.duration == pytest.approx((vp - v0) / acc + vp / acc, rel=3e-3)
    assert res.v[0] == pytest.approx([v0, 0.0])


def test_energy_objective_against_the_calculus_of_variations():
    """Rest to rest in fixed T: the least-effort force is linear in t, effort 6 m^2 L^2 / T^3."""
    T = 1.5
    ocp = PointToPoint(_free_point_mass(), 10.0, intervals=40, objective="energy")
    res = ocp.solve([0, 0], [LENGTH, 0], duration=T, initial="line")
    assert res.ok and res.duration == pytest.approx(T)
    # the two x actuators share the force equally; the trapezoid sum errs by ~2 / N^2
    assert res.energy == pytest.approx(6 * MASS**2 * LENGTH**2 / T**3, rel=2e-3)
    assert np.allclose(res.tau[:, 0], res.tau[:, 2], atol=1e-6)
    # the acceleration is the continuous optimum's line, to the trapezoid's end weights (2 %)
    a = res.u[:, 0]
    peak = 6 * LENGTH / T**2
    assert a == pytest.approx(peak * (1 - 2 * res.t / T), abs=0.02 * peak)


def _viscous_phase_plane(b_visc: float, tau_max: float = 1.0, n: int = 20001) -> float:
    """Reference: phase-plane integral of the line with viscous drives; each x actuator
    pushes with at most tau_max - b v (its viscous torque eats into the limit) and brakes
    with up to tau_max + b v (there the friction helps)."""
    x = np.linspace(0.0, LENGTH, n)
    dx = x[1] - x[0]
    fwd = np.zeros(n)
    for i in range(n - 1):
        fwd[i + 1] = np.sqrt(fwd[i] ** 2 + 2 * 2 * (tau_max - b_visc * fwd[i]) / MASS * dx)
    bwd = np.zeros(n)
    for i in range(n - 1, 0, -1):
        bwd[i - 1] = np.sqrt(bwd[i] ** 2 + 2 * 2 * (tau_max + b_visc * bwd[i]) / MASS * dx)
    v = np.minimum(fwd, bwd)
    return float(np.sum(2 * dx / (v[1:] + v[:-1])))


def test_viscous_friction_exact_in_ipopt_conservative_in_the_socp():
    """Viscous drives (b = 1.5 N m s/m on a line): IPOPT's exact formulation converges to a
    phase-plane integral from above as the grid is refined (the torques at both interval
    ends make the discretisation conservative, error ~ 1/N); the SOCP's tangent bounds keep
    tau + b qdot within the limits at every grid point (checked at the solved speeds) and,
    iterated, reach IPOPT's time to 1e-5."""
    b = 1.5
    visc = np.array([b, 0.0, b])
    ref = _viscous_phase_plane(b)
    free = _viscous_phase_plane(0.0)
    assert ref > 1.05 * free  # the friction matters here
    errors = []
    for N in (200, 400):
        nlp = solve_topp_nlp(line_dynamics(N), 1.0, viscous=visc)
        assert nlp.ok
        errors.append(nlp.duration / ref - 1)
    assert 0 < errors[1] < errors[0] < 1e-2
    assert errors[1] == pytest.approx(errors[0] / 2, rel=0.2)  # first order in 1 / N
    dyn = line_dynamics(400)
    one = solve_topp(dyn, 1.0, viscous=visc, passes=2)
    socp = solve_topp(dyn, 1.0, viscous=visc)
    for res in (one, socp):
        assert res.ok
        drive0 = res.tau[:-1] + visc * dyn.rate[:-1] * res.sdot[:-1, None]
        drive1 = res.extras["tau_end"] + visc * dyn.rate[1:] * res.sdot[1:, None]
        # to the solver's tolerance: e <= sqrt(b) holds to ~1e-10 in b, which is ~1e-5 in
        # sdot where the path stops (b -> 0)
        assert np.all(np.abs(np.vstack([drive0, drive1])) <= 1.0 + 5e-5)
        assert res.duration >= nlp.duration * (1 - 1e-6)
    assert socp.duration <= one.duration + 1e-9
    assert socp.duration == pytest.approx(nlp.duration, rel=1e-5)
