"""Closed-form capacities of the design's facets against the capability module and LPs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

import rppm_opt as ro
from rppm_opt.design import evaluate_geometry, task_region
from rppm_opt.design.checks import lp_worst_force
from rppm_opt.models.parametric import symmetric_geometry
from rppm_opt.problems.capability import batch_worst_force, moment_capacity, zonotope_batch

GEOMETRIES = [None, symmetric_geometry(0.4, 0.1, 0.12, 0.28)]


@pytest.mark.parametrize("geometry", GEOMETRIES)
@pytest.mark.parametrize("preset", ["8bar-3dor", "8bar-a", "8bar-1dor-se"])
def test_worst_force_and_moment_equal_the_capability_module(preset, geometry):
    """Against problems.capability on RPPM(geometry=...)'s numeric wrench matrices."""
    robot = ro.RPPM.preset(preset, **({} if geometry is None else {"geometry": geometry}))
    P = task_region(30)
    A = np.array([robot.wrench_matrix(p) for p in P])
    wf = evaluate_geometry(robot, robot.geometry, P, "worst_force", 4.2)
    assert np.allclose(wf, batch_worst_force(zonotope_batch(A, 4.2)), rtol=1e-11)
    wm = evaluate_geometry(robot, robot.geometry, P, "worst_moment", 4.2)
    assert np.allclose(wm, [min(moment_capacity(a, 4.2)) for a in A], rtol=1e-11)


def test_worst_force_equals_the_lp_within_its_direction_sampling():
    robot = ro.RPPM.thesis()
    P = task_region(6)
    wf = evaluate_geometry(robot, None, P, "worst_force", 4.2)
    for p, w in zip(P, wf, strict=True):
        lp = lp_worst_force(robot.wrench_matrix(p), 4.2, n_dirs=120)
        assert w <= lp <= w / np.cos(np.pi / 120) * (1 + 1e-9)


def _holds(A, tau, F, M, n=24) -> bool:
    """Every (F cos th, F sin th, +-M) reachable within |tau_i| <= tau (feasibility LPs)."""
    for th in 2 * np.pi * np.arange(n) / n:
        for m in (M, -M):
            res = linprog(np.zeros(A.shape[1]), A_eq=A, b_eq=[F * np.cos(th), F * np.sin(th), m],
                          bounds=[(-tau, tau)] * A.shape[1], method="highs")  # fmt: skip
            if res.status != 0:
                return False
    return True


def test_torque_needed_holds_the_load_and_nothing_smaller_does():
    """At the closed-form torque the 20 N + 0.5 N m load is feasible by LP in 24 directions;
    at 0.95 of it some wrench of the set is not (the set's worst direction is sampled)."""
    robot = ro.RPPM.thesis()
    P = task_region(5)
    need = evaluate_geometry(robot, None, P, "min_torque", load=(20.0, 0.5))
    for p, t in zip(P, need, strict=True):
        A = robot.wrench_matrix(p)
        assert _holds(A, t * (1 + 1e-7), 20.0, 0.5)
        assert not _holds(A, t * 0.95, 20.0, 0.5, n=72)
