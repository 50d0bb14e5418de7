"""The per-cycle solver: warm starts give the cold answers along smooth sequences."""

from __future__ import annotations

import numpy as np
import pytest

from rppm_opt.errors import ShapeError
from rppm_opt.problems import DistributionSolver, Status, distribute


def _path(m: int, n: int, steps: int, seed: int = 3):
    rng = np.random.default_rng(seed)
    A0, A1, A2 = rng.normal(size=(3, m, n))
    t = np.linspace(0.0, 1.0, steps)
    As = [A0 + 0.3 * np.sin(2 * np.pi * s) * A1 + 0.2 * np.cos(3 * s) * A2 for s in t]
    ws = [np.r_[np.cos(4 * s), np.sin(4 * s), 0.1][:m] * 0.8 for s in t]
    return As, ws


@pytest.mark.parametrize(
    ("method", "backend", "m"),
    [
        ("minmax", "zonotope", 3),
        ("minmax", "zonotope", 2),
        ("minmax", "daqp", 3),
        ("minmax", "osqp", 3),
        ("qp", "daqp", 3),
        ("qp", "osqp", 3),
    ],
)
def test_warm_equals_cold(method, backend, m):
    """Along a smooth sequence every warm-started solve equals a cold distribute() call."""
    As, ws = _path(m, 6, 300)
    solver = DistributionSolver(6, 2.0, method, backend, n_rows=m)
    for A, w in zip(As, ws, strict=True):
        warm = solver.solve(A, w)
        cold = distribute(A, w, 2.0, method)
        assert warm.status is cold.status
        assert warm.max_ratio == pytest.approx(cold.max_ratio, rel=1e-7)
        np.testing.assert_allclose(A @ warm.tau, warm.scale * w, rtol=1e-9, atol=1e-12)
        if method == "qp" or backend == "zonotope":
            np.testing.assert_allclose(warm.tau, cold.tau, atol=1e-6)


def test_warm_facet_check_carries_most_cycles():
    """The zonotope warm start answers nearly every cycle of a smooth path without a full solve."""
    As, ws = _path(3, 6, 500)
    solver = DistributionSolver(6, 2.0)
    for A, w in zip(As, ws, strict=True):
        solver.solve(A, w)
    assert solver.warm_hits + solver.cold_solves == 500
    assert solver.cold_solves < 25


def test_warm_out_of_reach_matches_distribute():
    """Beyond capacity the warm path reports the same INFEASIBLE scale as distribute()."""
    As, ws = _path(3, 6, 50)
    solver = DistributionSolver(6, 0.05)
    for A, w in zip(As, ws, strict=True):
        warm, cold = solver.solve(A, w), distribute(A, w, 0.05)
        assert warm.status is cold.status is Status.INFEASIBLE
        assert warm.scale == pytest.approx(cold.scale, rel=1e-9)


def test_wrong_shape_raises():
    """A matrix of another layout is a ShapeError, not a silent wrong answer."""
    solver = DistributionSolver(6, 2.0)
    with pytest.raises(ShapeError):
        solver.solve(np.ones((3, 5)), np.ones(3))


@pytest.mark.parametrize(("method", "backend"), [("minmax", "zonotope"), ("qp", "daqp")])
def test_zero_wrench_gives_zero_torques_without_a_solve(method, backend):
    """Free motion (zero wrench): zero torques, as a cold solve finds, and no solver call."""
    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, 6))
    solver = DistributionSolver(6, 4.2, method, backend)
    res = solver.solve(A, np.zeros(3))
    cold = distribute(A, np.zeros(3), 4.2, method=method)
    np.testing.assert_allclose(res.tau, cold.tau, atol=1e-12)
    assert res.status is Status.OPTIMAL and res.max_ratio == 0.0
    assert solver.cold_solves == 0


@pytest.mark.integration
def test_warm_sequences_with_a_zero_limit_equal_the_lp():
    """2,000 warm cycles (smooth, with jumps) with a locked and a one-sided joint equal the LP."""
    from tests.problems.test_properties_distribution import lp_value

    rng = np.random.default_rng(7)
    lo, hi = np.full(6, -2.0), np.full(6, 2.0)
    lo[5] = hi[5] = 0.0  # locked
    lo[0] = 0.0  # push only
    As, ws = _path(3, 6, 2000, seed=8)
    solver = DistributionSolver(6, (lo, hi))
    wrong = 0
    for t, (A, w) in enumerate(zip(As, ws, strict=True)):
        if t % 250 == 100:
            A = rng.normal(size=(3, 6))
        res = solver.solve(A, w)
        s = lp_value(A, w, lo, hi)
        ok = (
            res.status is Status.OPTIMAL and res.max_ratio == pytest.approx(s, rel=1e-9)
            if s <= 1.0
            else res.status is Status.INFEASIBLE and res.scale == pytest.approx(1 / s, rel=1e-9)
        )
        wrong += not ok
        assert res.tau[5] == 0.0 and res.tau[0] >= 0.0
    assert wrong == 0
    assert solver.cold_solves < 200


@pytest.mark.parametrize(
    "limits", [([0.0] * 6, [2.0] * 6), ([-2.0] * 5 + [0.0], [2.0] * 5 + [0.0])]
)
def test_no_cycle_calls_an_lp_solver(limits, monkeypatch):
    """Locked, one-sided, zero columns, jumps: the per-cycle min-max never calls a back-end."""
    from rppm_opt.problems import backends as solvers

    def boom(*args, **kwargs):
        raise AssertionError("a back-end was called")

    for name in list(solvers.BACKENDS):
        monkeypatch.setitem(solvers.BACKENDS, name, boom)
    As, ws = _path(3, 6, 300)
    solver = DistributionSolver(6, limits)
    rng = np.random.default_rng(1)
    for t, (A, w) in enumerate(zip(As, ws, strict=True)):
        A = A.copy()
        if t % 50 == 10:
            A[:, 2] = 0.0  # a zero column
        if t % 70 == 20:
            A = rng.normal(size=(3, 6))  # a jump
        res = solver.solve(A, w if t % 90 < 45 else -w)
        assert res.status in (Status.OPTIMAL, Status.INFEASIBLE)


def test_osqp_settings_it_rejects_are_a_named_error():
    """OSQP settings that make it throw: InvalidSettingError naming them."""
    from rppm_opt.errors import InvalidSettingError

    with pytest.raises(InvalidSettingError, match="bogus"):
        DistributionSolver(6, 2.0, "qp", "osqp", settings={"bogus": 1})


def test_osqp_update_failure_is_handled(monkeypatch):
    """An OSQP update that throws: the cycle is solved cold and still equals distribute()."""
    As, ws = _path(3, 6, 5)
    solver = DistributionSolver(6, 2.0, "qp", "osqp")
    solver.solve(As[0], ws[0])

    def broken(**kwargs):
        raise ValueError("update rejected")

    monkeypatch.setattr(solver._osqp, "update", broken)
    res = solver.solve(As[1], ws[1])
    cold = distribute(As[1], ws[1], 2.0, "qp")
    assert res.status is cold.status
    np.testing.assert_allclose(res.tau, cold.tau, atol=1e-6)


def test_non_numeric_input_to_the_solver_is_a_named_error():
    """A string or ragged matrix given to solve(): NotNumericError."""
    from rppm_opt.errors import NotNumericError

    solver = DistributionSolver(6, 2.0)
    with pytest.raises(NotNumericError):
        solver.solve("abc", [1.0, 0.0, 0.0])
    with pytest.raises(NotNumericError):
        solver.solve([[1.0] * 6, [1.0] * 5, [1.0] * 6], [1.0, 0.0, 0.0])
