"""Exact capability (zonotope facets) against per-direction LPs and closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from rppm_opt.errors import InfeasibleWrenchError, RankDeficientError
from rppm_opt.problems import (
    capacity,
    capacity_lp,
    capacity_scaling,
    force_polygon,
    max_moment,
    moment_capacity,
    polygon_lp,
    ray_lp,
    torque_limits,
    wrench_zonotope,
)
from tests.problems.cases import random_case


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 10**6))
def test_exact_capacity_equals_lp(seed):
    """capacity() equals the per-direction LP within 1e-9 relative (3xn, 2xn, every limit kind)."""
    A, limits, rng = random_case(seed)
    d = rng.normal(size=A.shape[0])
    exact = capacity(A, limits, d)
    assert exact == pytest.approx(capacity_lp(A, limits, d), rel=1e-9)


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


@pytest.mark.parametrize("seed", range(12))
def test_polygon_matches_lp_polygon(seed):
    """Exact polygon radii equal 360 LPs within 1e-9; each vertex lies on the LP boundary."""
    A, limits, _ = random_case(seed, m=3 if seed % 2 else 2)
    mz = 0.0
    if A.shape[0] == 3:
        mz = 0.3 * moment_capacity(A, limits).positive * (1 if seed % 4 == 1 else -1)
    poly = force_polygon(A, limits, mz=mz)
    lp = polygon_lp(A, limits, n=360, mz=mz)
    np.testing.assert_allclose(poly.radius(lp.angles), lp.radii, rtol=1e-9)
    offset = np.zeros(A.shape[0])
    if A.shape[0] == 3:
        offset[2] = mz
    for v in np.asarray(poly):
        d = np.zeros(A.shape[0])
        d[:2] = v
        assert ray_lp(A, limits, d, offset).value == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize("seed", range(12))
def test_polygon_vertices_ccw_and_convex(seed):
    """Vertices run counter-clockwise: every cross product of consecutive edges is positive."""
    A, limits, _ = random_case(seed)
    V = np.asarray(force_polygon(A, limits))
    e = np.roll(V, -1, axis=0) - V
    cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    assert np.all(cross > 0)
    assert force_polygon(A, limits).area() > 0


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
        tau = ray_lp(A, limits, d).tau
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


@pytest.mark.parametrize("seed", range(10))
def test_moment_capacity_and_max_moment_against_lp(seed):
    """Pure-moment capacity equals the LP along +-mz; the largest |mz| equals an LP maximum."""
    A, limits, _ = random_case(seed, m=3)
    lim = torque_limits(limits, A.shape[1])
    pure = moment_capacity(A, limits)
    assert pure.positive == pytest.approx(capacity_lp(A, limits, (0, 0, 1)), rel=1e-9)
    assert pure.negative == pytest.approx(capacity_lp(A, limits, (0, 0, -1)), rel=1e-9)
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


def test_rank_deficient_sets_raise():
    """Parallel columns only (a flat set) raise RankDeficientError; the LP still answers."""
    A = np.array([[1.0, 2.0, -1.0], [0.0, 0.0, 0.0], [1.0, 2.0, -1.0]])
    with pytest.raises(RankDeficientError, match="1-dimensional"):
        capacity(A, 1.0, (1.0, 0.0, 1.0))
    assert capacity_lp(A, 1.0, (1.0, 0.0, 1.0)) == pytest.approx(4.0)
    B = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    with pytest.raises(RankDeficientError):
        force_polygon(B, 1.0)


def test_parallel_column_pair_still_exact():
    """Two parallel columns among others are merged correctly: capacity still equals the LP."""
    rng = np.random.default_rng(5)
    A = rng.normal(size=(3, 5))
    A[:, 3] = -2.0 * A[:, 0]
    for _ in range(20):
        d = rng.normal(size=3)
        assert capacity(A, 1.5, d) == pytest.approx(capacity_lp(A, 1.5, d), rel=1e-9)


def test_slice_beyond_max_moment_is_empty():
    """A polygon at |mz| above the largest reachable moment raises InfeasibleWrenchError."""
    A, limits, _ = random_case(3, m=3)
    top = max_moment(A, limits).positive
    with pytest.raises(InfeasibleWrenchError, match="mz"):
        force_polygon(A, limits, mz=1.01 * top)
