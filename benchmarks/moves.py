"""Benchmark of the point-to-point move OCP: build, cold IPOPT, warm re-solves when re-planning.

``run()`` measures in one process (6-bar, thesis masses, default drives and friction,
``MovePlanner`` defaults: 20 intervals, time objective) and returns one flat dict:

- ``move_build_ms``: ``MovePlanner(robot).problem`` (the NLP, its node derivatives, the
  two IPOPT solvers; with ``move_compiled`` the generated C is loaded from the disk cache,
  or compiled once on a first run, which ``move_build_ms`` then includes);
- ``move_ipopt_ms``, ``move_ipopt_iterations``: a cold IPOPT solve from the straight-line
  guess (the reference) of the move ``A -> B``; ``move_duration_s`` its duration;
- ``move_warm_pair_ms``, ``move_warm_pair_iterations``: the warm re-solve for ``C`` after
  ``B`` (1 cm and 20 mrad away: ``bench_planning``'s pair);
- ``move_warm_ms_p50``/``_p99``/``_max``, ``move_warm_iterations_p50``/``_max``: ``resolves``
  warm re-solves of a re-planning loop, the goal ``B`` jittered by ``jitter`` (m and rad,
  normal, seeded) each call, each from the last solution (primal and dual);
- ``move_warm_vs_cold_rel_diff_max`` / ``_median``: each warm duration against a cold
  IPOPT solve of the same goal from the straight line (a second planner);
  ``move_warm_other_optimum``: how many of them differ by more than 1e-6 (a neighbouring
  local optimum of the collocation, a torque switch a node earlier or later);
- ``move_vm_warm_ms_p50``: the same re-solves in CasADi's virtual machine (``codegen=False``,
  the fallback without a C compiler), on the first ``fallback`` goals;
- ``move_targets_met``: the cold solve optimal, the warm p50 at most a fifth of the 94 ms
  of the warm re-solve before issue 22 (idle machine), every warm duration within 1e-6 of
  its cold solve.

Times are the plan's wall time (``Plan.stats.solve_time``, ``check=False``), as in
``benchmarks/bench_planning.py``. Run it directly: ``python benchmarks/moves.py``.
"""

from __future__ import annotations

import json
import time

import numpy as np

import rppm_opt as ro
from rppm_opt.planning.point_to_point import MovePlanner

A, B, C = (0.28, 0.22, 0.0), (0.32, 0.24, 0.1), (0.32, 0.25, 0.08)


def _goals(resolves: int, jitter: float, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [np.asarray(B) + rng.normal(scale=jitter, size=3) for _ in range(resolves)]


def _warm_times(planner: MovePlanner, goals) -> tuple[list[float], list[int], list[float]]:
    planner.plan(A, B, check=False, initial="line")
    ms, its, durations = [], [], []
    for g in goals:
        plan = planner.plan(A, g, check=False)
        ms.append(1e3 * plan.stats.solve_time)
        its.append(plan.stats.iterations)
        durations.append(plan.duration if plan.ok else np.nan)
    return ms, its, durations


def run(preset: str = "6bar", resolves: int = 24, jitter: float = 0.002, seed: int = 1,
        fallback: int = 6) -> dict:  # fmt: skip
    """Measure the move OCP (see the module docstring)."""
    robot = ro.RPPM.preset(preset)
    t0 = time.perf_counter()
    planner = MovePlanner(robot)
    problem = planner.problem  # the OCP is built on first use
    out: dict = {"move_build_ms": 1e3 * (time.perf_counter() - t0)}
    out["move_compiled"] = bool(problem.compiled)
    cold = planner.plan(A, B, check=False, initial="line")
    out["move_ipopt_ms"] = 1e3 * cold.stats.solve_time
    out["move_ipopt_iterations"] = cold.stats.iterations
    out["move_duration_s"] = cold.duration
    pair = planner.plan(A, C, check=False)
    out["move_warm_pair_ms"] = 1e3 * pair.stats.solve_time
    out["move_warm_pair_iterations"] = pair.stats.iterations

    goals = _goals(resolves, jitter, seed)
    ms, its, warm = _warm_times(planner, goals)
    reference = MovePlanner(robot)
    cold_d = np.array([reference.plan(A, g, check=False, initial="line").duration for g in goals])
    rel = np.abs(np.asarray(warm) / cold_d - 1.0)
    out["move_warm_resolves"] = len(goals)
    out["move_warm_jitter"] = jitter
    out["move_warm_ms_p50"] = float(np.percentile(ms, 50))
    out["move_warm_ms_p99"] = float(np.percentile(ms, 99))
    out["move_warm_ms_max"] = float(np.max(ms))
    out["move_warm_iterations_p50"] = float(np.median(its))
    out["move_warm_iterations_max"] = int(np.max(its))
    out["move_warm_vs_cold_rel_diff_max"] = float(np.max(rel))
    out["move_warm_vs_cold_rel_diff_median"] = float(np.median(rel))
    out["move_warm_other_optimum"] = int(np.sum(~(rel <= 1e-6)))
    if fallback:
        vm = MovePlanner(robot, codegen=False)
        vm_ms, _, vm_d = _warm_times(vm, goals[:fallback])
        out["move_vm_warm_ms_p50"] = float(np.median(vm_ms))
        out["move_vm_vs_compiled_rel_diff_max"] = float(
            np.max(np.abs(np.asarray(vm_d) / np.asarray(warm[:fallback]) - 1.0))
        )
    out["move_targets_met"] = bool(
        cold.ok and out["move_warm_ms_p50"] * 5 <= 94.0 and out["move_warm_other_optimum"] == 0
    )
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
