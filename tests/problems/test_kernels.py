"""The compiled kernels and their plain-Python fallback give the same answers."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from rppm_opt.problems import kernels

SCRIPT = """
import json, numpy as np
from rppm_opt.problems import kernels
from rppm_opt.problems.reachability import solve_topp_ra
from rppm_opt.problems.topp import PathDynamics
N = 40
s = np.linspace(0, 1, N + 1)
m = np.column_stack([0.6 + 0.2 * np.sin(3 * s), 0.1 * s])
c = np.column_stack([0.3 * np.cos(2 * s), 0.05 + 0 * s])
A = np.tile(np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]]), (N + 1, 1, 1))
res = solve_topp_ra(PathDynamics(s, m, c, np.zeros((N + 1, 2)), A), 1.0)
print(json.dumps({"backend": kernels.backend(), "b": res.b.tolist(), "T": res.duration}))
"""


def _run(pure: bool) -> dict:
    env = dict(os.environ)
    env.pop(kernels.PURE_PYTHON_ENV, None)
    if pure:
        env[kernels.PURE_PYTHON_ENV] = "1"
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                         text=True, check=True, timeout=300)  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not kernels.COMPILED, reason="numba (the fast extra) is not installed")
def test_the_fallback_is_plain_python_with_the_same_answer():
    compiled, pure = _run(False), _run(True)
    assert compiled["backend"] == "numba" and pure["backend"] == "python"
    assert pure["T"] == pytest.approx(compiled["T"], rel=1e-13)
    assert pure["b"] == pytest.approx(compiled["b"], rel=1e-12, abs=1e-15)


@pytest.mark.skipif(not kernels.COMPILED, reason="numba (the fast extra) is not installed")
def test_compiled_facets_equal_the_numpy_facets():
    """zonotope_batch(..., compiled=True) on random, scaled, rank-deficient and non-finite
    matrices: the same normals, masks and degenerate poses; offsets to rounding."""
    import numpy as np

    from rppm_opt.problems.capability import zonotope_batch

    rng = np.random.default_rng(7)
    A = rng.normal(size=(300, 3, 6)) * np.exp(rng.uniform(-20, 20, size=(300, 1, 1)))
    A[10, :, 1] = 2.5 * A[10, :, 0]  # a parallel pair
    A[11, 2, :] = 0.0  # rank 2
    A[12, 0, 3] = np.nan
    A[13, :, 4] = 0.0  # a zero column
    for limits in (4.2, ([0.0] * 6, [4.2] * 6), ([-1, -2, 0, -4.2, -3, -1], [2, 1, 1, 4.2, 0, 3])):
        ref = zonotope_batch(A, limits)
        out = zonotope_batch(A, limits, compiled=True)
        np.testing.assert_array_equal(out.ok, ref.ok)
        np.testing.assert_array_equal(out.valid, ref.valid)
        np.testing.assert_array_equal(out.normals, ref.normals)
        scale = np.abs(ref.offsets).max(axis=1, keepdims=True) + 1e-300
        assert np.max(np.abs(out.offsets - ref.offsets) / scale) < 1e-13
    assert not ref.ok[11] and not ref.ok[12] and ref.ok[13]


@pytest.mark.skipif(not kernels.COMPILED, reason="numba (the fast extra) is not installed")
@pytest.mark.parametrize(
    "limits",
    [
        4.2,
        ([0.0] * 6, [4.2] * 6),  # push only
        ([-4.2] * 5 + [0.0], [4.2] * 5 + [0.0]),  # a locked joint
        ([-4.2, 0.0, -1.0, -2.0, 0.0, -4.2], [0.0, 4.2, 1.0, 0.0, 3.0, 4.2]),  # mixed sides
    ],
)
def test_compiled_facets_capacity_against_an_lp(limits):
    """Capacities from the compiled facets (batch_capacity) equal HiGHS's LP on random
    matrices at scales 1e-6 to 1e6, a rank-deficient one and one with a zero column."""
    import numpy as np

    from rppm_opt.problems.capability import batch_capacity, zonotope_batch
    from tests.problems.lp_oracle import bounds_of, lp_capacity

    rng = np.random.default_rng(11)
    A = rng.normal(size=(12, 3, 6)) * np.exp(rng.uniform(-14, 14, size=(12, 1, 1)))
    A[3, :, 2] = 0.0  # a zero column
    A[4, 2, :] = 0.0  # rank 2: no facets, degenerate
    lo, hi = bounds_of(limits, 6)
    dirs = rng.normal(size=(5, 3))
    Z = zonotope_batch(A, limits, compiled=True)
    assert not Z.ok[4] and Z.ok[np.arange(12) != 4].all()
    cap = batch_capacity(Z, dirs)
    for p in np.flatnonzero(Z.ok):
        size = np.sum(np.abs(A[p]) * np.maximum(np.abs(lo), np.abs(hi)))
        for k, d in enumerate(dirs):
            try:
                ref = lp_capacity(A[p], lo, hi, d)
            except AssertionError:  # the ray misses a set that excludes zero torque
                continue
            assert cap[p, k] == pytest.approx(ref, rel=1e-9, abs=1e-9 * size)
