"""Pose sweeps of the RPPM against LPs on the robot's wrench matrices and the model."""

from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr

import rppm_opt as ro
from rppm_opt.cli.sweep import sweep_command
from rppm_opt.errors import SingularPoseError, UnreachablePoseError
from rppm_opt.models import JointLimits
from rppm_opt.problems.batch import PoseStatus
from rppm_opt.studies import SweepCase, load_sweep, save_sweep, sweep, workspace
from tests.problems.lp_oracle import bounds_of, lp_capacity, lp_max_moment, lp_worst_force

GRID = {"x": "0.05:0.45:21", "y": "0.0:0.40:21", "phi": [-np.pi / 12, 0.3]}


@pytest.fixture(scope="module")
def grid_sweep() -> xr.Dataset:
    return sweep(["8bar-3dor", "8bar-a", "8bar-1dor-se"], progress=False, **GRID)


def _pose(ds: xr.Dataset, idx: dict) -> ro.Pose:
    p = ds.isel(idx)
    return ro.Pose(float(p.x), float(p.y), float(p.phi))


@pytest.mark.integration
def test_values_equal_lp_at_sampled_poses(grid_sweep):
    """At sampled ok grid points every value equals an LP formulated in the test on the
    robot's own wrench matrix (capacities and moments 1e-9, worst force 1e-7), and the
    conditioning equals the single-pose model's."""
    rng = np.random.default_rng(0)
    for label in grid_sweep.layout.values:
        ds = grid_sweep.sel(layout=label)
        robot = ro.RPPM.preset(str(label))
        ok = np.argwhere(ds.status.values == PoseStatus.OK)
        assert len(ok) > 100
        for flat in rng.choice(len(ok), 4, replace=False):
            i, j, k = ok[flat]
            idx = {"phi": i, "y": j, "x": k}
            pose = _pose(ds, idx)
            A = robot.wrench_matrix(pose)
            lo, hi = bounds_of(4.2, A.shape[1])
            p = ds.isel(idx)
            for name, d in zip(p.direction.values, p.direction_wrench.values, strict=True):
                assert float(p.capacity.sel(direction=name)) == pytest.approx(
                    lp_capacity(A, lo, hi, d), rel=1e-9
                )
            assert float(p.worst_force) == pytest.approx(lp_worst_force(A, lo, hi, 24), rel=1e-7)
            assert float(p.moment_ccw) == pytest.approx(lp_capacity(A, lo, hi, (0, 0, 1)), 1e-9)
            assert float(p.moment_cw) == pytest.approx(lp_capacity(A, lo, hi, (0, 0, -1)), 1e-9)
            assert float(p.max_moment_ccw) == pytest.approx(lp_max_moment(A, lo, hi, 1), 1e-9)
            assert float(p.max_moment_cw) == pytest.approx(lp_max_moment(A, lo, hi, -1), 1e-9)
            cond = robot.conditioning(pose)
            np.testing.assert_allclose(p.inverse_condition, cond.inverse_condition, rtol=1e-10)
            np.testing.assert_allclose(p.branch_sine, cond.branch_sine, rtol=1e-12)


def test_thesis_pose_values():
    """The swept thesis pose gives the Table 5.1 non-redundant capacities (34.7 N, 36.8 N)."""
    ds = sweep("8bar-a", poses=[[0.25, 0.18, -np.pi / 12]], progress=False)
    cap = ds.capacity.isel(layout=0, pose=0)
    np.testing.assert_allclose(cap.sel(direction="fx"), 34.7, rtol=2e-3)
    np.testing.assert_allclose(cap.sel(direction="fy"), 36.8, rtol=2e-3)
    assert bool(ds.within_joint_limits.isel(layout=0, pose=0))


def _stretched_pose(robot: ro.RPPM, factor: float) -> list[float]:
    """A pose whose branch-1 wrist is ``factor`` times the full reach from its base."""
    g, phi = robot.geometry, 0.0
    l1, l2 = g.links[0]
    w = g.bases[0] + factor * (l1 + l2) * np.array([np.cos(0.6), np.sin(0.6)])
    c, s = np.cos(phi), np.sin(phi)
    o = np.array([[c, -s], [s, c]]) @ g.wrist_offsets[0]
    return [*(w - o), phi]


def test_unreachable_and_singular_marked():
    """Bad poses get status codes matching the errors RPPM.wrench_matrix raises; no crash."""
    robot = ro.RPPM.thesis()
    poses = [
        [0.25, 0.18, -np.pi / 12],
        [2.0, 2.0, 0.0],
        _stretched_pose(robot, 1.0 - 1e-14),
        _stretched_pose(robot, 1.01),
    ]
    ds = sweep(robot, poses=poses, progress=False).isel(layout=0)
    assert ds.status.values.tolist() == [
        PoseStatus.OK,
        PoseStatus.UNREACHABLE,
        PoseStatus.SINGULAR,
        PoseStatus.UNREACHABLE,
    ]
    expected = [None, UnreachablePoseError, SingularPoseError, UnreachablePoseError]
    for pose, err in zip(poses, expected, strict=True):
        if err is None:
            robot.wrench_matrix(pose)
        else:
            with pytest.raises(err):
                robot.wrench_matrix(pose)
    bad = ds.status.values != PoseStatus.OK
    for var in ("worst_force", "moment_ccw", "max_moment_cw"):
        assert np.array_equal(np.isnan(ds[var].values), bad)
    assert np.array_equal(np.isnan(ds.capacity.values).all(axis=0), bad)
    assert not ds.within_joint_limits.values[1]


def test_status_nan_only_where_explained(grid_sweep):
    """Across a whole grid, capability is NaN exactly where status is not ok."""
    bad = grid_sweep.status.values != PoseStatus.OK
    assert bad.any() and (~bad).any()
    assert np.array_equal(np.isnan(grid_sweep.worst_force.values), bad)
    assert np.array_equal(np.isnan(grid_sweep.capacity.values).any(axis=1), bad)


def _blocked(q: float, centre: float, width: float) -> bool:
    return abs((q - centre + np.pi) % (2 * np.pi) - np.pi) < width / 2


def test_joint_limits_match_per_pose_ik(grid_sweep):
    """within_joint_limits equals a per-pose check of RPPM.ik against the intervals."""
    jl = JointLimits.thesis()
    widths = {q: iv.width for q, iv in jl.blocked}
    np.testing.assert_allclose(2 * np.pi - widths["s1"], np.deg2rad(324.5), atol=0.01)
    np.testing.assert_allclose(2 * np.pi - widths["w2"], np.deg2rad(245.0))
    robot = ro.RPPM.thesis()
    ds = grid_sweep.sel(layout="8bar-3dor")
    rng = np.random.default_rng(1)
    reach = np.argwhere(ds.status.values != PoseStatus.UNREACHABLE)
    flags = []
    for flat in rng.choice(len(reach), 80, replace=False):
        idx = dict(zip(("phi", "y", "x"), reach[flat], strict=True))
        q = robot.ik(_pose(ds, idx))
        inside = not any(_blocked(q[n], jl.interval(n).centre, jl.interval(n).width) for n in q)
        assert bool(ds.within_joint_limits.isel(idx)) == inside
        flags.append(inside)
    assert any(flags) and not all(flags)


def test_platform_base_collision():
    """A pose with base 1 under the platform collides; the thesis pose does not."""
    ds = sweep("8bar-3dor", poses=[[0.25, 0.18, -np.pi / 12], [0.05, 0.03, 0.0]], progress=False)
    assert ds.collision_free.isel(layout=0).values.tolist() == [True, False]
    loose = sweep("8bar-3dor", poses=[[0.05, 0.03, 0.0]], base_clearance=None, progress=False)
    assert bool(loose.collision_free.isel(layout=0, pose=0))


def test_netcdf_round_trip(grid_sweep, tmp_path):
    """A sweep dataset written to netCDF reads back identical, attributes included."""
    path = save_sweep(grid_sweep, tmp_path / "sweep.nc")
    back = load_sweep(path)
    xr.testing.assert_identical(back, grid_sweep)
    assert json.loads(back.attrs["cases"])[1]["actuated"] == ["s1", "s2", "s3"]
    assert JointLimits.from_dict(json.loads(back.attrs["joint_limits"])) == JointLimits.thesis()
    assert back.status.attrs["flag_meanings"].split()[2] == "singular"


def test_distributed_equals_local():
    """The same sweep on a 2-worker dask LocalCluster equals the in-process run."""
    distributed = pytest.importorskip("distributed")
    kwargs = dict(x="0.1:0.4:12", y="0.05:0.35:10", phi=[-0.2, 0.2], chunk_size=60)
    cases = ["8bar-3dor", SweepCase.preset("8bar-b", tau_max=3.0, label="elbows 3 N m")]
    local = sweep(cases, progress=False, **kwargs)
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        spread = sweep(cases, executor=client, progress=False, **kwargs)
        assert len(client.scheduler_info()["workers"]) == 2
    xr.testing.assert_identical(spread, local)


def _three_disc_area(phi: float, n: int, seed: int) -> tuple[float, float]:
    """Monte-Carlo area (and its standard error) of centres whose three wrists reach."""
    g = ro.Geometry.thesis()
    rng = np.random.default_rng(seed)
    lo, hi = g.bases.min(0) - 0.4, g.bases.max(0) + 0.4
    pts = rng.uniform(lo, hi, size=(n, 2))
    c, s = np.cos(phi), np.sin(phi)
    inside = np.ones(n, dtype=bool)
    for j in range(3):
        w = pts + np.array([[c, -s], [s, c]]) @ g.wrist_offsets[j]
        inside &= np.linalg.norm(w - g.bases[j], axis=1) <= 0.4
    box = float(np.prod(hi - lo))
    p = inside.mean()
    return p * box, box * np.sqrt(p * (1 - p) / n)


def test_workspace_area_matches_monte_carlo():
    """Workspace area without limits equals a Monte-Carlo three-disc estimate at each phi."""
    phis = [-0.6, 0.0, 0.5]
    ws = workspace("8bar-a", phi=phis, resolution=0.004, progress=False)
    for k, phi in enumerate(phis):
        mc, se = _three_disc_area(phi, 400_000, seed=k)
        grid = float(ws.area.isel(phi=k))
        assert abs(grid - mc) < 4 * se + 0.01 * mc
    assert np.all(ws.area_limited.values < ws.area.values)
    assert np.all(ws.area_limited.values > 0)


def test_workspace_with_limits_matches_monte_carlo():
    """Workspace area with joint limits equals a Monte-Carlo estimate through RPPM.ik."""
    robot = ro.RPPM.preset("8bar-a")
    jl = JointLimits.thesis()
    ws = workspace(robot, phi=[0.2], resolution=0.004, base_clearance=None, progress=False)
    rng = np.random.default_rng(5)
    lo = np.array([float(ws.x.min()), float(ws.y.min())])
    hi = np.array([float(ws.x.max()), float(ws.y.max())])
    n, hits = 6000, 0
    for x, y in rng.uniform(lo, hi, size=(n, 2)):
        try:
            q = robot.ik((x, y, 0.2))
        except UnreachablePoseError:
            continue
        hits += not any(_blocked(q[k], jl.interval(k).centre, jl.interval(k).width) for k in q)
    box = float(np.prod(hi - lo))
    p = hits / n
    mc, se = p * box, box * np.sqrt(p * (1 - p) / n)
    assert abs(float(ws.area_limited.isel(phi=0)) - mc) < 4 * se + 0.01 * mc


def test_sweep_command_writes_dataset_and_png(tmp_path):
    """sweep_command writes a readable dataset and a PNG map."""
    nc, png = sweep_command(
        layouts=["8bar-a", "8bar-3dor"],
        x="0.1:0.4:16",
        y="0.0:0.35:15",
        phi="-0.2618",
        out=tmp_path / "s.nc",
        progress=False,
    )
    ds = load_sweep(nc)
    assert ds.sizes["layout"] == 2 and ds.sizes["x"] == 16
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
