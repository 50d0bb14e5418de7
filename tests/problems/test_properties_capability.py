"""Property-based capability suite: every result equals an LP formulated in the tests
(tests/problems/lp_oracle.py), or the call raises a named error.

Matrices: random, rank-deficient, near-parallel columns, near-singular (smallest singular
value down to 1e-7 of the largest), zero columns, scaled by 1e-150..1e150. Limits:
symmetric, per joint, one-sided, zero, locked (lo = hi, at zero or not), asymmetric.
Directions: random, along an axis, zero. Tolerance: 1e-9 of the set's size
(``sum_i |a_i| (hi_i - lo_i) / 2``), or the conditioning bound ``4 eps / rho`` of it for a
set whose unit generators have singular-value ratio ``rho`` when that is larger.

Example counts: ``RPPM_PROPERTY_EXAMPLES`` (default 100) per property in the default run,
ten times that under ``-m slow``.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rppm_opt.errors import (
    InfeasibleWrenchError,
    InvalidInputError,
    NonFiniteInputError,
    RankDeficientError,
    RPPMError,
    ShapeError,
    TorqueLimitError,
)
from rppm_opt.problems.capability import (
    capacity,
    force_polygon,
    moment_capacity,
    worst_force,
)
from tests.problems.lp_oracle import (
    exact_gauge,
    lp_capacity,
    lp_max_moment,
    lp_worst_force,
    lp_wrench_distance,
    size_of,
)

EXAMPLES = int(os.environ.get("RPPM_PROPERTY_EXAMPLES", "100"))
EPS = np.finfo(float).eps


def _settings(n):
    # derandomized like the distribution properties: the same examples on every run (the
    # random search at four times the examples found the polygon defects kept as strict
    # xfails at the end of this file; CI must not meet them by chance)
    return settings(
        max_examples=n,
        deadline=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


@st.composite
def cases(draw, m=None):
    """(A, scale, lo, hi, limits-as-passed, kind) of every adversarial kind."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    m = m or draw(st.sampled_from([2, 3]))
    n = draw(st.integers(m, 6))
    kind = draw(st.sampled_from(["random", "rank", "parallel", "near", "zero_col"]))
    A = rng.normal(size=(m, n))
    if kind == "rank":
        r = draw(st.integers(1, m - 1))
        A = rng.normal(size=(m, r)) @ rng.normal(size=(r, n))
    elif kind == "parallel":
        i, j = rng.choice(n, 2, replace=False)
        A[:, j] = rng.uniform(-3, 3) * A[:, i] + 10.0 ** -rng.uniform(3, 12) * rng.normal(size=m)
    elif kind == "near":
        U, _ = np.linalg.qr(rng.normal(size=(m, m)))
        V, _ = np.linalg.qr(rng.normal(size=(n, n)))
        sv = np.r_[1.0, rng.uniform(0.1, 1.0, m - 2), 10.0 ** -rng.uniform(2, 7)]
        A = U @ np.diag(sv) @ V[:m]
    elif kind == "zero_col":
        A[:, rng.integers(n)] = 0.0
    scale = 10.0 ** draw(st.floats(-150, 150))
    lim_kind = draw(st.sampled_from(["sym", "per", "one", "locked", "asym", "zero"]))
    t = rng.uniform(0.2, 5.0, n)
    if lim_kind == "sym":
        limits = float(t[0])
        lo, hi = -np.full(n, t[0]), np.full(n, t[0])
    elif lim_kind == "per":
        limits = t
        lo, hi = -t, t.copy()
    else:
        lo, hi = -rng.uniform(0.2, 5.0, n), t.copy()
        if lim_kind == "one":
            side = rng.random(n) < 0.5
            lo[side] = 0.0
            hi[~side & (rng.random(n) < 0.5)] = 0.0
        elif lim_kind == "locked":
            k = rng.integers(n)
            lo[k] = hi[k] = 0.0 if rng.random() < 0.5 else rng.uniform(-1, 1)
        elif lim_kind == "zero":
            lo[rng.integers(n)] = 0.0
            hi[rng.integers(n)] = 0.0
        limits = (lo.copy(), hi.copy())
    return A, scale, lo, hi, limits, kind


def _rho(A, lo, hi):
    """Singular-value ratio of the unit generating columns (the test's own flatness)."""
    gen = (hi > lo) & np.any(A != 0, axis=0)
    if not gen.any():
        return 0.0
    U = A[:, gen] / np.linalg.norm(A[:, gen], axis=0)
    sv = np.linalg.svd(U, compute_uv=False)
    return float(sv[-1] / sv[0]) if len(sv) >= A.shape[0] else 0.0


def _tol(A, lo, hi):
    return max(1e-9, 4 * EPS / max(_rho(A, lo, hi), 1e-300)) * size_of(A, lo, hi)


def _expect_flat(A, lo, hi, exc):
    """A RankDeficientError must come with a set that is flat to the 1e-8 bound."""
    assert isinstance(exc, RankDeficientError), exc
    assert _rho(A, lo, hi) < 1.01e-8


def _check_capacity(A, scale, lo, hi, limits, d):
    try:
        ref = lp_capacity(A, lo, hi, d)
    except AssertionError:
        ref = None  # the ray misses the set (limits that exclude zero torque)
    try:
        got = capacity(scale * A, limits, d) / scale
    except RPPMError as exc:
        if isinstance(exc, InfeasibleWrenchError):
            assert ref is None
            return
        _expect_flat(A, lo, hi, exc)
        return
    assert ref is not None, got
    assert got == pytest.approx(ref, rel=1e-9, abs=_tol(A, lo, hi))


def _run_capacity(data):
    A, scale, lo, hi, limits, _ = data.draw(cases())
    m = A.shape[0]
    d = data.draw(
        st.one_of(
            # no subnormal-sized entries: t d with d ~ 1e-300 overflows any float
            st.lists(
                st.floats(-10, 10).map(lambda v: 0.0 if abs(v) < 1e-6 else v),
                min_size=m,
                max_size=m,
            ),
            st.sampled_from([list(r) for r in np.eye(m)] + [list(-r) for r in np.eye(m)]),
        )
    )
    if not np.any(d):
        with pytest.raises(InvalidInputError):
            capacity(scale * A, limits, d)
        return
    _check_capacity(A, scale, lo, hi, limits, np.array(d, float))


@pytest.mark.integration
@_settings(EXAMPLES)
@given(data=st.data())
def test_capacity_equals_lp(data):
    """capacity equals the LP (or raises a named error where the set is flat or missed)."""
    _run_capacity(data)


@pytest.mark.integration
@pytest.mark.slow
@_settings(10 * EXAMPLES)
@given(data=st.data())
def test_capacity_equals_lp_many(data):
    """capacity equals the LP, ten times the default number of examples."""
    _run_capacity(data)


def _run_polygon_and_moments(data):
    A, scale, lo, hi, limits, _ = data.draw(cases(m=3))
    tol = _tol(A, lo, hi)
    zero_inside = bool(np.all(lo <= 0) and np.all(hi >= 0))
    try:
        mc = moment_capacity(scale * A, limits)
    except RPPMError as exc:
        if not isinstance(exc, InfeasibleWrenchError):
            _expect_flat(A, lo, hi, exc)
        return
    for value, d in ((mc.positive, (0, 0, 1)), (mc.negative, (0, 0, -1))):
        assert value / scale == pytest.approx(lp_capacity(A, lo, hi, d), rel=1e-9, abs=tol)
    try:
        poly = force_polygon(scale * A, limits, 0.0)
    except InfeasibleWrenchError:  # the LP agrees: mz = 0 is outside the reachable range
        top, low = lp_max_moment(A, lo, hi, 1), -lp_max_moment(A, lo, hi, -1)
        assert top < tol or low > -tol
        return
    V = poly.vertices / scale
    for v in V:
        assert lp_wrench_distance(A, lo, hi, np.r_[v, 0.0]) <= tol
    if zero_inside:
        wf = worst_force(scale * A, limits) / scale
        if wf > tol:
            th = data.draw(st.floats(0, 2 * np.pi))
            ref = lp_capacity(A, lo, hi, (np.cos(th), np.sin(th), 0.0))
            assert float(poly.radius(th)) / scale == pytest.approx(ref, rel=1e-9, abs=tol)
            assert wf <= ref + tol
        if data.draw(st.integers(0, 3)) == 0:  # the refined LP minimum is ~50 LPs
            assert wf == pytest.approx(lp_worst_force(A, lo, hi, 24), rel=1e-7, abs=tol)


@pytest.mark.integration
@_settings(EXAMPLES // 2)
@given(data=st.data())
def test_polygon_moments_worst_force_equal_lp(data):
    """Moment capacity, polygon vertices (reachable by LP), polygon radius and worst
    force equal LPs, or a named error where the set is flat or the slice empty."""
    _run_polygon_and_moments(data)


@pytest.mark.integration
@pytest.mark.slow
@_settings(5 * EXAMPLES)
@given(data=st.data())
def test_polygon_moments_worst_force_equal_lp_many(data):
    """The polygon, moment and worst-force properties with ten times the examples."""
    _run_polygon_and_moments(data)


JUNK = st.one_of(
    st.none(),
    st.text(max_size=5),
    st.floats(allow_nan=True, allow_infinity=True),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
    st.lists(st.lists(st.floats(-1, 1), max_size=4), max_size=4),
    st.lists(st.one_of(st.floats(-1, 1), st.text(max_size=2), st.none()), max_size=4),
    st.dictionaries(st.text(max_size=2), st.floats(), max_size=2),
)
NAMED = (InvalidInputError, ShapeError, NonFiniteInputError, TorqueLimitError, RankDeficientError,
         InfeasibleWrenchError)  # fmt: skip


@_settings(EXAMPLES)
@given(junk=JUNK, where=st.sampled_from(["A", "limits", "direction", "mz"]))
def test_any_input_gives_a_result_or_a_named_error(junk, where):
    """Whatever is passed as matrix, limits, direction or moment: a number or a named
    rppm_opt error, never a raw numpy/Python exception."""
    A = np.array([[1.0, 0.0, 1.0, 0.3], [0.0, 1.0, 1.0, -0.2], [0.1, -0.1, 0.2, 0.4]])
    args = {"A": A, "limits": 2.0, "direction": (1.0, 0.0, 0.0), "mz": 0.0}
    args[where] = junk
    for call in (
        lambda: capacity(args["A"], args["limits"], args["direction"]),
        lambda: force_polygon(args["A"], args["limits"], args["mz"]),
        lambda: moment_capacity(args["A"], args["limits"]),
        lambda: worst_force(args["A"], args["limits"], args["mz"]),
    ):
        try:
            out = call()
        except NAMED:
            continue
        assert out is not None


# -- nearly parallel columns: fixed cases found by four times the slow profile -----------

#: A one-sided case with columns 3e-10 rad from parallel whose origin is on the set's
#: boundary: HiGHS called rays from the origin "infeasible" (t = 0 is feasible).
_ON_BOUNDARY = (
    [[-0.9191333548947699, 0.28670289217535005, 0.5527733787966349, -0.36759538226663646],
     [-0.7410047288726617, -0.8355246472205929, 1.4128876282772997, -0.2963551644599315],
     [2.096844309462224, 2.295792054200811, -0.46651272210436356, 0.838605498123273]],
    [-3.8038867228513142, -4.207505490832509, -4.349403877093201, 0.0],
    [1.458531048848901, 0.0, 0.0, 1.3166835597512685],
)  # fmt: skip
#: Two columns 8.9e-6 rad from parallel (a thin pair), symmetric limits 2.2289.
_THIN_PAIR = (
    [[0.1257302210933933, -0.1321048632913019, 0.6404226504432821, -0.1820458939433353],
     [-0.535669373161111, 0.36159505490948474, 1.3040000451301372, 0.49824534026496303],
     [-0.7037352358069926, -1.2654214710460525, -0.6232744625373522, -1.7436547925728472]],
    2.2288986617487607,
)  # fmt: skip
#: Two columns 7e-12 rad from parallel, symmetric limits 4.4839.
_PARALLEL_PAIR = (
    [[-0.870764889152967, 0.07851762256109031, 0.49111077047032514, 0.25275054179163],
     [0.2714617061586605, 0.3114898893048605, -0.15310420681110823, -0.4577678814800026],
     [1.994563353080342, -1.2043454363680346, -1.1249322949199778, 0.5747555671386948]],
    4.483862860092253,
)  # fmt: skip


def test_worst_force_with_the_origin_on_the_boundary_is_zero_as_exact_arithmetic_says():
    """The worst force of a set whose origin lies on its boundary: 0, as the exact rational
    gauge says along every ray that leaves the set at once."""
    A, lo, hi = (np.array(x) for x in _ON_BOUNDARY)
    assert abs(worst_force(A, (lo, hi))) < 1e-12
    for th in (2.617993877991494, 2.8797932657906435, 4.45058959258554):
        d = np.array([np.cos(th), np.sin(th), 0.0])
        assert exact_gauge(A, d, lo, hi) == np.inf
        assert capacity(A, (lo, hi), d) < 1e-12


@pytest.mark.xfail(strict=True, reason="force_polygon overshoots 3.6e-6 next to a thin pair")
def test_polygon_radius_next_to_a_thin_pair_equals_the_exact_capacity():
    """The polygon's radius along 1.25 rad equals the exact rational capacity (and the
    library's own per-ray capacity, which does): the slice loses the thin pair's edge."""
    A, L = np.array(_THIN_PAIR[0]), _THIN_PAIR[1]
    d = np.array([np.cos(1.25), np.sin(1.25), 0.0])
    exact = 1.0 / exact_gauge(A, d, -L * np.ones(4), L * np.ones(4))
    assert capacity(A, L, d) == pytest.approx(exact, rel=1e-12)
    assert float(force_polygon(A, L, 0.0).radius(1.25)) == pytest.approx(exact, rel=1e-9)


@pytest.mark.xfail(strict=True, reason="polygon vertices 1.2e-8 outside for parallel columns")
def test_polygon_vertices_of_parallel_columns_lie_in_the_set():
    """Every vertex of the polygon has an exact gauge of at most 1 + 1e-9 (in the set)."""
    A, L = np.array(_PARALLEL_PAIR[0]), _PARALLEL_PAIR[1]
    for v in force_polygon(A, L, 0.0).vertices:
        assert exact_gauge(A, np.r_[v, 0.0], -L * np.ones(4), L * np.ones(4)) <= 1.0 + 1e-9
