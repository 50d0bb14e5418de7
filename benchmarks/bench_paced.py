"""Benchmark of the paced loop: 60 s at 1 kHz on the wall clock, missed ticks counted.

``run()`` runs the thesis PID (6-bar, e1 s2 e2) on the simulated machine paced as hardware
is (:class:`rppm_opt.runtime.loop.PacedClock`: each cycle, the physics step, then a sleep to
the next 1 ms tick), for ``duration`` seconds of wall time, and reports the ticks missed
(cycles that began after their tick had passed), the overruns, and the compute and whole
cycle p50 / p99 / max. The simulator's physics step runs inside the period here, as the
plant would run beside real hardware, so this is stricter than the free-running runs. On an
idle machine no tick should be missed.

It takes ``duration`` seconds, so ``rppm-opt bench`` runs it only when asked
(``--only paced``). Run it directly: ``python benchmarks/bench_paced.py [seconds]``.
"""

from __future__ import annotations

import json
import sys

import rppm_opt as ro
from rppm_opt.runtime.control import PIDController
from rppm_opt.runtime.loop import ControlLoop
from rppm_opt.runtime.sim import SimulatedMachine
from rppm_opt.runtime.trajectory import ThesisTrajectory, start_pose


def run(duration: float = 60.0, fused: bool = True) -> dict:
    """Missed ticks and cycle times of a paced run (see the module docstring)."""
    robot = ro.RPPM.preset("6bar")
    start = start_pose(robot)
    machine = SimulatedMachine(robot, start, seed=0)
    machine.realtime = True  # pace against the wall clock, as on hardware
    loop = ControlLoop(
        robot, machine, PIDController(), ThesisTrajectory(start), duration=duration,
        overrun_burst=None, start_guess=start, fused=fused,
    )  # fmt: skip
    s = loop.run().summary
    c, tot = s["cycle_compute_us"], s["cycle_total_us"]
    return {
        "cycle_kind": s["cycle"],
        "stop_reason": s["stop_reason"],
        "cycles": s["cycles"],
        "missed_ticks": s["missed_ticks"],
        "overruns": s["overruns"],
        "compute_p50_us": c["p50"],
        "compute_p99_us": c["p99"],
        "compute_max_us": c["max"],
        "cycle_p50_us": tot["p50"],
        "cycle_p99_us": tot["p99"],
        "cycle_max_us": tot["max"],
    }


if __name__ == "__main__":
    print(json.dumps(run(float(sys.argv[1]) if len(sys.argv) > 1 else 60.0), indent=2))
