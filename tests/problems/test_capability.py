"""Exact capability (zonotope facets) against per-direction LPs and closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from rppm_opt.errors import (
    InfeasibleWrenchError,
    InvalidInputError,
    NonFiniteInputError,
    RankDeficientError,
    ShapeError,
    TorqueLimitError,
)
from rppm_opt.problems import (
    capacity,
    capacity_lp,
    capacity_scaling,
    force_polygon,
    max_moment,
    moment_capacity,
    torque_limits,
    wrench_zonotope,
)
from rppm_opt.problems.capability import (
    batch_capacity,
    batch_worst_force,
    worst_force,
    zonotope_batch,
)
from tests.problems.cases import random_case
from tests.problems.lp_oracle import (
    bounds_of,
    lp_capacity,
    lp_ray,
    lp_worst_force,
    lp_wrench_distance,
    size_of,
)


@pytest.mark.integration
@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 10**6))
def test_exact_capacity_equals_lp(seed):
    """capacity() and the library's capacity_lp equal the test's LP within 1e-9 relative."""
    A, limits, rng = random_case(seed)
    d = rng.normal(size=A.shape[0])
    exact = capacity(A, limits, d)
    lo, hi = bounds_of(limits, A.shape[1])
    ref = lp_capacity(A, lo, hi, d)
    assert exact == pytest.approx(ref, rel=1e-9)
    assert capacity_lp(A, limits, d) == pytest.approx(ref, rel=1e-9)  # the library's LP too


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10**6))
def test_facets_hold_every_vertex_torque(seed):
    """Every facet inequality is tight at its own torques and holds at random box corners."""
    A, limits, rng = random_case(seed, m=3)
    z = wrench_zonotope(A, limits)
    lim = z.limits
    corners = np.where(rng.random((200, A.shape[1])) < 0.5, lim.lo, lim.hi)
    assert np.all(z.normals @ (A @ corners.T) <= z.offsets[:, None] + 1e-9)
    for k in range(len(z.offsets)):
        tau = np.where(z.signs[k] > 0, lim.hi, lim.lo)
        free = z.signs[k] == 0
        tau[free] = lim.centre[free]
        assert z.normals[k] @ A @ tau == pytest.approx(z.offsets[k], rel=1e-9, abs=1e-12)


@pytest.mark.integration
@pytest.mark.parametrize("seed", range(12))
def test_polygon_matches_lp_polygon(seed):
    """Exact polygon radii equal 90 LPs within 1e-9; each vertex lies on the LP boundary."""
    A, limits, _ = random_case(seed, m=3 if seed % 2 else 2)
    mz = 0.0
    if A.shape[0] == 3:
        mz = 0.3 * moment_capacity(A, limits).positive * (1 if seed % 4 == 1 else -1)
    poly = force_polygon(A, limits, mz=mz)
    lo, hi = bounds_of(limits, A.shape[1])
    offset = np.zeros(A.shape[0])
    if A.shape[0] == 3:
        offset[2] = mz
    angles = 2 * np.pi * np.arange(90) / 90
    radii = []
    for th in angles:
        d = np.zeros(A.shape[0])
        d[:2] = np.cos(th), np.sin(th)
        radii.append(lp_capacity(A, lo, hi, d, offset))
    np.testing.assert_allclose(poly.radius(angles), radii, rtol=1e-9)
    for v in np.asarray(poly):
        d = np.zeros(A.shape[0])
        d[:2] = v
        assert lp_capacity(A, lo, hi, d, offset) == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize("seed", range(12))
def test_polygon_vertices_ccw_and_convex(seed):
    """Vertices run counter-clockwise: every cross product of consecutive edges is positive."""
    A, limits, _ = random_case(seed)
    V = np.asarray(force_polygon(A, limits))
    e = np.roll(V, -1, axis=0) - V
    cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    assert np.all(cross > 0)
    assert force_polygon(A, limits).area() > 0


@pytest.mark.integration
@pytest.mark.parametrize("seed", range(10))
def test_edge_limiting_joints_match_lp_active_set(seed):
    """At edge midpoints the LP's joints at a bound (with sides) are the edge's limiting set."""
    A, limits, _ = random_case(seed, m=3 if seed % 2 else 2)
    lim = torque_limits(limits, A.shape[1])
    poly = force_polygon(A, limits)
    V = np.asarray(poly)
    for e in range(len(V)):
        mid = 0.5 * (V[e] + V[(e + 1) % len(V)])
        d = np.zeros(A.shape[0])
        d[:2] = mid
        tau = lp_ray(A, lim.lo, lim.hi, d)[1]
        span = lim.hi - lim.lo
        sign = np.where(
            np.abs(tau - lim.hi) < 1e-7 * span,
            1,
            np.where(np.abs(tau - lim.lo) < 1e-7 * span, -1, 0),
        )
        np.testing.assert_array_equal(sign, poly.edge_signs[e])


@pytest.mark.parametrize("seed", range(10))
def test_nonredundant_scaling_is_exact_and_pinv_is_conservative(seed):
    """Square A: scaling-factor capacity is exact; redundant A: the pinv one never exceeds it."""
    A, limits, rng = random_case(seed, m=3, n=3)
    d = rng.normal(size=3)
    assert capacity_scaling(A, limits, d, "nonredundant") == pytest.approx(
        capacity(A, limits, d), rel=1e-9
    )
    B, limits, rng = random_case(seed, m=3, n=6)
    assert capacity_scaling(B, limits, d, "pinv") <= capacity(B, limits, d) * (1 + 1e-12)


@pytest.mark.integration
@pytest.mark.parametrize("seed", range(10))
def test_moment_capacity_and_max_moment_against_lp(seed):
    """Pure-moment capacity equals the LP along +-mz; the largest |mz| equals an LP maximum."""
    A, limits, _ = random_case(seed, m=3)
    lim = torque_limits(limits, A.shape[1])
    pure = moment_capacity(A, limits)
    assert pure.positive == pytest.approx(lp_capacity(A, lim.lo, lim.hi, (0, 0, 1)), rel=1e-9)
    assert pure.negative == pytest.approx(lp_capacity(A, lim.lo, lim.hi, (0, 0, -1)), rel=1e-9)
    top = max_moment(A, limits)
    bounds = list(zip(lim.lo, lim.hi, strict=True))
    for sign, value in ((1, top.positive), (-1, top.negative)):
        res = linprog(-sign * A[2], bounds=bounds, method="highs")
        assert value == pytest.approx(-res.fun, rel=1e-9)
    assert top.positive >= pure.positive - 1e-12


def test_asymmetric_limits_shift_the_set():
    """With limits [0, 1] on every joint the set is A*[0,1]^n: capacity towards -sum(a_i) is 0."""
    A = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 1.0]])
    lim = ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])
    assert capacity(A, lim, (-1.0, -1.0)) == pytest.approx(0.0, abs=1e-12)
    assert capacity(A, lim, (1.0, 1.0)) == pytest.approx(2.0)


@pytest.mark.integration
def test_rank_deficient_sets_raise():
    """Parallel columns only (a flat set) raise RankDeficientError; the LP still answers."""
    A = np.array([[1.0, 2.0, -1.0], [0.0, 0.0, 0.0], [1.0, 2.0, -1.0]])
    with pytest.raises(RankDeficientError, match="1-dimensional"):
        capacity(A, 1.0, (1.0, 0.0, 1.0))
    assert lp_capacity(A, -np.ones(3), np.ones(3), (1.0, 0.0, 1.0)) == pytest.approx(4.0)
    assert capacity_lp(A, 1.0, (1.0, 0.0, 1.0)) == pytest.approx(4.0)
    B = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    with pytest.raises(RankDeficientError):
        force_polygon(B, 1.0)


@pytest.mark.integration
def test_parallel_column_pair_still_exact():
    """Two parallel columns among others are merged correctly: capacity still equals the LP."""
    rng = np.random.default_rng(5)
    A = rng.normal(size=(3, 5))
    A[:, 3] = -2.0 * A[:, 0]
    for _ in range(20):
        d = rng.normal(size=3)
        ref = lp_capacity(A, np.full(5, -1.5), np.full(5, 1.5), d)
        assert capacity(A, 1.5, d) == pytest.approx(ref, rel=1e-9)


def test_slice_beyond_max_moment_is_empty():
    """A polygon at |mz| above the largest reachable moment raises InfeasibleWrenchError."""
    A, limits, _ = random_case(3, m=3)
    top = max_moment(A, limits).positive
    with pytest.raises(InfeasibleWrenchError, match="mz"):
        force_polygon(A, limits, mz=1.01 * top)


# ----------------------------------------------------------------- edges (issue 13)
# The references are LPs formulated in tests/problems/lp_oracle.py.

THESIS_A = np.array(
    [
        [-5.44, 0.55, -7.77, 9.28, 2.24, -8.99],
        [-4.27, -10.57, 7.21, 3.65, 9.67, 3.76],
        [0.59, 0.80, -0.44, 0.66, -0.51, -0.95],
    ]
)


@pytest.mark.integration
@pytest.mark.parametrize("scale", [1e-150, 1e-100, 1e-20, 1e20, 1e100, 1e150])
def test_scale_invariance(scale):
    """A scaled by 1e-150..1e150 scales capacity, moments, worst force and polygon exactly."""
    lim = 4.2
    lo, hi = np.full(6, -lim), np.full(6, lim)
    for d in ((1, 0, 0), (0, -1, 0), (0.3, 0.4, -0.05)):
        ref = lp_capacity(THESIS_A, lo, hi, d)
        assert capacity(scale * THESIS_A, lim, d) / scale == pytest.approx(ref, rel=1e-9)
    mc = moment_capacity(scale * THESIS_A, lim)
    assert mc.positive / scale == pytest.approx(lp_capacity(THESIS_A, lo, hi, (0, 0, 1)), 1e-9)
    assert mc.negative / scale == pytest.approx(lp_capacity(THESIS_A, lo, hi, (0, 0, -1)), 1e-9)
    poly = force_polygon(scale * THESIS_A, lim)
    ref_poly = force_polygon(THESIS_A, lim)
    np.testing.assert_allclose(poly.vertices / scale, ref_poly.vertices, rtol=1e-12, atol=1e-12)
    for th in np.linspace(0, 2 * np.pi, 7):
        u = (np.cos(th), np.sin(th), 0.0)
        assert poly.radius(th) / scale == pytest.approx(lp_capacity(THESIS_A, lo, hi, u), 1e-9)
    ref = lp_worst_force(THESIS_A, lo, hi, 24)
    assert worst_force(scale * THESIS_A, lim) / scale == pytest.approx(ref, rel=1e-7)


@pytest.mark.integration
@pytest.mark.parametrize("seed", range(12))
def test_near_singular_polygon_vertices_reachable(seed):
    """Near-singular A (condition 1e4-1e8): every vertex is reachable (LP distance in
    wrench units within 1e-9 of the set's size) and every edge is on the boundary (LP
    capacity through its midpoint is 1, within 1e-9 or the slice's conditioning
    4 eps / sigma_min of the size, whichever is larger)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 7))
    U, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    V, _ = np.linalg.qr(rng.normal(size=(n, n)))
    sv = np.array([1.0, rng.uniform(0.1, 1.0), 10.0 ** -rng.uniform(4, 8)])
    A = U @ np.diag(sv) @ V[:3]
    lo, hi = -rng.uniform(0.5, 4, n), rng.uniform(0.5, 4, n)
    poly = force_polygon(A, (lo, hi))
    size = size_of(A, lo, hi)
    V2 = poly.vertices
    for k, v in enumerate(V2):
        assert lp_wrench_distance(A, lo, hi, np.r_[v, 0.0]) <= 1e-9 * size
        mid = 0.5 * (v + V2[(k + 1) % len(V2)])
        t = lp_capacity(A, lo, hi, np.r_[mid, 0.0])
        tol = max(1e-9, 4 * np.finfo(float).eps / sv[2]) * size
        assert t * np.linalg.norm(mid) == pytest.approx(np.linalg.norm(mid), abs=tol)


@pytest.mark.integration
@pytest.mark.parametrize(
    "limits",
    [
        ([-4.2] * 5 + [0.0], [4.2] * 5 + [0.0]),  # a locked joint
        ([0.0] * 6, [4.2] * 6),  # push only
        ([-4.2] * 6, [0.0] * 6),  # pull only
        ([-4.2, 0.0, -1.0, -2.0, 0.0, -4.2], [0.0, 4.2, 1.0, 0.0, 3.0, 4.2]),  # mixed
        ([-4.2, -1.0, 0.5, 0.5, -4.2, -1.0], [4.2, 1.0, 0.5, 0.5, 4.2, 2.0]),  # locked off zero
    ],
)
@pytest.mark.parametrize("zero_column", [False, True])
def test_zero_generators_and_one_sided_limits(limits, zero_column):
    """Locked joints, zero columns and one-sided limits: capacity, moment, worst force and
    polygon radii equal the LP (a zero column adds nothing)."""
    A = THESIS_A.copy()
    if zero_column:
        A[:, 2] = 0.0
    lo, hi = (np.asarray(x, float) for x in limits)
    rng = np.random.default_rng(1)
    for d in [*rng.normal(size=(8, 3)), (1, 0, 0), (0, 0, -1)]:
        try:
            ref = lp_capacity(A, lo, hi, d)
        except AssertionError:  # the ray misses a set that excludes zero torque
            with pytest.raises(InfeasibleWrenchError):
                capacity(A, limits, d)
            continue
        assert capacity(A, limits, d) == pytest.approx(ref, rel=1e-9, abs=1e-9 * size_of(A, lo, hi))
    if np.all(lo <= 0) and np.all(hi >= 0):
        mc = moment_capacity(A, limits)
        assert mc.positive == pytest.approx(lp_capacity(A, lo, hi, (0, 0, 1)), abs=1e-9)
        assert mc.negative == pytest.approx(lp_capacity(A, lo, hi, (0, 0, -1)), abs=1e-9)
        th = np.linspace(0, 2 * np.pi, 61)
        radii = [lp_capacity(A, lo, hi, (np.cos(t), np.sin(t), 0)) for t in th]
        wf = worst_force(A, limits)
        assert wf <= min(radii) + 1e-9 and wf >= 0.0
        if wf > 0:
            poly = force_polygon(A, limits)
            np.testing.assert_allclose(poly.radius(th), radii, rtol=1e-9)


@pytest.mark.parametrize(
    ("call", "error", "quoted"),
    [
        (lambda: capacity([[1, 2], [3]], 1.0, (1, 0)), InvalidInputError, "[[1, 2], [3]]"),
        (lambda: capacity("abc", 1.0, (1, 0, 0)), InvalidInputError, "'abc'"),
        (lambda: capacity(None, 1.0, (1, 0, 0)), InvalidInputError, "None"),
        (lambda: capacity(np.zeros((3, 0)), 1.0, (1, 0, 0)), ShapeError, "(3, 0)"),
        (lambda: capacity(np.zeros((0, 0)), 1.0, (1, 0, 0)), ShapeError, "(0, 0)"),
        (lambda: capacity(THESIS_A, "abc", (1, 0, 0)), TorqueLimitError, "'abc'"),
        (lambda: capacity(THESIS_A, ("a", 1.0), (1, 0, 0)), TorqueLimitError, "'a'"),
        (lambda: capacity(THESIS_A, np.nan, (1, 0, 0)), TorqueLimitError, "nan"),
        (lambda: capacity(THESIS_A, 1.0, "abc"), InvalidInputError, "'abc'"),
        (lambda: capacity(THESIS_A, 1.0, [1, [2], 3]), InvalidInputError, "[1, [2], 3]"),
        (lambda: capacity(THESIS_A, 1.0, (0, 0, 0)), InvalidInputError, "[0.0, 0.0, 0.0]"),
        (lambda: capacity(THESIS_A, 1.0, (1, np.nan, 0)), NonFiniteInputError, "nan"),
        (lambda: capacity(THESIS_A, 1.0, (1, 0)), ShapeError, "(2,)"),
        (lambda: force_polygon(THESIS_A, 1.0, mz="a"), InvalidInputError, "'a'"),
        (lambda: force_polygon(THESIS_A, 1.0, mz=np.nan), NonFiniteInputError, "nan"),
        (lambda: force_polygon(THESIS_A, 1.0, mz=[1, 2]), ShapeError, "[1, 2]"),
        (lambda: worst_force(THESIS_A, 1.0, mz="a"), InvalidInputError, "'a'"),
        (lambda: moment_capacity(THESIS_A[:2], 1.0), ShapeError, "2-row"),
        (lambda: moment_capacity(np.full((3, 3), np.inf), 1.0), NonFiniteInputError, "inf"),
        (lambda: zonotope_batch(np.zeros((2, 4, 3)), 1.0), ShapeError, "(2, 4, 3)"),
        (lambda: batch_capacity(zonotope_batch(THESIS_A, 1.0), []), ShapeError, "(1, 0)"),
    ],
)
def test_bad_input_named_errors(call, error, quoted):
    """Ragged, text, None, empty, NaN and misshapen inputs raise a named error quoting them."""
    with pytest.raises(error) as info:
        call()
    assert quoted in str(info.value)


@pytest.mark.integration
@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10**6))
def test_batch_of_one_and_batch_equal_lp(seed):
    """zonotope_batch + batch_capacity / batch_worst_force (the single-pose shortcut) equal
    LPs formulated here, pose by pose, for a stack of random matrices."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 7))
    A = rng.normal(size=(3, 3, n))
    lo, hi = -rng.uniform(0.2, 4, n), rng.uniform(0.2, 4, n)
    dirs = rng.normal(size=(3, 3))
    Z = zonotope_batch(A, (lo, hi))
    cap = batch_capacity(Z, dirs)
    wf = batch_worst_force(Z)
    th = np.linspace(0, 2 * np.pi, 13)
    for p in range(3):
        for k, d in enumerate(dirs):
            ref = lp_capacity(A[p], lo, hi, d)
            assert cap[p, k] == pytest.approx(ref, rel=1e-9)
            assert capacity(A[p], (lo, hi), d) == pytest.approx(ref, rel=1e-9)
        radii = [lp_capacity(A[p], lo, hi, (np.cos(t), np.sin(t), 0)) for t in th]
        assert wf[p] <= min(radii) * (1 + 1e-9)
        assert wf[p] == pytest.approx(
            min(force_polygon(A[p], (lo, hi)).radius(np.linspace(0, 2 * np.pi, 20001))),
            rel=1e-6,
        )


@pytest.mark.integration
@pytest.mark.parametrize("locked", [5, 2])
def test_locked_joint_facet_torques_equal_lp(locked):
    """A locked joint (lo = hi = 0) is no generator: the gauge of a wrench is the LP's
    min-max ratio and the facet torques reach it with the locked joint at 0."""
    t = np.full(6, 4.2)
    t[locked] = 0.0
    z = wrench_zonotope(THESIS_A, t)
    for w in (np.array([20.0, 0.0, 0.5]), np.array([-3.0, 7.0, -0.2])):
        # LP: min s s.t. A tau = w, -s t_i <= tau_i <= s t_i
        n = 6
        res = linprog(
            np.r_[np.zeros(n), 1.0],
            A_ub=np.block([[np.eye(n), -t[:, None]], [-np.eye(n), -t[:, None]]]),
            b_ub=np.zeros(2 * n),
            A_eq=np.c_[THESIS_A, np.zeros(3)],
            b_eq=w,
            bounds=[(None, None)] * n + [(0, None)],
            method="highs",
        )
        s, k = z.gauge(w)
        assert s == pytest.approx(res.x[-1], rel=1e-9)
        tau = z.boundary_torques(k, w / s)
        assert tau is not None
        assert tau[locked] == 0.0
        np.testing.assert_allclose(THESIS_A @ tau, w / s, atol=1e-9 * np.linalg.norm(w))
        assert np.all(np.abs(tau) <= t + 1e-12)
