"""Thesis Tables 5.1-5.2 and the section 5.5.3 example, reproduced at the thesis pose."""

from __future__ import annotations

import numpy as np
import pytest

from rppm_opt.problems.capability import capacity, capacity_lp, max_moment, moment_capacity
from rppm_opt.problems.distribution import distribute
from rppm_opt.studies.chapter5 import (
    THESIS_POSE,
    THESIS_TABLE,
    THESIS_TAU_MAX,
    chapter5_robots,
    chapter5_rows,
    method_capacity,
    pinv_max_moment,
)


@pytest.fixture(scope="module")
def matrices():
    nonred, full = chapter5_robots()
    return nonred.wrench_matrix(THESIS_POSE), full.wrench_matrix(THESIS_POSE)


@pytest.mark.parametrize(("quantity", "direction"), [("fx", (1, 0, 0)), ("fy", (0, 1, 0))])
@pytest.mark.parametrize("method", ["nonredundant", "pinv"])
def test_scaling_capacities_match_the_thesis(matrices, quantity, direction, method):
    """Non-redundant and pseudo-inverse fx, fy capacities are within 0.3 % of Table 5.1/5.2."""
    a = matrices[0] if method == "nonredundant" else matrices[1]
    value = method_capacity(a, THESIS_TAU_MAX, direction, method)
    assert value == pytest.approx(THESIS_TABLE[(quantity, method)], rel=3e-3)


def test_nonredundant_capacity_is_the_exact_one(matrices):
    """For the square layout the scaling-factor capacity is exact (equals the LP optimum)."""
    a3 = matrices[0]
    for d in np.eye(3):
        s = method_capacity(a3, THESIS_TAU_MAX, d, "nonredundant")
        assert s == pytest.approx(capacity_lp(a3, THESIS_TAU_MAX, d), rel=1e-9)


@pytest.mark.parametrize(("quantity", "direction"), [("fx", (1, 0, 0)), ("fy", (0, 1, 0))])
def test_minmax_at_or_above_bfgs(matrices, quantity, direction):
    """Exact min-max capacity >= the thesis's BFGS figure and >= our BFGS reference."""
    a6 = matrices[1]
    exact = capacity(a6, THESIS_TAU_MAX, direction)
    bfgs = method_capacity(a6, THESIS_TAU_MAX, direction, "pnorm_bfgs")
    assert exact >= THESIS_TABLE[(quantity, "pnorm_bfgs")]
    assert exact >= bfgs
    # the BFGS reference lands near the thesis's figure (its tolerances make it approximate)
    assert bfgs == pytest.approx(THESIS_TABLE[(quantity, "pnorm_bfgs")], rel=5e-3)
    assert exact == pytest.approx(capacity_lp(a6, THESIS_TAU_MAX, direction), rel=1e-9)


def _pnorm_minimiser(A, p):
    """Independent reference: the p-norm-minimal torques for unit fx, by Nelder-Mead (no
    gradient) over the null space of A."""
    from scipy.optimize import minimize

    V = np.linalg.svd(A)[2][A.shape[0] :].T
    t0 = np.linalg.lstsq(A, [1.0, 0.0, 0.0], rcond=None)[0]

    def f(v):
        t = t0 + V @ v
        return 100.0 * np.sum(np.abs(t / 0.06) ** p) ** (1.0 / p)

    opts = {"xatol": 1e-13, "fatol": 1e-15, "maxiter": 40000, "maxfev": 40000}
    r = minimize(f, np.zeros(V.shape[1]), method="Nelder-Mead", options=opts)
    return t0 + V @ r.x


def _pnorm(t, p):
    return float(np.sum(np.abs(t) ** p) ** (1.0 / p))


def test_worked_example_section_5_5_3(matrices):
    """Unit fx: the tight p = 100 BFGS gives the thesis vector (5 decimals) and the p-norm
    minimiser found by Nelder-Mead; the exact min-max is below both."""
    a6 = matrices[1]
    exact = distribute(a6, [1.0, 0.0, 0.0], THESIS_TAU_MAX, method="minmax")
    tight = distribute(
        a6,
        [1.0, 0.0, 0.0],
        THESIS_TAU_MAX,
        method="pnorm_bfgs",
        p=100,
        perturbation=1e-6,
        gradient_tol=1e-8,
    )
    thesis_tight = [-0.05504, -0.04563, 0.05403, 0.00514, -0.05500, 0.05431]
    # the thesis prints 5 decimals (rounding 5e-6); the method lands within 3e-6 of the minimiser
    np.testing.assert_allclose(tight.tau, thesis_tight, atol=1e-5, rtol=0)
    np.testing.assert_allclose(tight.tau, _pnorm_minimiser(a6, 100), atol=3e-6, rtol=0)
    assert exact.max_ratio * THESIS_TAU_MAX < np.abs(tight.tau).max()
    assert exact.max_ratio == pytest.approx(
        1.0 / capacity_lp(a6, THESIS_TAU_MAX, (1.0, 0.0, 0.0)), rel=1e-9
    )


def test_thesis_bfgs_settings_stall_near_the_pnorm_minimum(matrices):
    """The thesis's loose settings (p = 50, perturbation 5e-4) stall within 1e-4 (relative) of
    the true 50-norm minimum and below the thesis's own vector's 50-norm; the largest torque
    is the thesis's 0.05528 N m to 1e-3 and within the p-norm bound of the exact min-max."""
    a6 = matrices[1]
    loose = distribute(a6, [1.0, 0.0, 0.0], THESIS_TAU_MAX, method="pnorm_bfgs")
    assert loose.status.value == "iteration_limit"  # a stall, not convergence
    best = _pnorm_minimiser(a6, 50)
    thesis_loose = np.array([-0.05528, -0.04490, 0.05213, 0.00771, -0.05517, 0.05397])
    f = _pnorm(loose.tau, 50)
    assert _pnorm(best, 50) * (1 - 1e-9) <= f <= _pnorm(best, 50) * (1 + 1e-4)
    assert f < _pnorm(thesis_loose, 50)
    # the entries: within what a stall leaves (measured 2.1e-4 N m), of the true minimiser
    np.testing.assert_allclose(loose.tau, best, atol=2.5e-4, rtol=0)
    assert np.abs(loose.tau).max() == pytest.approx(0.05528, rel=1e-3)
    s = distribute(a6, [1.0, 0.0, 0.0], THESIS_TAU_MAX).max_ratio * THESIS_TAU_MAX
    # ||t||_inf <= ||t||_p <= ||t*||_p <= 6^(1/p) ||t*||_inf for the p-norm minimiser t
    assert s <= np.abs(loose.tau).max() <= s * 6 ** (1 / 50) * (1 + 1e-4)


def test_thesis_moments_lie_between_the_two_exact_quantities(matrices):
    """Each thesis moment figure sits between the pure-moment capacity and the largest |mz|."""
    a3, a6 = matrices
    t = THESIS_TAU_MAX
    bounds = {
        "nonredundant": (min(moment_capacity(a3, t)), min(max_moment(a3, t))),
        "pinv": (method_capacity(a6, t, (0, 0, 1), "pinv"), pinv_max_moment(a6, t)),
        "pnorm_bfgs": (method_capacity(a6, t, (0, 0, 1), "pnorm_bfgs"), min(max_moment(a6, t))),
    }
    for method, (lo, hi) in bounds.items():
        assert lo < THESIS_TABLE[("mz", method)] < hi, method
    # the largest |mz| is the closed form sum_i |A[2, i]| tau_max for symmetric limits
    assert min(max_moment(a6, t)) == pytest.approx(t * np.abs(a6[2]).sum(), rel=1e-12)


def test_side_by_side_rows_cover_the_tables():
    """The demo's table has every thesis figure once per quantity and method."""
    rows = chapter5_rows()
    seen = {(r.quantity, r.method) for r in rows if r.thesis is not None}
    assert seen == set(THESIS_TABLE)
    for r in rows:
        if r.thesis is not None and r.quantity != "mz":
            assert abs(r.relative_difference) < 5e-3


def test_torques_vs_angle_figures(matrices):
    """Figs 5.3-5.7: each angle loads the method's capacity (LP / scaling factors); one joint at
    its limit for the square inverse and pinv, at least two for the exact min-max."""
    from rppm_opt.studies.chapter5 import torques_vs_angle

    a3, a6 = matrices
    angles = np.linspace(0.0, 2 * np.pi, 19)
    for method, a in (("nonredundant", a3), ("pinv", a6), ("minmax", a6)):
        caps, taus = torques_vs_angle(a, THESIS_TAU_MAX, method, angles)
        for c, t, th in zip(caps, taus, angles, strict=True):
            d = np.array([np.cos(th), np.sin(th), 0.0])
            np.testing.assert_allclose(a @ t, c * d, atol=1e-9)
            at_limit = np.sum(np.abs(np.abs(t) - THESIS_TAU_MAX) < 1e-7)
            if method == "minmax":
                assert c == pytest.approx(capacity_lp(a, THESIS_TAU_MAX, d), rel=1e-9)
                assert at_limit >= 2
            else:
                assert c == pytest.approx(method_capacity(a, THESIS_TAU_MAX, d, method), rel=1e-12)
                assert at_limit >= 1
