"""Benchmark of the paced loop: 60 s at 1 kHz on the wall clock, missed ticks counted.

``paced_run()`` runs the thesis PID (6-bar, e1 s2 e2) on the simulated machine paced as
hardware is (:class:`rppm_opt.runtime.clock.PacedClock`: each cycle, the physics step, then
a sleep to 0.2 ms before the next 1 ms tick and a spin on the clock to the tick), for
``duration`` seconds of wall time, and reports:

- ``missed_ticks`` of ``ticks``: ticks that had already passed when the wait for them began
  (the cycle and the physics step overran the period); the loop then waits for the next;
- ``tick_lateness_*_us``: how long after its tick each wait returned (the pacing clock's own
  accuracy: sleep slack the spin did not absorb, preemption), p50 / p99 / max;
- ``overruns`` (cycles over the period), the compute and whole-cycle p50 / p99 / max, the
  simulator's physics step per period (p50 / max, us) and the fused cycle's counters;
- ``periods_over_by_cycle_and_step``: periods whose cycle and physics step together took
  more than the period, and ``periods_over_mostly_physics_step`` of them where the physics
  step took the larger share (the simulator's time, which hardware does not spend).

The simulator's physics step (MuJoCo, ~160-260 us a period, spikes of a few ms) runs inside
the period there, so that run is stricter than hardware, where the plant takes none of the
period. :func:`run` therefore reports it beside a replay (``plant="replay"``): the readings
of a free-running run of the same length replayed one per period with no physics step
(:class:`rppm_opt.runtime.machines.replay.ReplayMachine`), so the period holds only the
loop's own cycle (read, compute, write, log) as on hardware.

It takes three times ``duration`` seconds and more, so ``rppm-opt bench`` runs it only when
asked (``--only paced``). One run directly: ``python benchmarks/bench_paced.py [seconds]
[--c] [--fifo] [--spin=S] [--replay]`` (``--c``: the cycle as generated C; ``--fifo``:
SCHED_FIFO priority 50 where the OS allows it, as a lab machine runs its loop;
``--spin=0.001``: spin the whole wait instead of sleeping, as a loop on a dedicated core
does; ``--replay``: the readings of a free-running run replayed with no physics step, so
the period holds only the loop's own cycle, as on hardware).
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

import rppm_opt as ro
from rppm_opt.planning.trajectory import ThesisTrajectory, start_pose
from rppm_opt.runtime.control.pid import PIDController
from rppm_opt.runtime.loop import ControlLoop
from rppm_opt.runtime.machines.replay import ReplayMachine
from rppm_opt.runtime.machines.sim.machine import SimulatedMachine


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


def paced_run(
    duration: float = 60.0,
    fused: bool = True,
    cycle_backend: str = "casadi",
    fifo_priority: int | None = None,
    spin_s: float = 2e-4,
    plant: str = "sim",
) -> dict:
    """Missed ticks and cycle times of a paced run (see the module docstring).

    Args:
        duration: wall-clock seconds at 1 kHz.
        fused, cycle_backend: the loop's cycle (:class:`~rppm_opt.runtime.loop.ControlLoop`).
        fifo_priority: run under SCHED_FIFO at this priority where the OS allows it
            (``scheduling`` in the figures says what was used); None: the default policy.
        spin_s: how long before each tick the sleep ends and the spin on the clock begins
            (``ControlLoop(paced_spin_s=...)``; the period: never sleep).
        plant: ``"sim"`` (the simulator's physics step inside the period) or ``"replay"``
            (the readings of a free-running run of the same length replayed, no physics
            step: the loop's own share of the period, as on hardware).
    """
    robot = ro.RPPM.preset("6bar")
    start = start_pose(robot)
    cycles = round(duration / 1e-3) + 1
    if plant == "replay":  # the readings of a free-running run, no physics step
        recorded = ControlLoop(
            robot, SimulatedMachine(robot, start, seed=0), PIDController(),
            ThesisTrajectory(start), duration=duration, overrun_burst=None, start_guess=start,
            fused=fused, cycle_backend=cycle_backend,
        ).run()  # fmt: skip
        machine = ReplayMachine.from_log(recorded, realtime=True)
    else:
        machine = _TimedMachine(robot, start, seed=0, capacity=cycles)
        machine.realtime = True  # pace against the wall clock, as on hardware
    loop = ControlLoop(
        robot, machine, PIDController(), ThesisTrajectory(start), duration=duration,
        overrun_burst=None, start_guess=start, fused=fused, cycle_backend=cycle_backend,
        paced_spin_s=spin_s,
    )  # fmt: skip
    previous = None if fifo_priority is None else _fifo(fifo_priority)
    try:
        s = loop.run().summary
    finally:
        if previous is not None:
            os.sched_setscheduler(0, previous[0], previous[1])
    c, tot, late = s["cycle_compute_us"], s["cycle_total_us"], s["tick_lateness_us"]
    timed = isinstance(machine, _TimedMachine)  # the replay has no physics step
    adv = machine.advance_s[: min(machine.advances, cycles)] * 1e6 if timed else np.zeros(0)
    cyc = loop.cycle
    # where the period went in the periods that overran it: the loop's own cycle, or the
    # simulator's physics step (on hardware the plant takes no time of the period)
    cycle_us = loop.log.data[: loop.log.rows, loop.log.index["cycle_us"]]
    n = min(adv.size, cycle_us.size)
    over = cycle_us[:n] + adv[:n] > 1e3
    by_physics = over & (adv[:n] > cycle_us[:n])
    return {
        "cycle_kind": s["cycle"],
        "scheduling": "default" if previous is None else f"SCHED_FIFO {fifo_priority}",
        "spin_us": spin_s * 1e6,
        "plant": plant,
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
        "periods_over_by_cycle_and_step": int(over.sum()),
        "periods_over_mostly_physics_step": int(by_physics.sum()),
        "flagged_cycles": None if cyc is None else cyc.flagged,
    }


#: The paced runs of :func:`run`: name, plant, spin (s before the tick; 1e-3: never sleep).
VARIANTS = (("sim", "sim", 2e-4), ("sim_spin", "sim", 1e-3), ("replay_spin", "replay", 1e-3))


def run(duration: float = 60.0) -> dict:
    """The paced runs of :data:`VARIANTS`, ``duration`` s each, side by side: the simulator's
    physics step inside the period, sleeping to 0.2 ms before each tick (``sim.*``) or
    spinning the whole wait as a loop on a dedicated core does (``sim_spin.*``), and the
    recorded readings replayed without a physics step, spinning (``replay_spin.*``: the
    loop's own share of the period, as on hardware)."""
    out = {}
    for name, plant, spin in VARIANTS:
        figures = paced_run(duration, plant=plant, spin_s=spin)
        out.update({f"{name}.{k}": v for k, v in figures.items()})
    return out


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    fifo = 50 if "--fifo" in sys.argv else None
    c = "c" if "--c" in sys.argv else "casadi"
    spin = next((float(a.split("=", 1)[1]) for a in sys.argv if a.startswith("--spin=")), 2e-4)
    plant = "replay" if "--replay" in sys.argv else "sim"
    seconds = float(args[0]) if args else 60.0
    print(
        json.dumps(
            paced_run(seconds, cycle_backend=c, fifo_priority=fifo, spin_s=spin, plant=plant),
            indent=2,
        )
    )
