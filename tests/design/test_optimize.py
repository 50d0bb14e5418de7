"""The geometry design against independent evaluations: LPs on a finer region, a
derivative-free global search, finite differences, and named statuses for bad input."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.design import evaluate_geometry, optimize_geometry, task_region
from rppm_opt.design.checks import global_search, reevaluate
from rppm_opt.design.facets import facet_function
from rppm_opt.errors import InvalidSettingError, LayoutError
from rppm_opt.models.parametric import (
    geometry_from_vector,
    geometry_vector,
    symmetric_geometry,
    symmetric_vector,
)
from rppm_opt.problems.capability import batch_worst_force, zonotope_batch

REGION = task_region(20)


@pytest.fixture(scope="module")
def design():
    return optimize_geometry(ro.RPPM.thesis(), region=REGION)


def test_design_improves_and_its_value_is_the_robots(design):
    """The optimised geometry in an ordinary RPPM gives the reported worst case
    (problems.capability on its numeric wrench matrices), above the thesis geometry's."""
    assert design.status == "optimal", design.message
    robot = ro.RPPM.thesis(geometry=design.geometry)
    A = np.array([robot.wrench_matrix(p) for p in REGION])
    wf = batch_worst_force(zonotope_batch(A, 4.2))
    assert design.objective == pytest.approx(wf.min(), rel=1e-12)
    A0 = np.array([ro.RPPM.thesis().wrench_matrix(p) for p in REGION])
    assert design.before == pytest.approx(
        batch_worst_force(zonotope_batch(A0, 4.2)).min(), rel=1e-12
    )
    assert design.objective > 1.5 * design.before
    # the same total link length, every branch keeps |sin t2| >= 0.2, bounds hold
    assert design.geometry.links.sum() == pytest.approx(1.2, rel=1e-7)
    for p in REGION:
        assert robot.conditioning(p).branch_sine >= 0.2 - 1e-6
    assert design.active and design.active_poses
    assert all(len(a.joints_at_limit) == 4 for a in design.active)


def test_fine_region_lp_agrees_within_the_grid_resolution(design):
    """LPs (HiGHS, 120 load angles) at 10x the poses: never above the optimum by more than
    the angle sampling, never below it by more than one fine step changes the value."""
    fine = reevaluate(design, poses=task_region(200), n_dirs=120)
    assert fine.lp_worst <= design.objective * (1 + fine.direction_bound) + 1e-9
    assert fine.relative_gap <= fine.spacing_change
    assert fine.relative_gap >= -fine.direction_bound


def test_global_search_finds_no_better_geometry(design):
    """CMA-ES from two seeds (derivative-free, closed form) ends no higher than IPOPT."""
    pytest.importorskip("cmaes")
    gs = global_search(ro.RPPM.thesis(), region=REGION, seeds=(0, 1), budget=500)
    assert gs.best <= design.objective * (1 + 1e-6)
    assert gs.best >= 0.95 * design.objective  # the search itself works


def test_differential_evolution_finds_no_better_geometry(design):
    gs = global_search(
        ro.RPPM.thesis(), region=REGION, seeds=(0,), method="differential_evolution", budget=450
    )
    assert gs.best <= design.objective * (1 + 1e-6)


def test_facet_constraint_derivatives_match_finite_differences():
    """d/dp of each facet's capacity tau h / ||c_xy|| through the symmetric map, by CasADi,
    against central differences of numeric RPPM wrench matrices (no CasADi geometry)."""
    robot = ro.RPPM.thesis()
    fn = facet_function(robot.layout)
    p0 = np.array([0.3, 0.11, 0.21, 0.19])
    pose = REGION[7]
    ps = ca.SX.sym("p", 4)
    P, n = fn.size_in(2)
    sig = np.sign(np.array(fn(pose, symmetric_vector(p0), np.ones((P, n)), np.ones(n))[3]))
    cxy, _, h, _, _ = fn(ca.DM(pose), symmetric_vector(ps), ca.DM(sig), np.ones(n))
    jac = np.array(ca.Function("j", [ps], [ca.jacobian(4.2 * h / cxy, ps)])(p0))
    I, J = np.triu_indices(n, 1)

    def caps(p):
        A = ro.RPPM.thesis(geometry=symmetric_geometry(*p)).wrench_matrix(pose)
        c = np.cross(A[:, I].T, A[:, J].T)
        return 4.2 * np.abs(c @ A).sum(axis=1) / np.linalg.norm(c[:, :2], axis=1)

    step = 1e-6
    for k in range(4):
        d = np.zeros(4)
        d[k] = step
        fd = (caps(p0 + d) - caps(p0 - d)) / (2 * step)
        assert np.allclose(jac[:, k], fd, rtol=1e-5, atol=1e-5 * np.abs(fd).max()), k


def test_other_objectives_improve_and_report_true_values():
    robot = ro.RPPM.thesis()
    for objective in ("worst_moment", "min_torque"):
        res = optimize_geometry(robot, region=REGION, objective=objective, starts=2)
        assert res.status == "optimal", res.message
        v = evaluate_geometry(robot, res.geometry, REGION, objective, load=(20.0, 0.5))
        worst = v.max() if objective == "min_torque" else v.min()
        assert res.objective == pytest.approx(worst, rel=1e-12)
        assert res.gain > 0.2


def test_full_parametrisation_on_a_short_region():
    res = optimize_geometry(ro.RPPM.thesis(), region=REGION[:6], parametrisation="full", starts=1)
    assert res.status == "optimal", res.message
    assert res.objective > res.before
    assert len(res.parameters) == 18


# ------------------------------------------------------------------ bad input
def test_a_pose_no_geometry_reaches_is_named():
    region = np.vstack([REGION, [[0.9, 0.9, 0.0]]])
    res = optimize_geometry(ro.RPPM.thesis(), region=region, starts=1)
    assert res.status == "unreachable"
    assert "pose 20" in res.message and "x=0.9000" in res.message


def test_bounds_that_exclude_the_start_are_named():
    res = optimize_geometry(ro.RPPM.thesis(), region=REGION, bounds={"l1": (0.25, 0.3)})
    assert res.status == "start_out_of_bounds"
    assert "l1 = 0.2 m outside [0.25, 0.3]" in res.message


def test_a_region_across_a_singularity_of_every_geometry_is_named():
    """The all-elbow 8-bar is singular at phi = 0 for every symmetric geometry (the elbow
    lines meet at the homothety centre of two parallel similar triangles)."""
    robot = ro.RPPM.preset("8bar-b")
    region = np.stack([np.full(21, 0.25), np.full(21, 0.15), np.linspace(-0.105, 0.095, 21)], 1)
    res = optimize_geometry(robot, region=region, starts=2)
    assert res.status == "singular"
    assert "between region poses" in res.message or "is zero" in res.message
    # and every geometry of a coarse sample of the bounds is singular there too
    g = symmetric_geometry(0.35, 0.09, 0.17, 0.23)
    A = ro.RPPM.preset("8bar-b", geometry=g).functions.wrench_matrix((0.25, 0.15, 0.0))[0]
    assert abs(np.linalg.det(A)) < 1e-9 * np.abs(A).max() ** 3


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"objective": "area"}, "unknown objective"),
        ({"parametrisation": "free"}, "unknown parametrisation"),
        ({"margin": 1.5}, "margin"),
        ({"link_total": -1.0}, "link_total"),
        ({"bounds": {"l9": (0, 1)}}, "unknown design parameter"),
        ({"starts": 0}, "starts"),
    ],
)
def test_bad_settings_raise(kwargs, match):
    with pytest.raises(InvalidSettingError, match=match):
        optimize_geometry(ro.RPPM.thesis(), region=REGION, **kwargs)


def test_the_5bar_cannot_be_designed():
    with pytest.raises(LayoutError):
        optimize_geometry(ro.RPPM.preset("5bar"), region=REGION)


def test_result_geometry_round_trips():
    g = geometry_from_vector(geometry_vector(ro.Geometry.thesis()))
    assert g == ro.Geometry.thesis()
