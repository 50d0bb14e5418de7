"""Benchmark of the hybrid controller: the distribution solver measured inside the loop.

``run()`` simulates

- the 8-bar with all six joints actuated along the thesis trajectory (the first 10 s: the
  pause and the start of the first line) holding a constant external load (20 N along x,
  0.5 N m), once per distribution method (``minmax``, ``qp``, ``pinv``);
- the thesis's hybrid experiment layout (6-bar, s1 e1 s2 e2) with zero desired force,

and reports per run: the per-cycle solve time of the warm-started solver (p50/p99, from the
controller's log), the hybrid controller's own time, the whole cycle's compute time
(read -> FDS -> IDS -> distribution -> controller -> write -> log; p50/p99, overruns of the
1 ms period), the peak joint torque and the min-max / pseudo-inverse peak ratio, and the
largest per-cycle change of the distribution's torques. The box is shared, so each figure
is the least disturbed of ``repeat`` runs (by cycle p99).

Run it directly: ``python benchmarks/bench_hybrid.py [--quick]``.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

import rppm_opt as ro
from rppm_opt.runtime import simulate
from rppm_opt.runtime.hybrid import HybridController
from rppm_opt.runtime.wrench_profile import WrenchProfile

LOAD = np.array([20.0, 0.0, 0.5])


def _one(robot, ctrl, duration, **kw) -> dict:
    t0 = time.perf_counter()
    run_ = simulate(robot, ctrl, "thesis", duration=duration, overrun_burst=None, **kw)
    wall = time.perf_counter() - t0
    s = run_.summary
    own = run_.log.hybrid_us.dropna().to_numpy()
    return {
        "stop_reason": s["stop_reason"],
        "dist_solve_p50_us": s["dist_solve_us"]["p50"],
        "dist_solve_p99_us": s["dist_solve_us"]["p99"],
        "cycle_p50_us": s["cycle_compute_us"]["p50"],
        "cycle_p99_us": s["cycle_compute_us"]["p99"],
        "cycle_max_us": s["cycle_compute_us"]["max"],
        "overruns": s["overruns"],
        "cycles": s["cycles"],
        "peak_joint_torque_nm": s["max_torque_nm"],
        "peak_tau_des_nm": s["peak_tau_des_nm"],
        "peak_tau_pinv_nm": s["peak_tau_pinv_nm"],
        "max_tau_des_step_nm": s["max_tau_des_step_nm"],
        "max_joint_error_rad": s["max_joint_error_rad"],
        "max_wrist_force_n": s["max_wrist_force_n"],
        "controller_p50_us": float(np.percentile(own, 50)),
        "controller_p99_us": float(np.percentile(own, 99)),
        "wall_s_per_sim_s": wall / duration,
    }


def run(duration: float = 10.0, repeat: int = 2) -> dict:
    """Figures of every configuration (see the module docstring), best of ``repeat``."""
    eight = ro.RPPM.thesis()
    six = ro.RPPM(mechanism="6bar", actuated=("s1", "e1", "s2", "e2"))
    configs = {
        f"8bar_load_{m}": (
            eight,
            lambda m=m: HybridController(
                wrench=WrenchProfile.hold(LOAD), method=m, force_space="internal"
            ),
            {"external_wrench": LOAD},
        )
        for m in ("minmax", "qp", "pinv")
    }
    configs["6bar_thesis_hybrid"] = (six, HybridController, {})
    out: dict = {}
    for name, (robot, make, kw) in configs.items():
        best = None
        for _ in range(repeat):
            r = _one(robot, make(), duration, **kw)
            if best is None or r["cycle_p99_us"] < best["cycle_p99_us"]:
                best = r
        out[name] = best
    mm, pv = out["8bar_load_minmax"], out["8bar_load_pinv"]
    out["minmax_to_pinv_peak_joint_torque"] = (
        mm["peak_joint_torque_nm"] / pv["peak_joint_torque_nm"]
    )
    out["minmax_to_pinv_peak_tau_des"] = mm["peak_tau_des_nm"] / pv["peak_tau_des_nm"]
    return out


if __name__ == "__main__":
    quick = "--quick" in sys.argv
    print(json.dumps(run(duration=3.0 if quick else 10.0, repeat=1 if quick else 2), indent=2))
