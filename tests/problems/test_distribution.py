"""Torque distribution: exactness, ordering of methods, continuity, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from rppm_opt.errors import (
    InfeasibleWrenchError,
    NonFiniteInputError,
    RankDeficientError,
    ShapeError,
    TorqueLimitError,
)
from rppm_opt.problems import Status, capacity_lp, distribute, torque_limits
from tests.problems.cases import random_case

FAST_METHODS = ("pinv", "minmax", "qp")


def _feasible_wrench(A, limits, rng, fraction=0.6):
    """A random wrench at ``fraction`` of the LP capacity in its direction."""
    d = rng.normal(size=A.shape[0])
    return fraction * capacity_lp(A, limits, d) * d


@pytest.mark.parametrize("seed", range(30))
def test_results_produce_the_wrench_within_limits(seed):
    """Every OPTIMAL result satisfies A tau = wrench within 1e-9 and stays within its limits."""
    A, limits, rng = random_case(seed)
    lim = torque_limits(limits, A.shape[1])
    w = _feasible_wrench(A, limits, rng, 0.3)
    for method in FAST_METHODS:
        res = distribute(A, w, limits, method)
        if res.status is Status.OPTIMAL:
            assert np.linalg.norm(A @ res.tau - w) <= 1e-9 * np.linalg.norm(w)
            assert np.all(res.tau >= lim.lo - 1e-12) and np.all(res.tau <= lim.hi + 1e-12)
    assert distribute(A, w, limits, "minmax").status is Status.OPTIMAL


@pytest.mark.parametrize("seed", range(30))
def test_minmax_ratio_is_inverse_lp_capacity(seed):
    """The min-max ratio of w equals 1 / (LP capacity along w): two independent LPs agree."""
    A, limits, rng = random_case(seed)
    w = rng.normal(size=A.shape[0])
    res = distribute(A, w, limits, "minmax")
    cap = capacity_lp(A, limits, w)
    expected = 1.0 / cap
    if expected > 1.0:
        assert res.status is Status.INFEASIBLE
        assert res.scale == pytest.approx(cap, rel=1e-9)
    else:
        assert res.max_ratio == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("seed", range(8))
def test_minmax_never_above_pinv_or_bfgs(seed):
    """The min-max ratio is at most the pseudo-inverse's, the p-norm BFGS's and qp's."""
    A, limits, rng = random_case(seed, m=3, n=6)
    w = _feasible_wrench(A, limits, rng, 0.2)
    best = distribute(A, w, limits, "minmax").max_ratio
    assert best == pytest.approx(1.0 / capacity_lp(A, limits, w), rel=1e-9)
    for method in ("pinv", "pnorm_bfgs", "qp"):
        assert best <= distribute(A, w, limits, method).max_ratio * (1 + 1e-12)


def _pnorm_objective(A, w, lim, p):
    """The BFGS objective over the null space (largest limit times the p-norm of the ratios)
    and its minimum by Nelder-Mead, a derivative-free method independent of the BFGS."""
    from scipy.optimize import minimize

    V = np.linalg.svd(A)[2][A.shape[0] :].T
    t0 = np.linalg.lstsq(A, w, rcond=None)[0]
    ref = float(np.max(lim.magnitude))

    def f(t):
        r = np.where(t > 0, t / lim.hi, t / lim.lo)
        return ref * float(np.sum(np.abs(r) ** p) ** (1.0 / p))

    opts = {"xatol": 1e-12, "fatol": 1e-14, "maxiter": 40000, "maxfev": 40000}
    res = minimize(lambda v: f(t0 + V @ v), np.zeros(V.shape[1]), method="Nelder-Mead",
                   options=opts)  # fmt: skip
    return f, float(res.fun)


@pytest.mark.parametrize("seed", range(6))
def test_bfgs_reaches_the_pnorm_minimum_with_any_limits(seed):
    """BFGS (symmetric, per-joint and asymmetric limits) ends within 1e-5 of the p-norm
    minimum found by Nelder-Mead, and strictly below the pseudo-inverse's p-norm where that
    is not already minimal (the pseudo-inverse ignores asymmetric limits)."""
    A, limits, rng = random_case(seed, m=3, n=5)
    lim = torque_limits(limits, A.shape[1])
    w = _feasible_wrench(A, limits, rng, 0.2)
    f, fmin = _pnorm_objective(A, w, lim, 50.0)
    res = distribute(A, w, limits, "pnorm_bfgs")
    pinv = distribute(A, w, limits, "pinv")
    assert fmin * (1 - 1e-9) <= f(res.tau) <= fmin * (1 + 1e-5)  # measured <= 1.2e-6
    if f(pinv.tau) > fmin * (1 + 1e-2):
        assert f(res.tau) < f(pinv.tau) - 0.5 * (f(pinv.tau) - fmin)


@pytest.mark.parametrize("seed", range(8))
def test_qp_excess_bounded_by_regularisation(seed):
    """The qp ratio is within the documented factor sqrt(1 + n eps) of the min-max optimum."""
    A, limits, rng = random_case(seed, m=3, n=6)
    w = _feasible_wrench(A, limits, rng, 0.5)
    s_lp = distribute(A, w, limits, "minmax").max_ratio
    for eps in (1e-3, 1e-1):
        s_qp = distribute(A, w, limits, "qp", regularisation=eps).max_ratio
        assert s_lp * (1 - 1e-9) <= s_qp <= s_lp * np.sqrt(1 + 6 * eps) * (1 + 1e-9)


def test_nonredundant_equals_square_solve():
    """The non-redundant method equals numpy's square solve on a 3x3 matrix."""
    A, limits, rng = random_case(1, m=3, n=3)
    w = _feasible_wrench(A, limits, rng, 0.5)
    res = distribute(A, w, limits, "nonredundant")
    np.testing.assert_allclose(res.tau, np.linalg.solve(A, w), rtol=1e-12)
    assert res.ok


def _switching_path():
    """A path A(t) where a fixed joint's column crosses the optimal facet plane at t = 1."""
    rng = np.random.default_rng(11)
    A0 = rng.normal(size=(3, 6))
    w = np.array([1.0, 0.5, 0.2])
    res = distribute(A0, w, 1.0, "minmax")
    free = [i for i in range(6) if i not in res.joints_at_limit]
    n = np.cross(A0[:, free[0]], A0[:, free[1]])
    n /= np.linalg.norm(n)
    k = res.joints_at_limit[0]

    def A_of(t):
        A = A0.copy()
        A[:, k] = A0[:, k] - t * (n @ A0[:, k]) * n
        return A

    return A_of, w, k


def test_qp_continuous_where_minmax_jumps():
    """Across a vertex switch min-max torques jump by a fixed amount; qp's change shrinks to 0."""
    A_of, w, k = _switching_path()
    mm_jumps, qp_jumps = [], []
    for delta in (1e-3, 1e-5, 1e-7):
        a, b = A_of(1.0 - delta), A_of(1.0 + delta)
        mm = distribute(a, w, 1.0, "minmax").tau - distribute(b, w, 1.0, "minmax").tau
        qp = distribute(a, w, 1.0, "qp").tau - distribute(b, w, 1.0, "qp").tau
        mm_jumps.append(abs(mm[k]))  # the joint whose column crosses the facet plane
        qp_jumps.append(np.abs(qp).max())
    s = distribute(A_of(1.0), w, 1.0, "minmax").max_ratio
    assert min(mm_jumps) > s  # joint k flips from +s to -s (a jump of 2s)
    assert qp_jumps[2] < 1e-4 * mm_jumps[2]
    assert qp_jumps[0] > qp_jumps[1] > qp_jumps[2]


def test_out_of_reach_is_a_status_with_best_scale():
    """A wrench beyond capacity: INFEASIBLE, scale = LP capacity fraction, tau makes scale*w."""
    A, limits, rng = random_case(4, m=3, n=6)
    d = rng.normal(size=3)
    cap = capacity_lp(A, limits, d)
    w = 2.5 * cap * d
    res = distribute(A, w, limits, "minmax")
    assert res.status is Status.INFEASIBLE
    assert res.scale == pytest.approx(1 / 2.5, rel=1e-9)
    np.testing.assert_allclose(A @ res.tau, res.scale * w, rtol=1e-9, atol=1e-12)
    assert res.max_ratio == pytest.approx(1.0, rel=1e-9)
    with pytest.raises(InfeasibleWrenchError, match="scale"):
        distribute(A, w, limits, "minmax", strict=True)


def test_rank_deficient_matrix_is_singular():
    """Rank-deficient A: SINGULAR status with least-squares torques; strict raises."""
    A = np.array([[1.0, 0.0, 1.0, 2.0], [0.0, 1.0, 1.0, 0.0], [1.0, 0.0, 1.0, 2.0]])
    w = np.array([1.0, 1.0, 1.0])
    for method in ("pinv", "minmax", "qp", "pnorm_bfgs"):
        res = distribute(A, w, 5.0, method)
        assert res.status is Status.SINGULAR
        np.testing.assert_allclose(res.tau, np.linalg.lstsq(A, w, rcond=None)[0])
    with pytest.raises(RankDeficientError, match="rank 2"):
        distribute(A, w, 5.0, "minmax", strict=True)


@pytest.mark.parametrize(
    ("A", "w", "limits", "method", "error"),
    [
        (
            np.array([[np.nan, 1.0, 0.0], [0.0, 1.0, 1.0]]),
            [1.0, 0.0],
            1.0,
            "minmax",
            NonFiniteInputError,
        ),
        (np.eye(3), [1.0, np.inf, 0.0], 1.0, "minmax", NonFiniteInputError),
        (np.eye(3), [1.0, 0.0], 1.0, "minmax", ShapeError),
        (np.ones((4, 6)), np.ones(4), 1.0, "minmax", ShapeError),
        (np.ones(6), np.ones(3), 1.0, "minmax", ShapeError),
        (np.ones((3, 6)), np.ones(3), 1.0, "nonredundant", ShapeError),
        (np.eye(3), np.ones(3), [-1.0, 1.0, 1.0], "minmax", TorqueLimitError),
        (np.eye(3), np.ones(3), [1.0, 1.0], "minmax", TorqueLimitError),
        (np.eye(3), np.ones(3), ([0.5] * 3, [1.0] * 3), "minmax", TorqueLimitError),
    ],
)
def test_bad_input_raises(A, w, limits, method, error):
    """Non-finite or misshapen A / wrench and bad limits raise the specific RPPM error."""
    with pytest.raises(error):
        distribute(A, w, limits, method)


# --- regressions: the wrong answers at the edges (issue 13), each against an LP or a solve


def _thesis_matrix():
    from rppm_opt.studies.chapter5 import THESIS_POSE, chapter5_robots

    return chapter5_robots()[1].wrench_matrix(THESIS_POSE)


def _lp(A, w, lo, hi):
    from tests.problems.test_properties_distribution import lp_value

    return lp_value(np.asarray(A, float), np.asarray(w, float), np.asarray(lo, float),
                    np.asarray(hi, float))  # fmt: skip


@pytest.mark.integration
def test_locked_joint_minmax_equals_lp():
    """Thesis matrix, joint 6 locked (limit 0): min-max is OPTIMAL at the LP optimum 0.334."""
    A = _thesis_matrix()
    res = distribute(A, (20.0, 0.0, 0.5), [4.2] * 5 + [0.0])
    expected = _lp(A, (20.0, 0.0, 0.5), [-4.2] * 5 + [0.0], [4.2] * 5 + [0.0])
    assert expected == pytest.approx(0.334, abs=1e-3)
    assert res.status is Status.OPTIMAL
    assert res.max_ratio == pytest.approx(expected, rel=1e-9)
    assert res.tau[5] == 0.0


@pytest.mark.integration
@pytest.mark.parametrize("backend", ["highs", "scipy", "clarabel", "qpoases"])
def test_locked_joint_backends_leave_exact_zero(backend):
    """LP back-ends with a locked joint: OPTIMAL at the LP optimum, exactly zero on the joint."""
    A = _thesis_matrix()
    res = distribute(A, (20.0, 0.0, 0.5), [4.2] * 5 + [0.0], backend=backend)
    expected = _lp(A, (20.0, 0.0, 0.5), [-4.2] * 5 + [0.0], [4.2] * 5 + [0.0])
    assert res.status is Status.OPTIMAL
    assert res.max_ratio == pytest.approx(expected, rel=1e-8)
    assert res.tau[5] == 0.0


@pytest.mark.parametrize("method", ["pinv", "nonredundant"])
def test_violated_zero_limit_is_not_optimal(method):
    """A closed-form torque on the side of a zero limit: INFEASIBLE, scale 0 (not OPTIMAL)."""
    rng = np.random.default_rng(5)
    n = 3 if method == "nonredundant" else 6
    A = rng.normal(size=(3, n))
    w = np.array([0.1, 0.05, 0.0])
    tau = np.linalg.lstsq(A, w, rcond=None)[0]
    k = int(np.argmin(tau))
    assert tau[k] < 0.0
    lo = np.full(n, -10.0)
    lo[k] = 0.0  # joint k may only push, the method's torque pulls
    res = distribute(A, w, (lo, np.full(n, 10.0)), method)
    assert res.status is Status.INFEASIBLE and res.scale == 0.0
    assert not res.tau.any()


def test_one_sided_ratio_counts_a_violated_zero_limit():
    """The gauge of a torque on the side of a zero (or -0.0) limit is infinite, not -inf."""
    from rppm_opt.problems.limits import TorqueLimits

    lim = TorqueLimits([0.0, -1.0, -0.0], [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(lim.ratios([-1.0, 0.5, 1e-17]), [np.inf, np.inf, np.inf])
    assert lim.ratio([0.5, -0.5, 0.0]) == 0.5


@pytest.mark.integration
def test_wrench_outside_the_cone_is_infeasible_scale_zero():
    """Push-only joints and a wrench no scaled copy of the set reaches: INFEASIBLE, scale 0."""
    A = _thesis_matrix()
    limits = ([0.0] * 6, [4.2] * 6)
    w = -A @ np.ones(6)  # reachable only with pulling torques
    assert _lp(A, w, *limits) == np.inf
    for backend in ("zonotope", "highs"):
        res = distribute(A, w, limits, backend=backend)
        assert res.status is Status.INFEASIBLE and res.scale == 0.0, backend
    with pytest.raises(InfeasibleWrenchError):
        distribute(A, w, limits, strict=True)


@pytest.mark.parametrize("cond", [1e8, 1e9, 1e10])
def test_ill_conditioned_matrix_is_not_a_solver_failure(cond):
    """Condition 1e8-1e10: OPTIMAL (backward-error residual test), ratio equal to the solve."""
    rng = np.random.default_rng(2)
    U = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    V = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    A = U @ np.diag([1.0, 0.5, 1.0 / cond]) @ V.T
    w = np.array([1.0, 2.0, 0.5])
    tau = np.linalg.solve(A, w)
    limit = 2.0 * np.abs(tau).max()
    # the QP back-ends themselves fail at condition 1e10 (a true SOLVER_FAILURE)
    methods = (
        ("nonredundant", "pinv", "minmax", "qp")
        if cond < 1e10
        else ("nonredundant", "pinv", "minmax")
    )
    for method in methods:
        res = distribute(A, w, limit, method)
        assert res.status is Status.OPTIMAL, (method, res)
        assert res.max_ratio == pytest.approx(np.abs(tau).max() / limit, rel=1e-15 * cond)


@pytest.mark.parametrize("c", [1e-150, 1e-100, 1e100, 1e150])
@pytest.mark.parametrize("method", ["nonredundant", "pinv", "minmax", "qp"])
def test_scaled_matrix_gives_the_scaled_answer(c, method):
    """tau(c A, c w) = tau(A, w) for c from 1e-150 to 1e150: no crash, inf or NaN."""
    A = _thesis_matrix()[:, :3] if method == "nonredundant" else _thesis_matrix()
    w = np.array([20.0, 0.0, 0.5])
    ref = distribute(A, w, 4.2, method)
    res = distribute(c * A, c * w, 4.2, method)
    assert res.status is ref.status
    np.testing.assert_allclose(res.tau, ref.tau, rtol=1e-12, atol=1e-12)
    assert res.max_ratio == pytest.approx(ref.max_ratio, rel=1e-12)


@pytest.mark.integration
def test_scaled_matrix_alone_scales_the_ratio():
    """A scaled by 1e-150 with the same wrench: ratio 1e150 times larger, INFEASIBLE scale."""
    A = _thesis_matrix()
    w = np.array([20.0, 0.0, 0.5])
    s = _lp(A, w, [-4.2] * 6, [4.2] * 6)
    res = distribute(1e-150 * A, w, 4.2)
    assert res.status is Status.INFEASIBLE
    assert res.scale == pytest.approx(1e-150 / s, rel=1e-9)
    np.testing.assert_allclose(1e-150 * A @ res.tau, res.scale * w, rtol=1e-9)


@pytest.mark.integration
@pytest.mark.parametrize("size", [1e-310, 1e-320])
def test_subnormal_wrench_is_answered_exactly_by_every_backend(size):
    """Subnormal wrenches: every back-end's OPTIMAL answer has the LP ratio to the last
    subnormal place and produces the wrench (or the status is a failure)."""
    A = _thesis_matrix()
    unit = np.array([1.0, 0.0, 0.5])
    w = unit * size
    s = _lp(A, unit, [-4.2] * 6, [4.2] * 6) * size
    ulp = 5e-324  # the spacing of subnormal floats
    for backend in ("zonotope", "highs", "daqp", "clarabel", "osqp", "scipy"):
        res = distribute(A, w, 4.2, backend=backend)
        if res.status is Status.OPTIMAL:
            assert res.max_ratio == pytest.approx(s, rel=1e-9, abs=2 * ulp), backend
            floor = 6 * np.abs(A).max() * ulp  # torques carry up to half an ulp each
            assert np.abs(A @ res.tau - w).max() <= 1e-9 * np.abs(w).max() + floor, backend
        else:
            assert res.status is Status.SOLVER_FAILURE, backend


@pytest.mark.parametrize(
    ("bad", "what"),
    [
        ([[1.0, 2.0], [3.0]], "rectangular"),
        ("abc", "numbers"),
        ([["a", "b", "c"], ["d", "e", "f"]], "rectangular"),
        (None, "numbers"),
    ],
)
def test_non_numeric_matrix_is_a_named_error(bad, what):
    """Ragged lists, strings and None: NotNumericError quoting the value, not a numpy error."""
    from rppm_opt.errors import NotNumericError

    with pytest.raises(NotNumericError, match=what):
        distribute(bad, [1.0, 0.0], 1.0)


def test_non_numeric_limits_and_wrench_are_named_errors():
    """A string limit or wrench: TorqueLimitError / NotNumericError quoting it."""
    from rppm_opt.errors import NotNumericError

    with pytest.raises(TorqueLimitError, match="abc"):
        distribute(np.eye(3), [1.0, 0.0, 0.0], "abc")
    with pytest.raises(TorqueLimitError, match="x"):
        distribute(np.eye(3), [1.0, 0.0, 0.0], (["x"] * 3, [1.0] * 3))
    with pytest.raises(NotNumericError, match="oops"):
        distribute(np.eye(3), "oops", 1.0)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"p": float("nan")}, "nan"),
        ({"p": 0.0}, "0.0"),
        ({"perturbation": 0.0}, "perturbation"),
        ({"gradient_tol": -1.0}, "-1.0"),
    ],
)
def test_bfgs_bad_settings_are_named_errors(kwargs, fragment):
    """p = NaN, p = 0, a zero perturbation: InvalidSettingError quoting the value."""
    from rppm_opt.errors import InvalidSettingError

    with pytest.raises(InvalidSettingError, match=fragment):
        distribute(_thesis_matrix(), [1.0, 0.0, 0.0], 4.2, "pnorm_bfgs", **kwargs)


def test_bfgs_stall_is_not_convergence():
    """The thesis settings stall above the optimum: not converged, ITERATION_LIMIT status."""
    from rppm_opt.problems import pnorm_bfgs, torque_limits

    A = _thesis_matrix()
    res = pnorm_bfgs(A, np.array([1.0, 0.0, 0.0]), torque_limits(4.2, 6))
    assert not res.converged and "stalled" in res.reason
    d = distribute(A, [1.0, 0.0, 0.0], 4.2, "pnorm_bfgs")
    assert d.status is Status.ITERATION_LIMIT
    # a tight gradient tolerance with a fine perturbation converges
    tight = pnorm_bfgs(A, np.array([1.0, 0.0, 0.0]), torque_limits(4.2, 6), p=8,
                       perturbation=1e-7, gradient_tol=1e-4, stall_rtol=0.0)  # fmt: skip
    assert tight.converged


def test_highs_prints_nothing_to_stdout():
    """A HiGHS solve in a fresh process writes nothing to stdout (so --json output parses)."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    code = (
        "import numpy as np\n"
        "from rppm_opt.problems import distribute\n"
        "r = distribute(np.eye(3), [1.0, 0.0, 0.0], 2.0, backend='highs')\n"
        "r = distribute(np.eye(3), [1.0, 0.0, 0.0], 2.0, backend='qpoases')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=root,
        env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"}, check=True,
    )  # fmt: skip
    assert out.stdout == ""


_NEAR_RANK_DEFICIENT = (
    [[0.051445515606977375, -0.05405385234439392, 0.2620441861306242, 0.042922382281995644],
     [-0.21918188688039927, 0.14795523207529962, 0.5335626875531421, 0.3875207412030617],
     [0.07984822878754665, -0.0674287439513739, 0.07671838768286701, -0.04745848363946174]],
    [-0.06426733147201713, 0.6832317352748429, -0.33259733674330677],
)  # fmt: skip


def test_qp_on_a_nearly_rank_deficient_matrix_answers_like_the_minmax_closed_form():
    """A matrix of singular values 0.74, 0.23 and 7e-9 (found by the property tests at four
    times their examples): the QP's back-ends once got torques of 1e7 against weights of
    1e-16 and HiGHS hung (or died of a floating-point exception). Run in a subprocess with a
    timeout, so a hang fails; the reachable scale equals the closed form's."""
    import json
    import subprocess
    import sys

    code = (
        "import json, numpy as np\n"
        "from rppm_opt.problems import distribute\n"
        f"A, w = np.array({_NEAR_RANK_DEFICIENT[0]!r}), np.array({_NEAR_RANK_DEFICIENT[1]!r})\n"
        "out = []\n"
        "for L in (1.0, 4.2):\n"
        "    for be in (None, 'highs', 'clarabel'):\n"
        "        r = distribute(A, w, L, 'qp', backend=be)\n"
        "        out.append([r.status.value, r.scale])\n"
        "print(json.dumps(out))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, check=True)  # fmt: skip
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    A, w = np.array(_NEAR_RANK_DEFICIENT[0]), np.array(_NEAR_RANK_DEFICIENT[1])
    for k, L in enumerate((1.0, 4.2)):
        ref = distribute(A, w, L, "minmax")  # the exact closed form
        assert ref.status is Status.INFEASIBLE
        for status, scale in got[3 * k : 3 * k + 3]:
            assert status == Status.INFEASIBLE.value
            assert scale == pytest.approx(ref.scale, rel=1e-6)
