"""Warm re-solves of point-to-point moves: the cold optimum, the fallback, bad input.

A :class:`MovePlanner` re-solves from the last solution's primal and dual values with
IPOPT's warm-start options; each warm duration is checked against a cold IPOPT solve of the
same goal from the straight line by a second planner (another start, another barrier
path: an independent solve of the same NLP). The in-process evaluation (CasADi's virtual
machine, the fallback without a C compiler) is checked against the compiled one, and bad
settings and poses get named errors.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import InvalidSettingError, NonFiniteInputError, RPPMError, ShapeError
from rppm_opt.planning import MovePlanner, plan_move
from rppm_opt.problems.ocp import MotionModel, PointToPoint
from rppm_opt.problems.topp import MotionStatus

A, B = (0.28, 0.22, 0.0), (0.32, 0.24, 0.1)
#: goals a re-planning loop might send after B: a few mm and mrad each call
NEARBY = [(0.321, 0.24, 0.1), (0.322, 0.241, 0.1), (0.321, 0.242, 0.102), (0.32, 0.241, 0.099)]


@pytest.fixture(scope="module")
def six():
    return ro.RPPM.preset("6bar")


@pytest.fixture(scope="module")
def cold(six):
    """Cold solves from the straight line (a planner of its own)."""
    planner = MovePlanner(six)
    return {g: planner.plan(A, g, check=False, initial="line") for g in (B, *NEARBY)}


def test_warm_resolves_land_on_the_cold_optimum(six, cold):
    """Each warm re-solve of a nearby goal: the cold solve's duration to 1e-6, in fewer
    iterations, by the warm solver; the plan passes the fine check."""
    planner = MovePlanner(six)
    first = planner.plan(A, B, check=False)
    assert first.ok and first.stats.solver == "ipopt"  # nothing to start from: cold
    assert first.duration == pytest.approx(cold[B].duration, rel=1e-6)
    for g in NEARBY:
        warm = planner.plan(A, g, check=False)
        ref = cold[g]
        assert warm.ok and ref.ok
        assert warm.stats.solver == "ipopt (warm)"
        assert warm.duration == pytest.approx(ref.duration, rel=1e-6)
        assert warm.stats.iterations < ref.stats.iterations
        assert np.allclose(warm.poses[-1], g, atol=1e-9)
    checked = planner.plan(A, NEARBY[0])
    assert checked.ok and checked.check.ok


def test_energy_objective_warm_equals_cold(six):
    """At a fixed duration the warm least-energy move has the cold one's energy (1e-6)."""
    warm_planner, cold_planner = MovePlanner(six, "energy"), MovePlanner(six, "energy")
    warm_planner.plan(A, B, duration=0.3, check=False)
    for g in NEARBY[:2]:
        warm = warm_planner.plan(A, g, duration=0.3, check=False)
        ref = cold_planner.plan(A, g, duration=0.3, check=False, initial="line")
        assert warm.ok and ref.ok and warm.stats.solver == "ipopt (warm)"
        assert warm.energy == pytest.approx(ref.energy, rel=1e-6)


def test_fallback_in_process_equals_compiled(six, cold, monkeypatch):
    """CasADi's virtual machine (codegen=False, and RPPM_OPT_PURE_PYTHON=1 under "auto")
    gives the cold optimum; so does the compiled C where a compiler is present."""
    vm = MovePlanner(six, codegen=False)
    assert vm.problem.compiled is False
    monkeypatch.setenv("RPPM_OPT_PURE_PYTHON", "1")
    pure = MovePlanner(six)
    assert pure.problem.compiled is False
    monkeypatch.delenv("RPPM_OPT_PURE_PYTHON")
    for planner in (vm, pure):
        planner.plan(A, B, check=False)
        warm = planner.plan(A, NEARBY[0], check=False)
        assert warm.stats.solver == "ipopt (warm)"
        assert warm.duration == pytest.approx(cold[NEARBY[0]].duration, rel=1e-6)


def test_a_guess_from_another_problem_starts_cold(six):
    """A result of another OCP (other intervals: no duals that fit) is a primal guess only,
    and the solve still reaches the optimum of a solve from the line."""
    ten, twenty = MovePlanner(six, intervals=10).problem, MovePlanner(six).problem
    other = ten.solve(A, B, limit_scale=0.99)
    assert other.ok
    res = twenty.solve(A, B, initial=ten.solve(A, B, initial="line"))
    ref = twenty.solve(A, B, initial="line")
    assert res.stats.solver == "ipopt" and res.ok
    assert res.duration == pytest.approx(ref.duration, rel=1e-6)


@pytest.mark.parametrize("codegen", ["yes", 1.5, None])
def test_codegen_setting(six, codegen):
    with pytest.raises(InvalidSettingError, match=repr(codegen)) as err:
        MovePlanner(six, codegen=codegen)
    assert isinstance(err.value, RPPMError)
    model = MovePlanner(six).problem.model
    with pytest.raises(InvalidSettingError, match=repr(codegen)):
        PointToPoint(model, 1.0, codegen=codegen)


@pytest.mark.parametrize(
    ("goal", "cls", "quoted"),
    [
        ((0.32, np.nan, 0.1), NonFiniteInputError, "nan"),
        ((0.32, 0.24, 0.1, 0.0, 1.0), ShapeError, "1.0]"),
    ],
)
def test_bad_goal_of_a_warm_planner(six, goal, cls, quoted):
    """A planner that has solved keeps rejecting bad goals with the named error."""
    planner = MovePlanner(six)
    planner.plan(A, B, check=False)
    with pytest.raises(cls, match=quoted):
        planner.plan(A, goal)
    with pytest.raises(cls, match=quoted):
        plan_move(six, A, goal)


def test_a_failed_warm_solve_is_decided_cold():
    """A point mass that must stay at x <= 0.2 (closed form: the goal x = 0.3 is out of
    reach): warm from a feasible move, the solve is repeated cold and is infeasible, like
    a cold solve; a feasible goal after it is warm again."""
    x, v = ca.SX.sym("x", 2), ca.SX.sym("v", 2)
    A2 = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    model = MotionModel(
        ca.Function("M", [x], [2.0 * ca.SX.eye(2)]),
        ca.Function("h", [x, v], [ca.SX.zeros(2)]),
        ca.Function("A", [x], [ca.SX(ca.DM(A2))]),
        path_constraints=ca.Function("c", [x], [0.2 - x[0]]),
        constraint_names=("x <= 0.2",),
    )
    ocp = PointToPoint(model, 1.0, intervals=20)
    first = ocp.solve([0, 0], [0.1, 0.0])
    assert first.ok
    bad = ocp.solve([0, 0], [0.3, 0.0])
    assert bad.status is MotionStatus.INFEASIBLE and bad.stats.solver == "ipopt"
    assert bad.status is ocp.solve([0, 0], [0.3, 0.0], initial="line").status
    again = ocp.solve([0, 0], [0.11, 0.0])
    assert again.ok and again.stats.solver == "ipopt (warm)"
    # rest to rest along x with |F| <= 2 on mass 2: T = 2 sqrt(d m / F)
    assert again.duration == pytest.approx(2 * np.sqrt(0.11 * 2.0 / 2.0), rel=2e-3)
