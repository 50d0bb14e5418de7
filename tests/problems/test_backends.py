"""Solver back-ends agree with each other and with the closed form; OSQP needs its settings."""

from __future__ import annotations

import numpy as np
import pytest

from rppm_opt.problems import available_backends, distribute, torque_limits, wrench_zonotope
from rppm_opt.problems.backends import qpsolvers_
from rppm_opt.problems.distribution import minmax_problem
from tests.problems.cases import random_case

LP_BACKENDS = ("zonotope", *available_backends())
QP_BACKENDS = tuple(b for b in available_backends() if b != "scipy")


@pytest.mark.parametrize("seed", range(10))
def test_all_backends_agree(seed):
    """min-max and qp torques of every back-end agree within 1e-6 (relative to the limits)."""
    A, limits, rng = random_case(seed, m=3 if seed % 3 else 2)
    lim = torque_limits(limits, A.shape[1])
    w = 0.4 * rng.normal(size=A.shape[0])
    scale = float(np.max(lim.magnitude))
    for method, backends in (("minmax", LP_BACKENDS), ("qp", QP_BACKENDS)):
        results = [distribute(A, w, limits, method, backend=b) for b in backends]
        ref = results[0]
        for b, r in zip(backends, results, strict=True):
            assert r.status is ref.status, b
            assert r.max_ratio == pytest.approx(ref.max_ratio, rel=1e-6, abs=1e-9), b
            if method == "qp":  # unique solution: the torques themselves agree
                np.testing.assert_allclose(r.tau, ref.tau, atol=1e-6 * scale, err_msg=b)


def test_osqp_defaults_wrong_toolkit_settings_right():
    """OSQP at its default tolerances misses the min-max optimum; the toolkit's settings hit it."""
    A = np.random.default_rng(0).normal(size=(3, 6))
    w = np.random.default_rng(0).normal(size=3)
    lim = torque_limits(1.0, 6)
    exact = wrench_zonotope(A, lim).gauge(w)[0]
    problem = minmax_problem(A, w, lim)
    default = qpsolvers_.solve("osqp", problem, settings={})
    tuned = qpsolvers_.solve("osqp", problem)
    # at its defaults OSQP either stops off the optimum or reports an answer that fails the
    # back-end layer's constraint check (then it is no answer)
    assert default.x is None or abs(lim.ratio(default.x[:6]) - exact) > 1e-5 * exact
    assert lim.ratio(tuned.x[:6]) == pytest.approx(exact, rel=1e-9)
