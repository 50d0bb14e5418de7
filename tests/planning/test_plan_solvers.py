"""`plan_path` on its two torque-limited solvers: the reachability pass and the SOCP."""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import InvalidSettingError
from rppm_opt.planning import Path, plan_path


@pytest.fixture(scope="module")
def robot():
    return ro.RPPM.preset("6bar-1dor")


def test_reachability_plan_passes_its_check_and_matches_the_socp(robot):
    """An arc with every friction term: the reachability plan passes the fine check (its
    limits between grid points, the model's convention) and takes the SOCP's time within
    the greedy pass's loss; the voltage-limited NLP starts from it as well."""
    path = Path.arc((0.28, 0.20), 0.03, (0.0, 2.0), phi=(0.0, 0.1))
    plans = {s: plan_path(robot, path, grid=80, solver=s) for s in ("reachability", "socp")}
    ra, socp = plans["reachability"], plans["socp"]
    assert ra.ok and socp.ok and ra.check.ok
    assert ra.check.max_torque_ratio <= 1.0 and ra.check.model_ratio <= 1.0
    assert ra.duration == pytest.approx(socp.duration, rel=2e-3)
    assert ra.stats.solver == "reachability" and socp.stats.solver == "clarabel"
    volt = plan_path(robot, path, grid=80, voltage=6.0, solver="reachability")
    assert volt.ok and volt.check.ok and volt.duration >= ra.duration * (1 - 1e-6)
    assert np.max(np.abs(volt.voltages)) <= 6.0 * (1 + 1e-6)


def test_unknown_solver_is_named(robot):
    with pytest.raises(InvalidSettingError, match="'clarabel'"):
        plan_path(robot, Path.line((0.28, 0.22, 0.0), (0.30, 0.22, 0.0)), solver="clarabel")


def test_plan_torques_are_the_min_max_distribution_by_an_lp(robot):
    """The plan's torques (one warm-started per-cycle solver along the grid) at every grid
    point: they produce the plan's wrench, and their largest ratio to the limit is the
    optimum of HiGHS's min-max LP for that wrench (the layout is redundant)."""
    from scipy.optimize import linprog

    path = Path.line((0.28, 0.20, 0.0), (0.31, 0.23, 0.08))
    plan = plan_path(robot, path, grid=40, friction=False, solver="reachability")
    assert plan.ok
    n = len(robot.actuated)
    for p, tau in zip(plan.poses, plan.torques, strict=True):
        A = robot.wrench_matrix(p)
        w = A @ tau
        # min t  s.t.  A tau = w,  -4.2 t <= tau_j <= 4.2 t
        c = np.zeros(n + 1)
        c[-1] = 1.0
        A_ub = np.vstack([np.hstack([np.eye(n), -4.2 * np.ones((n, 1))]),
                          np.hstack([-np.eye(n), -4.2 * np.ones((n, 1))])])  # fmt: skip
        lp = linprog(c, A_ub=A_ub, b_ub=np.zeros(2 * n), A_eq=np.hstack([A, np.zeros((3, 1))]),
                     b_eq=w, bounds=[(None, None)] * n + [(0, None)], method="highs")  # fmt: skip
        assert lp.status == 0
        assert np.max(np.abs(tau)) / 4.2 == pytest.approx(lp.fun, rel=1e-7, abs=1e-9)
