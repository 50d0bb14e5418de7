"""Benchmark of rppm_opt.runtime: cycle compute time of the PID loop on the simulated RPPM.

``run()`` simulates the thesis layout (6-bar, e1 s2 e2) with PID along the thesis
trajectory and returns the loop's own per-cycle compute-time percentiles (read -> FDS ->
IDS -> PID -> write -> log row; the physics step between cycles is not part of it), plus
the wall time per simulated second. The box is shared, so the p99 is the least disturbed of
``repeat`` runs.

Run it directly: ``python benchmarks/bench_runtime.py``.
"""

from __future__ import annotations

import json
import time

import rppm_opt as ro
from rppm_opt.runtime import simulate


def run(duration: float = 12.0, repeat: int = 3, preset: str = "6bar") -> dict:
    """Cycle compute p50/p99/max (us) of the PID loop, best run of ``repeat``."""
    robot = ro.RPPM.preset(preset)
    best = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        run_ = simulate(robot, duration=duration)
        wall = time.perf_counter() - t0
        c = run_.summary["cycle_compute_us"]
        if best is None or c["p99"] < best["runtime_pid_cycle_p99_us"]:
            best = {
                "runtime_pid_cycle_p50_us": c["p50"],
                "runtime_pid_cycle_p99_us": c["p99"],
                "runtime_pid_cycle_max_us": c["max"],
                "runtime_pid_overruns": run_.summary["overruns"],
                "runtime_wall_s_per_sim_s": wall / duration,
                "runtime_layout": preset,
            }
    return best


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
