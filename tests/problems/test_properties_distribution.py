"""Property-based checks of every distribution method against an independent HiGHS LP.

The LP below is written here, not taken from the library: ``min s`` subject to
``A tau = w``, ``s lo <= tau <= s hi``, ``s >= 0``, by ``scipy.optimize.linprog`` (HiGHS);
where the joints with a torque range are as many as the rows the torques are unique and
the reference is numpy's square solve. Comparisons are to 1e-9 relative, or to
``cond * 1e-15`` for ill-conditioned matrices (no method in doubles does better), or, past
condition 1e6, to ``cond * 1e-10`` (the LP's feasibility tolerance amplified); every
answer is also checked for ``A tau = w`` to 1e-9 of its backward-error scale and for its
limits, independently of the LP.
Scaled matrices are checked through the identity ``tau(c A, w) = tau(A, w) / c`` with the
LP solved on the unscaled matrix (HiGHS itself cannot take entries of 1e-150).

Example counts: ``RPPM_HYPOTHESIS_EXAMPLES`` (default 150 per test); the ``slow`` copies run
2,000 per test.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from rppm_opt.errors import RPPMError
from rppm_opt.problems import DistributionSolver, Status, distribute
from tests.problems.lp_oracle import exact_gauge

EXAMPLES = int(os.environ.get("RPPM_HYPOTHESIS_EXAMPLES", "150"))
SLOW_EXAMPLES = 2000
REL = 1e-9

COMMON = {
    "deadline": None,
    "derandomize": True,
    "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large],
}


def lp_value(A, w, lo, hi, strict: bool = True):
    """Independent LP: the min-max ratio, or ``inf`` if no scaled copy of ``w`` is reachable
    (``strict=False``: NaN where HiGHS gives no verdict, e.g. "unbounded" on a nearly
    singular matrix, instead of failing)."""
    m, n = A.shape
    c = np.zeros(n + 1)
    c[-1] = 1.0
    eye = np.eye(n)
    G = np.block([[eye, -hi[:, None]], [-eye, lo[:, None]]])
    bounds = [(None, None)] * n + [(0.0, None)]
    res = linprog(
        c,
        A_ub=G,
        b_ub=np.zeros(2 * n),
        A_eq=np.hstack([A, np.zeros((m, 1))]),
        b_eq=w,
        bounds=bounds,
        method="highs",
        options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
    )
    if res.status == 2:  # confirm without presolve (it misjudges ill-conditioned rows)
        res = linprog(
            c, A_ub=G, b_ub=np.zeros(2 * n), A_eq=np.hstack([A, np.zeros((m, 1))]), b_eq=w,
            bounds=bounds, method="highs", options={"presolve": False},
        )  # fmt: skip
        if res.status != 0:  # infeasible, or no verdict: keep the presolved one
            return math.inf
    if not strict and res.status != 0:
        return math.nan
    assert res.status == 0, res.message
    return float(res.x[-1])


def relative_residual(A, tau, w):
    """``|A tau - w| / (|A| |tau| + |w|)`` (max norms), computed on copies scaled by powers
    of two so that products of tiny entries (1e-151 * 1e-170) do not underflow."""
    a = np.frexp(np.max(np.abs(A)))[1]
    t = np.frexp(np.max(np.abs(tau)))[1] if tau.any() else 0
    A2, t2, w2 = np.ldexp(A, -a), np.ldexp(tau, -t), np.ldexp(w, -a - t)
    # a subnormal torque carries an absolute error of up to 2**-1075 (half its last place)
    r = max(
        0.0, np.max(np.abs(A2 @ t2 - w2)) - A.shape[1] * np.max(np.abs(A2)) * 2.0 ** (-1074 - t)
    )
    den = np.max(np.abs(A2)) * np.max(np.abs(t2)) + np.max(np.abs(w2))
    if den == 0.0:
        return 0.0
    if tau.any() or not np.isfinite(den):
        return r / den
    # zero torques for a wrench whose answer underflows (w = 1e-300 on A = 1e50)
    return 0.0 if np.max(np.abs(w)) < 1e-290 * np.max(np.abs(A)) else math.inf


def min_sin(A, lo, hi):
    """Smallest sine of the angle between two columns that can carry torque (1 if < 2)."""
    act = np.flatnonzero((hi > lo) & np.any(A != 0.0, axis=0))
    best = 1.0
    for x, i in enumerate(act):
        for j in act[x + 1 :]:
            a, b = A[:, i], A[:, j]
            if A.shape[0] == 3:
                c = np.linalg.norm(np.cross(a, b))
            else:
                c = abs(a[0] * b[1] - a[1] * b[0])
            best = min(best, c / (np.linalg.norm(a) * np.linalg.norm(b)))
    return best


def active_rank(A, lo, hi):
    """Numerical rank (SVD, 1e-12 relative) of the columns that can carry torque."""
    act = (hi > lo) & np.any(A != 0.0, axis=0)
    if not act.any():
        return 0
    sv = np.linalg.svd(A[:, act], compute_uv=False)
    return int(np.sum(sv > 1e-12 * sv[0])) if sv[0] > 0 else 0


@st.composite
def cases(draw):
    """A matrix (random or adversarial), limits (symmetric to locked) and a wrench."""
    m = draw(st.sampled_from([2, 3]))
    n = draw(st.integers(m, 6))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(m, n))
    kind = draw(st.sampled_from(["random", "parallel", "near_parallel", "zero_col",
                                 "rank_def", "near_rank_def", "integer"]))  # fmt: skip
    if kind == "parallel" and n >= 2:
        A[:, 1] = draw(st.sampled_from([1.0, -2.0, 0.5])) * A[:, 0]
    elif kind == "near_parallel" and n >= 2:
        A[:, 1] = A[:, 0] + draw(st.sampled_from([1e-6, 1e-8])) * rng.normal(size=m)
    elif kind == "zero_col":
        A[:, draw(st.integers(0, n - 1))] = 0.0
    elif kind == "rank_def":
        A[-1] = A[0] * 0.7 - 0.2 * A[1 % m]
    elif kind == "near_rank_def":
        A[-1] = (
            A[0] * 0.7 - 0.2 * A[1 % m] + draw(st.sampled_from([1e-8, 1e-10])) * rng.normal(size=n)
        )
    elif kind == "integer":
        A = rng.integers(-2, 3, size=(m, n)).astype(float)
    lkind = draw(st.sampled_from(["sym", "per_joint", "asym", "one_sided", "locked", "mixed"]))
    mag = rng.uniform(0.5, 5.0, n)
    lo, hi = -mag, mag.copy()
    if lkind == "sym":
        lo, hi = -np.full(n, mag[0]), np.full(n, mag[0])
    elif lkind == "asym":
        lo = -rng.uniform(0.1, 4.0, n)
    elif lkind == "one_sided":
        side = rng.integers(0, 2, n).astype(bool)
        lo = np.where(side, 0.0, lo)
        hi = np.where(side, hi, 0.0)
    elif lkind == "locked":
        k = draw(st.integers(0, n - 1))
        lo[k] = hi[k] = 0.0
    elif lkind == "mixed":
        k = draw(st.integers(0, n - 1))
        lo[k] = hi[k] = 0.0
        j = (k + 1) % n
        lo[j] = 0.0
    wkind = draw(st.sampled_from(["inside", "outside", "zero", "tiny", "huge", "random"]))
    d = rng.normal(size=m)
    if wkind == "inside":
        w = rng.uniform(0.2, 0.8) * (A @ (lo + (hi - lo) * rng.uniform(0, 1, n)))
        if not w.any():
            w = d
    elif wkind == "outside":
        w = 5.0 * (A @ ((hi - lo) * rng.uniform(0.5, 1.0, n)))
        if lkind == "one_sided":
            w = -w  # against the joints that may only push one way: often outside the cone
    elif wkind == "zero":
        w = np.zeros(m)
    elif wkind == "tiny":
        w = d * draw(st.sampled_from([1e-300, 5e-320, 1e-200]))
    elif wkind == "huge":
        w = d * draw(st.sampled_from([1e200, 1e300]))
    else:
        w = d
    scale = 10.0 ** draw(st.sampled_from([0, 0, 0, -150, -50, 50, 150]))
    return A, w, lo, hi, scale


def _reference(A, w, lo, hi):
    """(kind, value, rel): the LP value for w (at a magnitude HiGHS handles) and the
    relative tolerance of a comparison: 1e-9, or cond(A) * 1e-15 where the matrix of the
    joints with a range is ill-conditioned (no method in doubles does better than cond * eps).
    """
    act = (hi > lo) & np.any(A != 0.0, axis=0)
    if act.any():
        sv = np.linalg.svd(A[:, act], compute_uv=False)
        cond = sv[0] / sv[-1] if sv[-1] > 0 and len(sv) == A.shape[0] else math.inf
    else:
        cond = math.inf
    # beyond condition 1e6 the LP's own feasibility tolerance (1e-10 on A tau = w) moves
    # its torques by up to 1e-10 * cond: that, not the method, bounds the comparison
    rel = max(REL, 1e-15 * cond) if cond <= 1e6 else max(REL, 1e-10 * cond)
    if not w.any():
        return "value", (0.0, 0.0), rel
    if active_rank(A, lo, hi) < A.shape[0]:
        return "singular", None, rel
    wn = float(np.max(np.abs(w)))
    if int(act.sum()) == A.shape[0]:
        # as many joints with a range as rows: the torques are unique, A_act^-1 w (the LP
        # itself is unreliable at condition 1e8 and more)
        t = np.linalg.solve(A[:, act], w / wn)
        lim = np.where(t > 0, hi[act], -lo[act])
        if np.any((t != 0) & (lim <= 0)):
            return "cone", None, rel
        s = float(np.max(np.abs(t) / np.where(lim > 0, lim, 1.0)))
        return "value", (s, wn), rel
    s = lp_value(A, w / wn, lo, hi, strict=False)
    if not math.isfinite(s):
        # HiGHS says "outside the cone" or gives no verdict: on nearly singular matrices
        # (smallest singular value of the ranged columns ~1e-9) it misjudges both ways
        # (a cone that is not there, "unbounded"); the exact rational value of the
        # full-rank problem (checked above) referees instead
        s = exact_gauge(A, w / wn, lo, hi)
    return ("cone", None, rel) if math.isinf(s) else ("value", (s, wn), rel)


def _check_against_lp(res, A, w, lo, hi, scale, ref, method):
    """Compare one result with the LP value of the unscaled problem."""
    kind, s_lp, rel = ref
    As = scale * A
    if kind == "singular":
        assert res.status is Status.SINGULAR, (method, res)
        return
    if kind == "cone":
        if rel > REL and res.status is not Status.OPTIMAL:
            return  # ill-conditioned: the cone's boundary is within round-off of w
        assert res.status is Status.INFEASIBLE and res.scale == 0.0, (method, res)
        assert not res.tau.any()
        return
    if rel > REL and res.status is Status.INFEASIBLE and res.scale == 0.0:
        return  # ill-conditioned, w within round-off of the cone's boundary (see above)
    s_true = s_lp[0] / scale * s_lp[1]  # ratio for the scaled matrix (no subnormal product)
    assert np.all(np.isfinite(res.tau)), res
    if res.status is Status.OPTIMAL:
        assert s_true <= 1.0 + rel
        assert res.max_ratio == pytest.approx(s_true, rel=rel, abs=1e-300)
        assert relative_residual(As, res.tau, w) <= 1e-9
    else:
        assert res.status is Status.INFEASIBLE, (method, res, s_true)
        assert s_true > 1.0 - rel
        assert res.scale == pytest.approx(1.0 / s_true, rel=rel, abs=1e-300)
        if res.scale > 0.0:
            assert res.max_ratio == pytest.approx(1.0, rel=1e-9)
            assert relative_residual(As, res.tau, res.scale * w) <= 1e-9
    assert_within_ratio(res, lo, hi)


def assert_within_ratio(res, lo, hi):
    """Every torque within ``max_ratio`` times its limits (to 1e-9 relative)."""
    ratios_ok = (res.tau >= res.max_ratio * lo * (1 + 1e-9) - 1e-300) & (
        res.tau <= res.max_ratio * hi * (1 + 1e-9) + 1e-300
    )
    assert ratios_ok.all(), (res.tau, lo, hi, res.max_ratio)


def _minmax_property(case, backend):
    A, w, lo, hi, scale = case
    ref = _reference(A, w, lo, hi)
    res = distribute(scale * A, w, (lo, hi), "minmax", backend=backend)
    _check_against_lp(res, A, w, lo, hi, scale, ref, f"minmax/{backend}")
    if backend == "zonotope" and min_sin(A, lo, hi) > 1e-6:
        # the closed form answered, no LP fallback (known gap: columns within 1e-6 rad of
        # parallel can make the pair solve too ill-conditioned to place; then HiGHS does)
        assert res.backend is None


@pytest.mark.integration
@settings(max_examples=EXAMPLES, **COMMON)
@given(cases())
def test_minmax_closed_form_equals_lp(case):
    """Closed-form min-max on random and adversarial inputs equals the LP (or a named status)."""
    _minmax_property(case, "zonotope")


#: Two cases the slow profile found where HiGHS misjudges the reference (a locked, a
#: one-sided and three nearly dependent ranged columns, smallest singular value ~1e-9):
#: "outside the cone" for a 1e-300 wrench, and "unbounded"; the exact value referees.
_NEARLY_SINGULAR = [
    (
        [[0.12573022, -0.13210486, 0.64042265, 0.10490012, -0.53566937],
         [0.36159505, 1.30400005, 0.94708096, -0.70373524, -1.26542147],
         [0.01569214, -0.35327341, 0.25887966, 0.21417713, -0.12188427]],
        [9.40122978e-302, -7.43499249e-301, -9.21725376e-301],
        [0.0, 0.0, -3.51780987, -3.4123528, -3.269233],
        [0.0, 1.05927474, 3.51780987, 3.4123528, 3.269233],
    ),
    (
        [[-1.07702791, -0.11723157, -0.46844245, 0.33832176, 0.7634839],
         [0.23644882, 0.43838354, 1.6900551, -0.64048284, -1.08505726],
         [-0.8012093, -0.1697388, -0.66592071, 0.3649218, 0.75145019]],
        [0.20996693, 0.58722093, 0.17518749],
        [0.0, 0.0, -0.60594721, -1.64935707, -4.1117259],
        [0.0, 4.17665283, 0.60594721, 1.64935707, 4.1117259],
    ),
]  # fmt: skip


@pytest.mark.integration
@pytest.mark.parametrize("A, w, lo, hi", _NEARLY_SINGULAR)
def test_minmax_on_nearly_singular_matrices_equals_the_exact_value(A, w, lo, hi):
    """Where HiGHS gives a wrong verdict, the closed form matches the exact rational value."""
    case = (*(np.array(x, dtype=float) for x in (A, w, lo, hi)), 1.0)
    _minmax_property(case, "zonotope")


@pytest.mark.integration
@pytest.mark.slow
@settings(max_examples=SLOW_EXAMPLES, **COMMON)
@given(cases())
def test_minmax_closed_form_equals_lp_many(case):
    """The closed-form property on 2,000 examples."""
    _minmax_property(case, "zonotope")


@pytest.mark.integration
@settings(max_examples=max(EXAMPLES // 3, 20), **COMMON)
@given(cases(), st.sampled_from(["highs", "daqp", "clarabel", "scipy"]))
def test_minmax_backends_equal_lp(case, backend):
    """Every LP back-end's min-max answer (checked at the back-end layer) equals the LP."""
    A, w, lo, hi, scale = case
    ref = _reference(A, w, lo, hi)
    res = distribute(scale * A, w, (lo, hi), "minmax", backend=backend)
    if res.status is Status.SOLVER_FAILURE:  # allowed: a back-end that says so
        return
    _check_against_lp(res, A, w, lo, hi, scale, ref, backend)


@pytest.mark.integration
@settings(max_examples=EXAMPLES, **COMMON)
@given(cases(), st.sampled_from(["pinv", "nonredundant", "qp"]))
def test_other_methods_against_independent_references(case, method):
    """pinv / nonredundant equal numpy's solves, scaled to the limits; qp within its bound."""
    _other_method_property(case, method)


#: A case 4x the examples found (RPPM_HYPOTHESIS_EXAMPLES=600): pinv on a matrix scaled by
#: 1e-150 with a subnormal wrench (6.5e-320), whose torques lose 2.5e-6 of their digits.
#: (The same search found pinv's scale 2.7e-150 where a torque sits on the side of a zero
#: limit and 0 is due; its printed inputs, rounded to 8 digits, do not reproduce it.)
_PINV_EXTREMES = [
    pytest.param(
        [[0.12573022, -0.13210486], [0.64042265, 0.10490012]], [6.5197e-320, 4.7351e-320],
        [-4.15971608, -4.15971608], [4.15971608, 4.15971608], id="subnormal-wrench",
    ),
]  # fmt: skip


@pytest.mark.integration
@pytest.mark.xfail(strict=True, reason="pinv at a 1e-150 scale: see _PINV_EXTREMES")
@pytest.mark.parametrize("A, w, lo, hi", _PINV_EXTREMES)
def test_pinv_at_extreme_scales_equals_the_reference(A, w, lo, hi):
    """The property's pinv failure at 4x the examples, kept as a fixed case."""
    case = (*(np.array(x, dtype=float) for x in (A, w, lo, hi)), 1e-150)
    _other_method_property(case, "pinv")


def _other_method_property(case, method):
    A, w, lo, hi, scale = case
    m, n = A.shape
    As = scale * A
    if method == "nonredundant" and m != n:
        with pytest.raises(RPPMError):
            distribute(As, w, (lo, hi), method)
        return
    try:
        res = distribute(As, w, (lo, hi), method)
    except RPPMError:
        assert method == "nonredundant"  # a singular square matrix
        return
    assert np.all(np.isfinite(res.tau))
    ref = _reference(A, w, lo, hi)
    if ref[0] == "singular":
        assert res.status is Status.SINGULAR
        return
    if not w.any():
        assert res.ok and not res.tau.any()
        return
    if method in ("pinv", "nonredundant"):
        wn = np.max(np.abs(w))
        tau = np.linalg.lstsq(A, w / wn, rcond=None)[0]
        lim = np.where(tau > 0, hi, -lo)
        with np.errstate(divide="ignore"):
            r = np.where(
                tau == 0, 0.0, np.where(lim > 0, np.abs(tau) / np.where(lim > 0, lim, 1), np.inf)
            )
        ratio = float(r.max()) * wn / scale
        if ratio <= 1.0:
            assert res.ok
            if np.max(np.abs(tau)) * wn / scale < 1e-290:
                return  # subnormal torques: a few significant bits only
            tol = max(1e-9, ref[2])
            np.testing.assert_allclose(
                res.tau * scale / wn, tau, rtol=tol, atol=tol * np.abs(tau).max()
            )
        else:
            assert res.status is Status.INFEASIBLE
            expected = 0.0 if math.isinf(ratio) else 1.0 / ratio
            assert res.scale == pytest.approx(expected, rel=max(1e-9, ref[2]), abs=1e-300)
        return
    if ref[0] == "cone" or (ref[2] > REL and res.status is Status.INFEASIBLE and not res.scale):
        if ref[2] == REL:
            assert res.status is Status.INFEASIBLE and res.scale == 0.0
        return
    s_true = ref[1][0] / scale * ref[1][1]
    if res.status is Status.SOLVER_FAILURE:
        pytest.skip("qp back-end reported a failure")
    bound = math.sqrt(1 + n * 1e-2)
    if res.ok:
        assert s_true * (1 - 1e-7) <= res.max_ratio <= s_true * bound * (1 + 1e-7)
    else:
        assert res.status is Status.INFEASIBLE
        assert 1 / (s_true * bound) * (1 - 1e-7) <= res.scale <= 1 / s_true * (1 + 1e-7)


def _warm_property(data):
    m = data.draw(st.sampled_from([2, 3]))
    n = data.draw(st.integers(m, 6))
    seed = data.draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    lkind = data.draw(st.sampled_from(["sym", "one_sided", "locked", "zero"]))
    lo, hi = -rng.uniform(0.5, 4, n), rng.uniform(0.5, 4, n)
    if lkind == "one_sided":
        lo[0] = 0.0
        hi[-1] = 0.0
    elif lkind in ("locked", "zero"):
        lo[-1] = hi[-1] = 0.0
    scale = 10.0 ** data.draw(st.sampled_from([0, 0, -150, 150]))
    A0, A1 = rng.normal(size=(2, m, n))
    zero_col = data.draw(st.booleans())
    solver = DistributionSolver(n, (lo, hi), n_rows=m)
    steps = 40
    for t in range(steps):
        if t % 13 == 12:  # an abrupt jump: a new matrix far away, a flipped wrench
            A0 = rng.normal(size=(m, n))
        A = A0 + 0.3 * np.sin(0.05 * t) * A1
        if zero_col:
            A[:, 0] = 0.0
        w = np.r_[np.cos(0.1 * t), np.sin(0.1 * t), 0.2][:m] * (1.0 if t % 17 < 9 else -1.0)
        w = w * rng.choice([0.3, 1.0, 3.0])
        res = solver.solve(scale * A, w)
        ref = _reference(A, w, lo, hi)
        _check_against_lp(res, A, w, lo, hi, scale, ref, "warm")


@pytest.mark.integration
@settings(max_examples=max(EXAMPLES // 5, 10), **COMMON)
@given(st.data())
def test_warm_sequences_equal_lp(data):
    """Warm-started sequences (smooth, with jumps; zero, one-sided, locked limits) equal the LP."""
    _warm_property(data)


@pytest.mark.integration
@pytest.mark.slow
@settings(max_examples=SLOW_EXAMPLES // 4, **COMMON)
@given(st.data())
def test_warm_sequences_equal_lp_many(data):
    """The warm-sequence property on 500 sequences of 40 cycles."""
    _warm_property(data)


@settings(max_examples=max(EXAMPLES // 3, 20), **COMMON)
@given(
    st.sampled_from(
        [
            "abc",
            None,
            [[1.0, 2.0], [3.0]],
            [["a", "b"], ["c", "d"]],
            np.zeros((3, 0)),
            np.zeros((0,)),
            np.ones((4, 6)),
            np.ones(6),
            {"a": 1},
        ]
    ),
    st.sampled_from(["minmax", "pinv", "qp"]),
)
def test_bad_matrices_raise_named_errors(bad, method):
    """Strings, ragged lists, None, empty and misshapen arrays raise an RPPMError."""
    with pytest.raises(RPPMError):
        distribute(bad, [1.0, 0.0, 0.0], 1.0, method)
    solver = DistributionSolver(6, 1.0)
    with pytest.raises(RPPMError):
        solver.solve(bad, [1.0, 0.0, 0.0])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"method": "pnorm_bfgs", "p": float("nan")},
        {"method": "pnorm_bfgs", "p": 0.0},
        {"method": "pnorm_bfgs", "perturbation": 0.0},
        {"method": "pnorm_bfgs", "max_iter": 0},
        {"method": "qp", "regularisation": float("nan")},
        {"method": "minmax", "backend": "nope"},
        {"method": "qp", "backend": "zonotope"},
        {"method": "nope"},
        {"method": "pinv", "backend": "highs"},
    ],
)
def test_bad_settings_raise_named_errors(kwargs):
    """NaN or zero exponents and steps, unknown methods or back-ends: named errors."""
    A = np.random.default_rng(0).normal(size=(3, 6))
    with pytest.raises(RPPMError):
        distribute(A, [1.0, 0.0, 0.0], 1.0, **kwargs)
