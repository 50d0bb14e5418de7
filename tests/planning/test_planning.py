"""Motion plans of the RPPM: checked against toppra, an LP, the motor law and the geometry."""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import SingularPoseError, UnreachablePoseError
from rppm_opt.models.drives import DCMotor, MotorLaw
from rppm_opt.planning.feedforward import ModelFeedforward
from rppm_opt.planning.path import Path
from rppm_opt.planning.plan import check_plan
from rppm_opt.planning.point_to_point import MovePlanner
from rppm_opt.planning.time_optimal import path_dynamics, plan_path
from rppm_opt.planning.toppra_peer import toppra_parametrisation
from rppm_opt.problems import distribute
from rppm_opt.problems.topp import PathDynamics, VoltageRange, solve_topp, solve_topp_nlp


@pytest.fixture(scope="module")
def six():
    return ro.RPPM.preset("6bar")


@pytest.fixture(scope="module")
def thesis_plan(six):
    return plan_path(six, Path.thesis(six), grid=200)


@pytest.mark.integration
def test_topp_matches_toppra_on_the_thesis_path(six):
    """Clarabel's SOCP and toppra (zonotope facets as F w <= g) agree within 1 % on one grid."""
    path = Path.thesis(six)
    s = path.grid(200)
    pd = path_dynamics(six, path, s)
    lim = plan_path.__globals__["_plan_limits"](six, 4.2, six.dynamics(), True)[0]
    # toppra's path is single-valued: give the SOCP the same (right-hand) values
    same = PathDynamics(pd.s, pd.m, pd.c, pd.g, pd.A, pd.rate)
    ours = solve_topp(same, lim)
    theirs, sd = toppra_parametrisation(six, path, s)
    assert ours.ok and np.isfinite(theirs)
    assert ours.duration == pytest.approx(theirs, rel=0.01)
    assert np.max(np.abs(ours.sdot - sd)) < 0.05 * np.max(sd)


def test_ipopt_agrees_with_socp_on_the_robot(six):
    """Where no voltage limit binds (a 1 kV range), IPOPT returns the convex optimum."""
    path = Path.line((0.27, 0.2, 0.0), (0.33, 0.24, 0.1))
    pd = path_dynamics(six, path, path.grid(40))
    convex = solve_topp(pd, 4.0)
    law = MotorLaw.of(DCMotor.regular())
    nlp = solve_topp_nlp(
        pd, 4.0, VoltageRange.uniform(law.volts_per_rad_s, law.volts_per_nm, 1e3, 3)
    )
    assert nlp.ok
    assert nlp.duration == pytest.approx(convex.duration, rel=1e-4)


def test_thesis_plan_feasible_between_grid_points(six, thesis_plan):
    """On a fine re-sampling the min-max LP (HiGHS) of the required wrench stays in limits."""
    plan = thesis_plan
    assert plan.ok and plan.check.ok
    dyn = six.dynamics()
    t = np.linspace(0.0, plan.duration, 157)
    x, v, u = plan.state(t)
    for k in range(0, t.size, 4):
        w = dyn.required_wrench(x[k], v[k], u[k], friction=False)
        d = distribute(six.wrench_matrix(x[k]), w, plan.limits, backend="highs")
        assert d.max_ratio <= 1 + 1e-6
    assert np.allclose(plan.poses[0], Path.thesis(six).poses([0.0])[0])
    assert np.allclose(plan.poses[-1], Path.thesis(six).poses([1.0])[0])
    assert plan.sdot[0] == 0.0 and plan.sdot[-1] == 0.0


def test_voltage_limited_plan_in_range(six, thesis_plan):
    """With a 6 V range the plan is slower and the motor law keeps every voltage in range."""
    plan = plan_path(six, Path.thesis(six), grid=200, voltage=6.0)
    assert plan.ok and plan.check.ok
    assert plan.duration > thesis_plan.duration
    law = MotorLaw.of(DCMotor.regular())
    dyn = six.dynamics()
    rates = np.array(
        [dyn.actuated_rates(x, v) for x, v in zip(plan.poses, plan.twists, strict=True)]
    )
    fc = 0.05 * np.sign(rates)
    volts = law.voltage(rates, plan.torques + fc)
    assert np.abs(volts).max() <= 6.0 * (1 + 1e-6)


def test_path_out_of_reach_names_s(six):
    """A line leaving the workspace raises UnreachablePoseError naming where along it."""
    with pytest.raises(UnreachablePoseError, match=r"s = "):
        plan_path(six, Path.line((0.3, 0.22, 0.0), (0.9, 0.22, 0.0)), grid=20)


def test_path_through_singularity_names_s(six):
    """A line that stretches a branch (|sin t2| -> 0) raises SingularPoseError with s."""
    with pytest.raises((SingularPoseError, UnreachablePoseError), match=r"s = "):
        plan_path(six, Path.line((0.3, 0.22, 0.0), (0.3, 0.42, 0.0)), grid=20)


def test_load_beyond_limits_is_a_status(six):
    """A payload the limits cannot hold is an infeasible status that says where, not a crash."""
    plan = plan_path(six, Path.line((0.28, 0.22, 0.0), (0.31, 0.22, 0.0)), grid=20,
                     load=(200.0, 0.0, 0.0))  # fmt: skip
    assert plan.status == "infeasible"
    assert plan.infeasible_at == 0.0
    assert "cannot hold" in plan.message


def test_goal_outside_workspace(six):
    """A goal out of reach raises UnreachablePoseError naming the goal, before any solve."""
    with pytest.raises(UnreachablePoseError, match="goal"):
        MovePlanner(six).plan((0.3, 0.22, 0.0), (1.0, 0.2, 0.0))


@pytest.mark.slow
def test_move_feasible_and_warm(six):
    """A move meets start and goal, passes the fine check; a warm re-solve reproduces it."""
    planner = MovePlanner(six)
    a, b = ro.Pose(0.28, 0.22, 0.0), ro.Pose(0.32, 0.24, 0.1)
    plan = planner.plan(a, b)
    assert plan.ok and plan.check.ok
    chk = check_plan(plan, start=a, goal=b)
    assert chk.boundary_error < 1e-6
    cold = planner.plan(a, b, check=False, initial="line")
    planner.plan(a, ro.Pose(0.31, 0.25, 0.05), check=False)
    warm = planner.plan(a, b, check=False)
    assert warm.duration == pytest.approx(cold.duration, rel=1e-3)


@pytest.mark.slow
def test_plan_runs_on_the_simulated_machine(six):
    """A plan at 90 % of the limits, run with model feed-forward and PID, completes untripped:
    on the machine whose masses the plan used (the ideal one, MassParams.thesis()) with the
    feed-forward inside the limits, and on the calibrated machine (planned with its own
    masses and friction) within the thesis's joint-error budget, its feed-forward within
    the 90 % the plan was made for."""
    from rppm_opt.runtime import simulate
    from rppm_opt.runtime.machines.sim.plant import PlantParams

    plan = plan_path(six, Path.thesis(six), grid=200, limits=0.9 * 4.2, voltage=0.9 * 12.0)
    assert plan.ok and plan.check.ok
    run = simulate(six, controller="pid", trajectory=plan, feedforward="model",
                   duration=plan.duration + 0.3, plant=PlantParams.ideal())  # fmt: skip
    s = run.summary
    assert s["stop_reason"] == "completed"
    assert s["feedforward_status"] == "ok"
    # tracking within the thesis's error budget per joint (homing + encoder + backlash)
    assert s["max_joint_error_rad"] < 0.03
    assert s["max_voltage_v"] <= 12.0 + 1e-9

    machine = PlantParams()
    # 5 N m: the calibrated friction needs more than 4.2 N m of s2 just after the path's
    # second reversal (see test_plan_and_feedforward_ask_the_same_drive_torques)
    plan = plan_path(
        six, Path.thesis(six), grid=200, limits=0.9 * 5.0, voltage=0.9 * 12.0,
        params=machine.mass,
    )  # fmt: skip
    assert plan.ok and plan.check.ok
    # the plan's own model as feed-forward (the loop's default ramps the passive bearings'
    # friction in over PASSIVE_FRICTION_RATE instead of the model's near-sign)
    ff = ModelFeedforward(plan, six.dynamics(machine.mass), 1e-3, limits=5.0,
                          passive_friction_rate=None)  # fmt: skip
    run = simulate(six, controller="pid", trajectory=ff, feedforward="model",
                   duration=plan.duration + 0.3, plant=machine, feedforward_limits=5.0)  # fmt: skip
    s = run.summary
    assert s["stop_reason"] == "completed"
    assert s["max_joint_error_rad"] < 0.03
    # the plan and the feed-forward share the drive convention (friction and efficiency
    # included): the feed-forward stays within the limits the plan was made for
    assert s["feedforward_status"] == "ok"
    assert s["feedforward_max_ratio"] <= 0.9
    # the default feed-forward: within the drives' limit, the plan's 10 % margin taking the
    # ramped friction (0.93 of the limit measured)
    run = simulate(six, controller="pid", trajectory=plan, feedforward="model",
                   duration=plan.duration + 0.3, plant=machine, feedforward_limits=5.0)  # fmt: skip
    s = run.summary
    assert s["stop_reason"] == "completed" and s["feedforward_status"] == "ok"
    assert s["max_joint_error_rad"] < 0.03


@pytest.mark.integration
@pytest.mark.slow
def test_notebook_05_runs_and_its_checks_pass():
    """Notebook 05 runs top to bottom; its closing cell checks the plans against toppra."""
    from pathlib import Path as FsPath

    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    folder = FsPath(__file__).resolve().parents[2] / "notebooks"
    nb = nbformat.read(folder / "05_what_redundancy_buys.ipynb", as_version=4)
    nbclient.NotebookClient(
        nb, timeout=1800, kernel_name="python3", resources={"metadata": {"path": str(folder)}}
    ).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert any("checks passed" in o.get("text", "") for o in outputs)
    assert sum("image/png" in o.get("data", {}) for o in outputs) >= 3


def test_move_load_beyond_limits_is_a_status(six):
    """A move whose payload the limits cannot hold at the start is infeasible there, unsolved."""
    plan = MovePlanner(six).plan((0.28, 0.22, 0.0), (0.31, 0.22, 0.0), load=(0.0, 300.0, 0.0))
    assert plan.status == "infeasible"
    assert plan.infeasible_at == 0.0
    assert "cannot hold the load" in plan.message


def test_plan_and_feedforward_ask_the_same_drive_torques():
    """One torque convention (Dynamics.drive_torque): a 90 % plan on the calibrated
    machine's masses and friction asks, at its grid points, the drive commands the model's
    feed-forward asks there (inverse_dynamics per instant), to 1e-6 N m wherever every joint
    turns faster than 10 v_c (bearings' viscous friction off, as measured first); and the
    feed-forward table of the whole plan (1 ms steps, the model's smooth friction) stays
    within the limits, between the plan's grid points too."""
    from rppm_opt.planning.feedforward import feedforward_table
    from rppm_opt.runtime.machines.sim.plant import PlantParams

    six = ro.RPPM.preset("6bar")
    mass = PlantParams().mass.replace(bearing_viscous=0.0)
    dyn = six.dynamics(mass)
    # 5 N m: at the thesis's 4.2 N m the calibrated friction alone (wrists 0.3 N m, drives
    # 1 N m, through the efficiency 0.8) needs 3.42 of the 3.36 N m s2 can deliver just
    # after the path's second reversal (s = 0.2875): no plan exists there
    limit = 5.0
    plan = plan_path(six, Path.thesis(six), grid=200, limits=0.9 * limit, params=mass)
    assert plan.ok and plan.check.ok
    N = plan.t.size
    rates = np.array(dyn.functions.actuated_rates.map(N)(plan.poses.T, plan.twists.T)).T
    jp = np.asarray(dyn.functions.passive_jacobian.map(N)(plan.poses.T))
    jp = jp.reshape(len(dyn.passive), 3, N, order="F").transpose(2, 0, 1)
    passive_rates = np.einsum("npm,nm->np", jp, plan.twists)
    fast = (np.abs(rates).min(axis=1) > 10 * mass.coulomb_velocity) & (
        np.abs(passive_rates).min(axis=1) > 10 * mass.coulomb_velocity
    )
    assert fast.sum() > N / 2
    planned = dyn.drive_torque(plan.torques, rates)
    asked = np.array([dyn.inverse_dynamics(plan.poses[i], plan.twists[i], plan.accels[i],
                                           limits=limit).command for i in range(N)])  # fmt: skip
    np.testing.assert_allclose(planned[fast], asked[fast], rtol=0, atol=1e-6)
    assert np.abs(planned).max() <= 0.9 * limit + 1e-6
    table = feedforward_table(
        dyn, plan, 1e-3, plan.duration, limits=0.9 * limit, passive_friction_rate=None
    )  # the model the plan used
    assert table.ok and table.max_ratio <= 1.0
