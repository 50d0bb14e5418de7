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
    """The min-max ratio is at most the pseudo-inverse's and the p-norm BFGS's (and qp's)."""
    A, limits, rng = random_case(seed, m=3, n=6)
    w = _feasible_wrench(A, limits, rng, 0.2)
    best = distribute(A, w, limits, "minmax").max_ratio
    for method in ("pinv", "pnorm_bfgs", "qp"):
        assert best <= distribute(A, w, limits, method).max_ratio * (1 + 1e-12)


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
