"""The control cycle builds nothing: no CasADi symbol or Function, no distribution solver."""

from __future__ import annotations

import casadi as ca
import pytest

import rppm_opt as ro
from rppm_opt.problems import distribution_solver as solver_module
from rppm_opt.runtime import loop as loop_module
from rppm_opt.runtime.run import simulate


def _watch(monkeypatch, guard: dict, owner, name: str, label: str) -> None:
    original = getattr(owner, name)

    def watched(*args, **kwargs):
        if guard["inside"]:
            guard["builds"].append(label)
        return original(*args, **kwargs)

    monkeypatch.setattr(owner, name, watched)


@pytest.mark.parametrize(("preset", "controller"), [("6bar", "pid"), ("8bar-3dor", "hybrid")])
def test_cycles_build_no_symbols_functions_or_solvers(monkeypatch, preset, controller):
    """Counting constructions while cycles run: none, though construction itself made many."""
    guard = {"inside": False, "builds": []}
    _watch(monkeypatch, guard, ca.SX, "sym", "casadi.SX.sym")
    _watch(monkeypatch, guard, ca, "Function", "casadi.Function")
    _watch(monkeypatch, guard, solver_module.DistributionSolver, "__init__", "DistributionSolver")
    cycle = loop_module.ControlLoop._cycle

    def guarded(self, k):
        guard["inside"] = True
        try:
            return cycle(self, k)
        finally:
            guard["inside"] = False

    monkeypatch.setattr(loop_module.ControlLoop, "_cycle", guarded)
    robot = ro.RPPM.preset(preset)
    run = simulate(
        robot, controller=controller, trajectory="thesis", duration=9.0, overrun_burst=None
    )
    assert run.summary["stop_reason"] == "completed"
    assert run.summary["cycles"] == 9001
    assert guard["builds"] == []
    # the watch works: building a robot while it is on is seen
    guard["inside"] = True
    ro.RPPM.thesis()
    assert "casadi.SX.sym" in guard["builds"] and "casadi.Function" in guard["builds"]
