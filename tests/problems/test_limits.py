"""Torque limits: normal forms, validation and the box gauge."""

from __future__ import annotations

import numpy as np
import pytest

from rppm_opt.errors import TorqueLimitError
from rppm_opt.problems.limits import TorqueLimits, torque_limits


def test_scalar_vector_and_pair_forms_agree():
    """A scalar, an equal per-joint vector and an explicit (lower, upper) pair give one box."""
    a = torque_limits(4.2, 3)
    b = torque_limits([4.2, 4.2, 4.2], 3)
    c = torque_limits((-4.2, 4.2), 3)
    d = torque_limits(np.array([[-4.2] * 3, [4.2] * 3]), 3)
    for lim in (b, c, d):
        np.testing.assert_array_equal(lim.lo, a.lo)
        np.testing.assert_array_equal(lim.hi, a.hi)
    assert a.symmetric and a.contains_zero


def test_pair_of_vectors_and_two_joint_vector():
    """A pair of vectors is (lower, upper); two numbers for two joints are per-joint magnitudes."""
    lim = torque_limits(([-1.0, -2.0, -3.0], [4.0, 5.0, 6.0]), 3)
    np.testing.assert_array_equal(lim.lo, [-1.0, -2.0, -3.0])
    np.testing.assert_array_equal(lim.hi, [4.0, 5.0, 6.0])
    two = torque_limits([1.0, 2.0], 2)
    np.testing.assert_array_equal(two.lo, [-1.0, -2.0])


def test_ratio_is_gauge_of_the_box():
    """ratio(tau) is the smallest s with s*lo <= tau <= s*hi, found independently by bisection."""
    lim = TorqueLimits([-1.0, -4.0, 0.0], [2.0, 1.0, 3.0])
    tau = np.array([-0.5, 0.75, 1.5])
    lo_s, hi_s = 0.0, 10.0
    for _ in range(200):
        mid = 0.5 * (lo_s + hi_s)
        inside = np.all(mid * lim.lo <= tau) and np.all(tau <= mid * lim.hi)
        lo_s, hi_s = (lo_s, mid) if inside else (mid, hi_s)
    assert lim.ratio(tau) == pytest.approx(hi_s, rel=1e-12)
    assert lim.ratio(tau) == pytest.approx(0.75)


@pytest.mark.parametrize(
    ("limits", "n", "fragment"),
    [
        (-1.0, 3, "negative"),
        ([1.0, -2.0, 1.0], 3, "joint 1"),
        (float("nan"), 3, "NaN"),
        ([1.0, 2.0], 3, "3 values"),
        ((2.0, 1.0), 3, "inverted"),
        (([-1, -1, np.inf], [1, 1, 1]), 3, "not finite"),
        (np.ones((3, 3)), 3, "(2, 3)"),
    ],
)
def test_bad_limits_raise_with_a_clear_message(limits, n, fragment):
    """Negative, NaN, misshapen, inverted, infinite limits raise TorqueLimitError with the fault."""
    with pytest.raises(TorqueLimitError, match=fragment.replace("(", r"\(").replace(")", r"\)")):
        torque_limits(limits, n)
