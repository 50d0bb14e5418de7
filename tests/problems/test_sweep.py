"""Batched wrench zonotopes against LPs formulated in the tests, and the chunk runner."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from rppm_opt.errors import RankDeficientError
from rppm_opt.problems.batch import batch_capability, batch_inverse_condition, map_chunks
from rppm_opt.problems.capability import (
    batch_capacity,
    wrench_zonotope,
    zonotope_batch,
)
from tests.problems.lp_oracle import bounds_of, lp_capacity, lp_max_moment, lp_worst_force

DIRS = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.3, -0.8, 0.05]])


def _stack(n_cols: int, count: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(count, 3, n_cols))


@pytest.mark.integration
@pytest.mark.parametrize("compiled", [True, False], ids=["kernel", "numpy"])
@pytest.mark.parametrize("n_cols", [3, 4, 6])
@pytest.mark.parametrize(
    "limits", [4.2, (np.array([-1.0, -2.0, -0.5, -3.0, -1.0, -2.0]), 1.5)], ids=["sym", "asym"]
)
def test_batch_equals_lp(n_cols, limits, compiled):
    """Every batched value, from the per-pose kernel or the numpy path, equals an LP
    formulated in the test (capacities, pure and largest moments to 1e-9, the worst-case
    force to 1e-7 against a refined LP minimum over the load angle)."""
    if isinstance(limits, tuple):
        limits = (limits[0][:n_cols], limits[1])
    A = _stack(n_cols, 3, seed=n_cols)
    lo, hi = bounds_of(limits, n_cols)
    bc = batch_capability(A, limits, DIRS, compiled=compiled)
    assert not bc.degenerate.any()
    for i in range(len(A)):
        for k, d in enumerate(DIRS):
            assert bc.capacity[i, k] == pytest.approx(lp_capacity(A[i], lo, hi, d), rel=1e-9)
        assert bc.moment_ccw[i] == pytest.approx(lp_capacity(A[i], lo, hi, (0, 0, 1)), rel=1e-9)
        assert bc.moment_cw[i] == pytest.approx(lp_capacity(A[i], lo, hi, (0, 0, -1)), rel=1e-9)
        assert bc.max_moment_ccw[i] == pytest.approx(lp_max_moment(A[i], lo, hi, 1), rel=1e-9)
        assert bc.max_moment_cw[i] == pytest.approx(lp_max_moment(A[i], lo, hi, -1), rel=1e-9)
        assert bc.worst_force[i] == pytest.approx(lp_worst_force(A[i], lo, hi), rel=1e-7)


@pytest.mark.integration
def test_degenerate_matrices_marked_not_raised():
    """Flat or non-finite matrices are flagged (where wrench_zonotope raises), others kept."""
    A = _stack(4, 6, seed=3)
    A[1] = np.outer([1.0, 2.0, 3.0], [1.0, -1.0, 0.5, 2.0])  # rank 1
    A[2, :, 1:] = A[2, :, :1] * np.array([2.0, -1.0, 3.0])  # all columns parallel
    A[3, 0, 0] = np.nan
    A[4, 2, :] = 0.0  # no moment row: rank 2
    Z = zonotope_batch(A, 4.2)
    assert Z.ok.tolist() == [True, False, False, False, False, True]
    for i in (1, 2, 4):
        with pytest.raises(RankDeficientError):
            wrench_zonotope(A[i], 4.2)
    cap = batch_capacity(Z, DIRS)
    assert np.isnan(cap[~Z.ok]).all() and np.isfinite(cap[Z.ok]).all()
    lo, hi = bounds_of(4.2, 4)
    for i in (0, 5):
        for k, d in enumerate(DIRS):
            assert cap[i, k] == pytest.approx(lp_capacity(A[i], lo, hi, d), rel=1e-9)


@pytest.mark.parametrize("compiled", [True, False], ids=["kernel", "numpy"])
def test_inverse_condition_is_reciprocal_condition_number(compiled):
    """batch_inverse_condition (kernel or numpy's SVD) equals 1 / numpy's 2-norm condition
    number of the scaled A."""
    A = _stack(6, 10, seed=11)
    scale = 0.1155
    ic = batch_inverse_condition(A, scale, compiled=compiled)
    for i in range(len(A)):
        B = A[i].copy()
        B[2] /= scale
        np.testing.assert_allclose(ic[i], 1.0 / np.linalg.cond(B @ B.T) ** 0.5, rtol=1e-9)


def test_map_chunks_executor_matches_local_order():
    """Results come back in chunk order with an executor, as the local loop gives them."""
    chunks = [np.arange(k, k + 5) for k in range(0, 50, 5)]
    local = map_chunks(np.sum, chunks, progress=False)
    with ThreadPoolExecutor(2) as pool:
        spread = map_chunks(np.sum, chunks, executor=pool, progress=False)
    assert local == spread == [int(c.sum()) for c in chunks]
