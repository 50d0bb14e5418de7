"""Thesis Tables 5.1/5.2 and the section 5.5.3 example at x=0.25, y=0.18, phi=-pi/12."""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.problems import (
    capacity,
    capacity_scaling,
    distribute,
    max_moment,
    moment_capacity,
)

TAU = 4.2
POSE = ro.Pose(0.25, 0.18, -np.pi / 12)
FX, FY, MZ = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)


@pytest.fixture(scope="module")
def A6():
    return ro.RPPM.thesis().wrench_matrix(POSE)


@pytest.fixture(scope="module")
def A3():
    return ro.RPPM(mechanism="8bar", actuated=("s1", "s2", "s3")).wrench_matrix(POSE)


def test_nonredundant_and_pinv_forces_match_table(A3, A6):
    """Scaling-factor capacities match the thesis's fx/fy within 0.3 % (3 shoulders; all six)."""
    assert capacity_scaling(A3, TAU, FX, "nonredundant") == pytest.approx(34.7, rel=3e-3)
    assert capacity_scaling(A3, TAU, FY, "nonredundant") == pytest.approx(36.8, rel=3e-3)
    assert capacity_scaling(A6, TAU, FX, "pinv") == pytest.approx(63.5, rel=3e-3)
    assert capacity_scaling(A6, TAU, FY, "pinv") == pytest.approx(75.0, rel=3e-3)
    # non-redundant: the scaling factors are the exact capacity
    assert capacity(A3, TAU, FX) == pytest.approx(capacity_scaling(A3, TAU, FX, "nonredundant"))


def test_minmax_capacity_at_or_above_bfgs_table(A6):
    """Exact min-max capacities are at or above the thesis's BFGS figures (76.1 N, 83.3 N)."""
    assert capacity(A6, TAU, FX) >= 76.1
    assert capacity(A6, TAU, FY) >= 83.3
    for d in (FX, FY):
        bfgs = distribute(A6, d, TAU, "pnorm_bfgs")
        assert 1.0 / distribute(A6, d, TAU).max_ratio >= 1.0 / bfgs.max_ratio


def test_worked_example_555(A6):
    """Unit fx: exact min-max torque below 0.05504; our BFGS lands near the thesis's vector."""
    exact = distribute(A6, FX, TAU, "minmax")
    assert TAU * exact.max_ratio < 0.05504
    bfgs = distribute(A6, FX, TAU, "pnorm_bfgs")
    thesis = np.array([-0.05528, -0.04490, 0.05213, 0.00771, -0.05517, 0.05397])
    np.testing.assert_allclose(bfgs.tau, thesis, atol=2e-3)
    assert np.max(np.abs(bfgs.tau)) == pytest.approx(0.05528, rel=3e-3)


def test_thesis_moments_lie_between_pure_and_largest(A3, A6):
    """The thesis's moment figures (5.54, 8.86 N m) lie between the pure-moment and largest |mz|."""
    for A, figure in ((A3, 5.54), (A6, 8.86)):
        pure, top = moment_capacity(A, TAU), max_moment(A, TAU)
        assert min(pure) < figure < max(top)
