"""The sweeps' per-pose kernels against the single-pose functions, LAPACK, LPs and the
numpy path, and compiled against the Python they are written in."""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import RankDeficientError
from rppm_opt.problems import batch, capability
from rppm_opt.problems.batch import PoseStatus, batch_capability
from rppm_opt.problems.capability import (
    capacity,
    max_moment,
    moment_capacity,
    worst_force,
    wrench_zonotope,
)
from rppm_opt.problems.kernels import python_of
from tests.problems.lp_oracle import bounds_of, lp_capacity, lp_max_moment

xr = pytest.importorskip("xarray")
sweeps = pytest.importorskip("rppm_opt.studies.sweeps")

DIRS = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.3, -0.8, 0.05]])
FIELDS = ("capacity", "worst_force", "moment_ccw", "moment_cw", "max_moment_ccw", "max_moment_cw")


def _stack(n_cols: int, count: int, seed: int) -> np.ndarray:
    """Random wrench matrices with the degenerate cases the kernel must flag."""
    A = np.random.default_rng(seed).normal(size=(count, 3, n_cols))
    A[1] = np.outer([1.0, 2.0, 3.0], np.linspace(1.0, -1.0, n_cols))  # rank 1
    A[2, :, 1:] = A[2, :, :1] * np.arange(2.0, n_cols + 1.0)  # all columns parallel
    A[3, 0, 0] = np.nan
    A[4, 2, :] = 0.0  # no moment row: rank 2
    A[5, :, 0] = 0.0  # a zero column: still full rank with 4 or more
    A[6] *= 1e-200  # tiny and huge scales: the power-of-two scaling keeps them exact
    A[7] *= 1e200
    return A


def _limits(n_cols: int):
    lo = -np.array([1.0, 2.0, 0.5, 3.0, 1.0, 2.0])[:n_cols]
    return lo, np.full(n_cols, 1.5)


@pytest.mark.parametrize("n_cols", [3, 4, 6])
def test_kernel_equals_single_pose_functions(n_cols):
    """Every kernel value equals the single-pose function (its own closed form on a batch
    of one) to 1e-12; degenerate exactly where wrench_zonotope raises or A is not finite."""
    A = _stack(n_cols, 40, seed=n_cols)
    lim = _limits(n_cols)
    bc = batch_capability(A, lim, DIRS, compiled=True)
    for i in range(len(A)):
        if not np.all(np.isfinite(A[i])):
            assert bc.degenerate[i]
            continue
        try:
            wrench_zonotope(A[i], lim)
        except RankDeficientError:
            assert bc.degenerate[i]
            assert all(np.isnan(getattr(bc, f)[i]).all() for f in FIELDS)
            continue
        assert not bc.degenerate[i]
        for k, d in enumerate(DIRS):
            assert bc.capacity[i, k] == pytest.approx(capacity(A[i], lim, d), rel=1e-12)
        ccw, cw = moment_capacity(A[i], lim)
        assert (bc.moment_ccw[i], bc.moment_cw[i]) == pytest.approx((ccw, cw), rel=1e-12)
        top, bottom = max_moment(A[i], lim)
        assert (bc.max_moment_ccw[i], bc.max_moment_cw[i]) == pytest.approx((top, bottom), 1e-12)
        assert bc.worst_force[i] == pytest.approx(worst_force(A[i], lim), rel=1e-12)
    assert bc.degenerate[[1, 2, 3, 4]].all()


def test_kernel_equals_lp():
    """Kernel capacities and moments equal an LP formulated in the test (1e-9)."""
    A = np.random.default_rng(5).normal(size=(3, 3, 5))
    lim = _limits(5)
    lo, hi = bounds_of(lim, 5)
    bc = batch_capability(A, lim, DIRS, compiled=True)
    for i in range(len(A)):
        for k, d in enumerate(DIRS):
            assert bc.capacity[i, k] == pytest.approx(lp_capacity(A[i], lo, hi, d), rel=1e-9)
        assert bc.moment_cw[i] == pytest.approx(lp_capacity(A[i], lo, hi, (0, 0, -1)), rel=1e-9)
        assert bc.max_moment_ccw[i] == pytest.approx(lp_max_moment(A[i], lo, hi, 1), rel=1e-9)


def test_kernel_and_numpy_paths_flag_the_same_poses():
    """Both paths of batch_capability flag the same poses and agree to 1e-12."""
    A = _stack(6, 200, seed=7)
    old = batch_capability(A, 4.2, DIRS, compiled=False)
    new = batch_capability(A, 4.2, DIRS, compiled=True)
    assert np.array_equal(old.degenerate, new.degenerate)
    for f in FIELDS:
        np.testing.assert_allclose(getattr(new, f), getattr(old, f), rtol=1e-12)


def test_singular_extremes_equal_lapack():
    """The one-sided Jacobi singular values equal LAPACK's (numpy's SVD) to a few ulps of
    the largest, for well and badly conditioned and rank-deficient rows."""
    rng = np.random.default_rng(3)
    for n in (3, 4, 6, 9):
        for scale in (1.0, 1e-5, 1e-10, 0.0):
            g = rng.uniform(-0.9, 0.9, size=(3, n))
            g[2] = g[0] * 0.3 + g[1] * 0.7 + scale * g[2]  # near-dependent third row
            sv = np.linalg.svd(g, compute_uv=False)
            smax, smin = batch.singular_extremes(g.copy())
            assert smax == pytest.approx(sv[0], rel=1e-14)
            assert abs(smin - sv[-1]) <= 1e-14 * sv[0]


def test_compiled_kernels_equal_their_python():
    """Every kernel gives bit-for-bit the answers of the Python it is written in
    (python_of: the function itself when numba is absent)."""
    A = _stack(6, 60, seed=9)
    cols = np.ascontiguousarray(np.swapaxes(A, 1, 2))
    lo, hi = _limits(6)
    lo[1] = hi[1] = 0.0  # a locked joint
    dirs = np.vstack([DIRS, [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]])
    run = np.ones(len(A), bool)
    run[10] = False
    outs = []
    for fn in (batch.capability_kernel, python_of(batch.capability_kernel)):
        cap, sc, dg = np.full((len(A), 4), np.nan), np.full((len(A), 5), np.nan), np.zeros(60, bool)
        fn(cols, lo, hi, dirs, 0.0, run, cap, sc, dg)
        outs.append((cap, sc, dg))
    for a, b in zip(*outs, strict=True):
        np.testing.assert_array_equal(a, b)
    ics = []
    for fn in (batch._inverse_condition_kernel, python_of(batch._inverse_condition_kernel)):
        out = np.full(len(A), np.nan)
        fn(cols, 0.1155, run, out)
        ics.append(out)
    np.testing.assert_array_equal(*ics)
    g = np.random.default_rng(1).uniform(-0.9, 0.9, size=(3, 6))
    assert batch.singular_extremes(g.copy()) == python_of(batch.singular_extremes)(g.copy())
    robot = ro.RPPM.thesis()
    poses = np.random.default_rng(2).uniform([-0.1, -0.2, -3.0], [0.6, 0.5, 3.0], (200, 3)).T
    g = robot.geometry
    args = (np.ascontiguousarray(poses), np.ascontiguousarray(g.wrist_offsets), g.bases, 0.02)
    clear = [np.ones(200, bool), np.ones(200, bool)]
    sweeps._collision_free_kernel(*args, clear[0])
    python_of(sweeps._collision_free_kernel)(*args, clear[1])
    np.testing.assert_array_equal(*clear)
    assert clear[0].any() and not clear[0].all()


# ---------------------------------------------------------------------- the sweep
GRID = {"x": "0.0:0.5:11", "y": "-0.1:0.45:12", "phi": [-0.6, 0.0, 0.4]}
LAYOUTS = ["8bar-3dor", "8bar-a", "8bar-b", "8bar-1dor-se", "6bar"]


@pytest.fixture(scope="module")
def both_paths():
    kernels = sweeps.sweep(LAYOUTS, progress=False, compiled=True, **GRID)
    return kernels, sweeps.sweep(LAYOUTS, progress=False, compiled=False, **GRID)


def test_sweep_kernels_equal_numpy_path(both_paths):
    """The kernel sweep and the numpy path (the robot's functions mapped one by one and
    the vectorised reductions) give the same statuses and flags, and values to 1e-12.

    The inverse condition number is a ratio of singular values, each known to a few ulps
    of the largest (Jacobi or LAPACK): near a singular pose the two agree to 1e-15 in
    absolute terms, not relative ones."""
    new, old = both_paths
    for name in new.data_vars:
        a, b = new[name].values, old[name].values
        if a.dtype.kind == "f":
            atol = 1e-15 if name == "inverse_condition" else 0.0
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=atol, err_msg=name)
        else:
            np.testing.assert_array_equal(a, b, err_msg=name)
    status = new.status.values
    assert (status == PoseStatus.OK).any() and (status == PoseStatus.UNREACHABLE).any()


def test_sweep_kernels_equal_single_pose_model(both_paths):
    """At sampled grid points the kernel sweep equals the robot's single-pose wrench
    matrix fed to the single-pose capability functions, and RPPM.conditioning."""
    new, _ = both_paths
    rng = np.random.default_rng(4)
    for label in LAYOUTS:
        ds = new.sel(layout=label)
        robot = ro.RPPM.preset(label)
        ok = np.argwhere(ds.status.values == PoseStatus.OK)
        for flat in rng.choice(len(ok), 6, replace=False):
            idx = dict(zip(("phi", "y", "x"), ok[flat], strict=True))
            p = ds.isel(idx)
            pose = ro.Pose(float(p.x), float(p.y), float(p.phi))
            A = robot.wrench_matrix(pose)
            for name, d in zip(p.direction.values, p.direction_wrench.values, strict=True):
                got = float(p.capacity.sel(direction=name))
                assert got == pytest.approx(capacity(A, 4.2, d), rel=1e-12)
            assert float(p.worst_force) == pytest.approx(worst_force(A, 4.2), rel=1e-12)
            assert (float(p.moment_ccw), float(p.moment_cw)) == pytest.approx(
                moment_capacity(A, 4.2), rel=1e-12
            )
            assert (float(p.max_moment_ccw), float(p.max_moment_cw)) == pytest.approx(
                max_moment(A, 4.2), rel=1e-12
            )
            cond = robot.conditioning(pose)
            ic = pytest.approx(cond.inverse_condition, rel=1e-12, abs=1e-15)
            assert float(p.inverse_condition) == ic
            assert float(p.branch_sine) == cond.branch_sine


def test_sweep_kinematics_equal_the_robots_functions():
    """The one mapped function of the kernel path (wrench matrix, arms, cos t2, joint
    angles with shared subexpressions) gives bit-for-bit the robot's own functions."""
    for label in LAYOUTS:
        case = sweeps.SweepCase.preset(label)
        robot = case.robot()
        ev = sweeps._evaluator(sweeps._robot_key(case))
        poses = np.random.default_rng(6).uniform([0.1, 0.05, -0.5], [0.4, 0.3, 0.5], (1100, 3))
        cols, arms, cos2, q = ev.kinematics(poses.T.copy())
        reach = ev.reach(poses.T.copy())
        for i in (0, 1, 1023, 1024, 1099):  # across the mapped block's boundary
            a, rel, c2 = robot.functions.wrench_matrix(poses[i])
            np.testing.assert_array_equal(cols[i].T, a)
            np.testing.assert_array_equal(arms[i], rel)
            np.testing.assert_array_equal(cos2[i], c2)
            np.testing.assert_array_equal(reach[i], c2)
            np.testing.assert_array_equal(q[i], robot.functions.ik(poses[i])[0])


def test_sweep_in_python_equals_compiled(monkeypatch):
    """The kernel path run as plain Python (every kernel replaced by python_of) gives the
    compiled sweep bit for bit."""
    poses = [[0.25, 0.18, -np.pi / 12], [2.0, 2.0, 0.0], [0.3, 0.1, 0.3], [0.05, 0.03, 0.0]]
    fast = sweeps.sweep(LAYOUTS, poses=poses, progress=False, compiled=True)
    for name in ("capability_kernel", "_inverse_condition_kernel", "singular_extremes",
                 "pose_facets"):  # fmt: skip
        monkeypatch.setattr(batch, name, python_of(getattr(batch, name)))
    for name in ("_pow2_scaled", "singular_extremes"):  # what pose_facets calls
        monkeypatch.setattr(capability, name, python_of(getattr(capability, name)))
    monkeypatch.setattr(sweeps, "_collision_free_kernel", python_of(sweeps._collision_free_kernel))
    slow = sweeps.sweep(LAYOUTS, poses=poses, progress=False, compiled=True)
    xr.testing.assert_identical(fast, slow)
    assert (fast.status.values == PoseStatus.OK).any()
