"""Benchmark of the geometry design: one optimisation over 200 poses of the task region.

``run()`` optimises the thesis 8-bar (all six actuated, 4.2 N m per joint, symmetric
geometry, the same total link length) for the worst-case in-plane force over the thesis's
task region (200 poses of the test trajectory), twice: the first call includes building the
IPOPT solver, the second reuses it (the solve alone). It reports both wall times, the IPOPT
time, the rounds and iterations, and the value before and after.

Run it directly: ``python benchmarks/bench_design.py``.
"""

from __future__ import annotations

import json
import time

import rppm_opt as ro
from rppm_opt.design import optimize_geometry, task_region


def run(poses: int = 200) -> dict:
    """Wall time (s) of one design over ``poses`` region poses, cold and warm."""
    robot = ro.RPPM.thesis()
    region = task_region(poses)
    t0 = time.perf_counter()
    cold = optimize_geometry(robot, region=region)
    t1 = time.perf_counter()
    warm = optimize_geometry(robot, region=region)
    t2 = time.perf_counter()
    return {
        "design_poses": poses,
        "design_first_call_s": t1 - t0,
        "design_call_s": t2 - t1,
        "design_ipopt_s": warm.solve_time,
        "design_build_s": cold.build_time,
        "design_rounds": warm.sign_rounds,
        "design_iterations": warm.iterations,
        "design_before_n": warm.before,
        "design_after_n": warm.objective,
        "design_status": warm.status,
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
