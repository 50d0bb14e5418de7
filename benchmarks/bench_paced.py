"""Benchmark of the paced loop: 60 s at 1 kHz on the wall clock, missed ticks counted.

``run()`` runs the thesis PID (6-bar, e1 s2 e2) on the simulated machine paced as hardware
is (:class:`rppm_opt.runtime.loop.PacedClock`: each cycle, the physics step, then a sleep
to 0.2 ms before the next 1 ms tick and a spin on the clock to the tick), for ``duration``
seconds of wall time, and reports:

- ``missed_ticks`` of ``ticks``: ticks that had already passed when the wait for them began
  (the cycle and the physics step overran the period); the loop then waits for the next;
- ``tick_lateness_*_us``: how long after its tick each wait returned (the pacing clock's own
  accuracy: sleep slack the spin did not absorb, preemption), p50 / p99 / max;
- ``overruns`` (cycles over the period), the compute and whole-cycle p50 / p99 / max, the
  simulator's physics step per period (p50 / max, us) and the fused cycle's counters.

The simulator's physics step runs inside the period here, as the plant would run beside
real hardware, so this is stricter than the free-running runs. On an idle machine no tick
should be missed; on a loaded one the figures show how far it is from that.

It takes ``duration`` seconds, so ``rppm-opt bench`` runs it only when asked
(``--only paced``). Run it directly: ``python benchmarks/bench_paced.py [seconds] [--c]
[--fifo]`` (``--c``: the cycle as generated C; ``--fifo``: SCHED_FIFO priority 50 where
the OS allows it, as a lab machine runs its loop).
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

import rppm_opt as ro
from rppm_opt.runtime.control import PIDController
from rppm_opt.runtime.loop import ControlLoop
from rppm_opt.runtime.sim import SimulatedMachine
from rppm_opt.runtime.trajectory import ThesisTrajectory, start_pose


class _TimedMachine(SimulatedMachine):
    """The simulated machine with its physics step timed (it runs inside the period)."""

    def __init__(self, *args, capacity: int = 0, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.advance_s = np.zeros(capacity)
        self.advances = 0

    def advance(self, period: float) -> None:
        t0 = time.perf_counter()
        super().advance(period)
        if self.advances < self.advance_s.size:
            self.advance_s[self.advances] = time.perf_counter() - t0
        self.advances += 1


def _fifo(priority: int):
    """Real-time scheduling (SCHED_FIFO at ``priority``) for this process, as a lab runs
    its loop; returns the previous policy to restore, or None where the OS refuses."""
    try:
        previous = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError):
        return None
    return previous


def run(
    duration: float = 60.0,
    fused: bool = True,
    cycle_backend: str = "casadi",
    fifo_priority: int | None = None,
) -> dict:
    """Missed ticks and cycle times of a paced run (see the module docstring).

    Args:
        duration: wall-clock seconds at 1 kHz.
        fused, cycle_backend: the loop's cycle (:class:`~rppm_opt.runtime.loop.ControlLoop`).
        fifo_priority: run under SCHED_FIFO at this priority where the OS allows it
            (``scheduling`` in the figures says what was used); None: the default policy.
    """
    robot = ro.RPPM.preset("6bar")
    start = start_pose(robot)
    cycles = round(duration / 1e-3) + 1
    machine = _TimedMachine(robot, start, seed=0, capacity=cycles)
    machine.realtime = True  # pace against the wall clock, as on hardware
    loop = ControlLoop(
        robot, machine, PIDController(), ThesisTrajectory(start), duration=duration,
        overrun_burst=None, start_guess=start, fused=fused, cycle_backend=cycle_backend,
    )  # fmt: skip
    previous = None if fifo_priority is None else _fifo(fifo_priority)
    try:
        s = loop.run().summary
    finally:
        if previous is not None:
            os.sched_setscheduler(0, previous[0], previous[1])
    c, tot, late = s["cycle_compute_us"], s["cycle_total_us"], s["tick_lateness_us"]
    adv = machine.advance_s[: min(machine.advances, cycles)] * 1e6
    cyc = loop.cycle
    return {
        "cycle_kind": s["cycle"],
        "scheduling": "default" if previous is None else f"SCHED_FIFO {fifo_priority}",
        "stop_reason": s["stop_reason"],
        "cycles": s["cycles"],
        "ticks": s["paced_waits"] + s["missed_ticks"],
        "missed_ticks": s["missed_ticks"],
        "tick_lateness_p50_us": late["p50"],
        "tick_lateness_p99_us": late["p99"],
        "tick_lateness_max_us": late["max"],
        "overruns": s["overruns"],
        "compute_p50_us": c["p50"],
        "compute_p99_us": c["p99"],
        "compute_max_us": c["max"],
        "cycle_p50_us": tot["p50"],
        "cycle_p99_us": tot["p99"],
        "cycle_max_us": tot["max"],
        "physics_step_p50_us": float(np.percentile(adv, 50)) if adv.size else float("nan"),
        "physics_step_max_us": float(adv.max()) if adv.size else float("nan"),
        "flagged_cycles": None if cyc is None else cyc.flagged,
    }


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    fifo = 50 if "--fifo" in sys.argv else None
    c = "c" if "--c" in sys.argv else "casadi"
    seconds = float(args[0]) if args else 60.0
    print(json.dumps(run(seconds, cycle_backend=c, fifo_priority=fifo), indent=2))
