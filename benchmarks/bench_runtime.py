"""Benchmark of the control cycle: the Python cycle, the fused cycle and its generated C.

``run()`` simulates, along the thesis trajectory (the first ``duration`` seconds: the pause
and the start of the first line), two controllers:

- ``pid``: the thesis PID on its experiment layout (6-bar, e1 s2 e2);
- ``hybrid_minmax``: the hybrid controller with the min-max distribution in the loop, on the
  8-bar with all six joints actuated, holding a constant external load (20 N along x,
  0.5 N m; force integral on the internal force);

each with three cycles: ``python`` (step by step, ``fused=False``: before), ``fused`` (one
CasADi function evaluated in-process: after) and ``fused_c`` (the same function as compiled
C; skipped without a C compiler). Each is one run (no best-of), reporting per cycle:

- ``compute``: everything but the machine's own read and write (FDS, IDS, controller,
  distribution, safety checks, logging), p50 / p99 / p99.9 / max, us;
- ``cycle``: the whole cycle including the simulated machine's read and write (its sensor
  emulation), p50 / p99 / p99.9 / max, us; ``read`` and ``write`` p50 / p99;
- the overruns of the 1 ms period; for the fused cycles the cycles a flag sent through the
  checks in Python, that continued the tracker, took the exact FDS fallback, or computed
  their desired values instead of looking them up (``fused_*_cycles``);

then the before/after ratios side by side, and the generated cycle timed alone by the
stand-alone C harness (``rppm_opt.runtime.cycle.codegen.write_harness``) over 10^5 evaluations.
Targets (quiet machine): compute p99 <= 100 us, cycle p99 <= 300 us.

Run it directly: ``python benchmarks/bench_runtime.py [--quick]``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import rppm_opt as ro
from rppm_opt.planning.trajectory import ThesisTrajectory, start_pose
from rppm_opt.runtime import simulate
from rppm_opt.runtime.control.hybrid import HybridController
from rppm_opt.runtime.control.pid import PIDController
from rppm_opt.runtime.control.wrench_profile import WrenchProfile
from rppm_opt.runtime.cycle import codegen
from rppm_opt.runtime.loop import ControlLoop
from rppm_opt.runtime.machines.sim.machine import SimulatedMachine

LOAD = np.array([20.0, 0.0, 0.5])
VARIANTS = {
    "python": {"fused": False},
    "fused": {"fused": True, "cycle_backend": "casadi"},
    "fused_c": {"fused": True, "cycle_backend": "c"},
}


def configs() -> dict:
    """``name: (robot, make_controller, simulate keywords)``."""
    return {
        "pid": (ro.RPPM.preset("6bar"), PIDController, {}),
        "hybrid_minmax": (
            ro.RPPM.thesis(),
            lambda: HybridController(wrench=WrenchProfile.hold(LOAD), force_space="internal"),
            {"external_wrench": LOAD},
        ),
    }


def _one(robot, ctrl, duration: float, **kw) -> dict:
    t0 = time.perf_counter()
    s = simulate(robot, ctrl, "thesis", duration=duration, overrun_burst=None, **kw).summary
    wall = time.perf_counter() - t0
    c, tot = s["cycle_compute_us"], s["cycle_total_us"]
    r, w = s["machine_read_us"], s["machine_write_us"]
    return {
        "cycle_kind": s["cycle"],
        "stop_reason": s["stop_reason"],
        "compute_p50_us": c["p50"],
        "compute_p99_us": c["p99"],
        "compute_p99.9_us": c["p99.9"],
        "compute_max_us": c["max"],
        "cycle_p50_us": tot["p50"],
        "cycle_p99_us": tot["p99"],
        "cycle_p99.9_us": tot["p99.9"],
        "cycle_max_us": tot["max"],
        "read_p50_us": r["p50"],
        "read_p99_us": r["p99"],
        "write_p50_us": w["p50"],
        "write_p99_us": w["p99"],
        "overruns": s["overruns"],
        "cycles": s["cycles"],
        **{f"fused_{k}_cycles": v for k, v in s.get("fused_cycle", {}).items()},
        "wall_s_per_sim_s": wall / duration,
    }


def harness(robot, make, kw: dict, cycles: int = 100_000) -> dict:
    """The generated cycle timed alone by the C harness (no Python), on one recorded cycle."""
    if codegen.compiler() is None:
        return {"skipped": "no C compiler"}
    captured = {}

    class Spy(ControlLoop):
        def _prepare(self):
            super()._prepare()
            captured["inputs"] = {k: v.copy() for k, v in self.cycle.f.inputs.items()}
            captured["function"] = self.cycle.symbolic.cycle

    start = start_pose(robot)
    machine = SimulatedMachine(robot, start, seed=0, **kw)
    traj = ThesisTrajectory(start, planar=robot.mechanism != "5bar")
    Spy(robot, machine, make(), traj, duration=0.01, start_guess=start).run()
    with tempfile.TemporaryDirectory() as tmp:
        codegen.write_harness(captured["function"], captured["inputs"], Path(tmp))
        subprocess.run(["make", "-s", "cycle_harness"], cwd=tmp, check=True, timeout=600)
        out = (
            subprocess.run(
                ["./cycle_harness", str(cycles)],
                cwd=tmp,
                check=True,
                capture_output=True,
                text=True,
            )
            .stdout.splitlines()[-1]
            .split()
        )
    figures = dict(zip(out[3::2], map(float, out[4::2]), strict=True))
    return {f"{k}_us": v for k, v in figures.items()}


def run(duration: float = 12.0) -> dict:
    """Every controller with every cycle variant (see the module docstring)."""
    out: dict = {}
    have_cc = codegen.compiler() is not None
    for name, (robot, make, kw) in configs().items():
        for variant, opts in VARIANTS.items():
            if variant == "fused_c" and not have_cc:
                out[f"{name}.{variant}.skipped"] = "no C compiler"
                continue
            for k, v in _one(robot, make(), duration, **opts, **kw).items():
                out[f"{name}.{variant}.{k}"] = v
        for fig in (
            "compute_p50_us", "compute_p99_us", "compute_p99.9_us", "compute_max_us",
            "cycle_p50_us", "cycle_p99_us",
        ):  # fmt: skip
            before = out[f"{name}.python.{fig}"]
            out[f"{name}.python_to_fused.{fig}"] = before / out[f"{name}.fused.{fig}"]
            if have_cc:
                out[f"{name}.python_to_fused_c.{fig}"] = before / out[f"{name}.fused_c.{fig}"]
        for k, v in harness(robot, make, kw).items():
            out[f"{name}.c_harness.{k}"] = v
    return out


if __name__ == "__main__":
    quick = "--quick" in sys.argv
    print(json.dumps(run(duration=3.0 if quick else 12.0), indent=2))
