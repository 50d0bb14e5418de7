"""Benchmark of the hybrid controller: the distribution solver measured inside the loop.

``run()`` simulates

- the 8-bar with all six joints actuated along the thesis trajectory (the first 10 s: the
  pause and the start of the first line) holding a constant external load (20 N along x,
  0.5 N m), once per distribution method (``minmax``, ``qp``, ``pinv``);
- the thesis's hybrid experiment layout (6-bar, s1 e1 s2 e2) with zero desired force,

and reports per run (one run each, no best-of): the per-cycle solve time of the distribution
(p50/p99 from the controller's log; in the fused cycle a warm facet hit is part of the cycle
function and logs the controller's part of the cycle), the hybrid controller's own time,
the cycle's compute time (everything but the machine's own read and write; p50, p99,
p99.9, max), the whole cycle's p99 and the overruns of the 1 ms period, the peak joint
torque and the min-max / pseudo-inverse peak ratio, and the largest per-cycle change of
the distribution's torques. The min-max and the thesis hybrid also run with the Python
cycle (``fused=False``, suffix ``_python``), and the min-max with the fused cycle as
generated C (suffix ``_c``; in-process without a C compiler): the before/after ratios of
the compute p50 / p99 / p99.9 and the whole cycle's p99 are ``*_python_to_fused_*`` and
``8bar_load_minmax_python_to_fused_c_*``.

Run it directly: ``python benchmarks/bench_hybrid.py [--quick]``.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

import rppm_opt as ro
from rppm_opt.runtime import simulate
from rppm_opt.runtime.control.hybrid import HybridController
from rppm_opt.runtime.control.wrench_profile import WrenchProfile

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
        "cycle_kind": s["cycle"],
        "compute_p50_us": s["cycle_compute_us"]["p50"],
        "compute_p99_us": s["cycle_compute_us"]["p99"],
        "compute_p99.9_us": s["cycle_compute_us"]["p99.9"],
        "compute_max_us": s["cycle_compute_us"]["max"],
        "cycle_p50_us": s["cycle_total_us"]["p50"],
        "cycle_p99_us": s["cycle_total_us"]["p99"],
        "cycle_p99.9_us": s["cycle_total_us"]["p99.9"],
        "cycle_max_us": s["cycle_total_us"]["max"],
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


def run(duration: float = 10.0) -> dict:
    """Figures of every configuration (see the module docstring), one run each."""
    eight = ro.RPPM.thesis()
    six = ro.RPPM(mechanism="6bar", actuated=("s1", "e1", "s2", "e2"))

    def loaded(m):
        return lambda: HybridController(
            wrench=WrenchProfile.hold(LOAD), method=m, force_space="internal"
        )

    load = {"external_wrench": LOAD}
    configs = {f"8bar_load_{m}": (eight, loaded(m), load) for m in ("minmax", "qp", "pinv")}
    configs["8bar_load_minmax_python"] = (eight, loaded("minmax"), {**load, "fused": False})
    configs["8bar_load_minmax_c"] = (eight, loaded("minmax"), {**load, "cycle_backend": "c"})
    configs["6bar_thesis_hybrid"] = (six, HybridController, {})
    configs["6bar_thesis_hybrid_python"] = (six, HybridController, {"fused": False})
    out: dict = {}
    for name, (robot, make, kw) in configs.items():
        out[name] = _one(robot, make(), duration, **kw)
    mm, pv = out["8bar_load_minmax"], out["8bar_load_pinv"]
    out["minmax_to_pinv_peak_joint_torque"] = (
        mm["peak_joint_torque_nm"] / pv["peak_joint_torque_nm"]
    )
    out["minmax_to_pinv_peak_tau_des"] = mm["peak_tau_des_nm"] / pv["peak_tau_des_nm"]
    for name in ("8bar_load_minmax", "6bar_thesis_hybrid"):
        for fig in ("compute_p50_us", "compute_p99_us", "compute_p99.9_us", "cycle_p99_us"):
            key = fig.removesuffix("_us")
            out[f"{name}_python_to_fused_{key}"] = out[f"{name}_python"][fig] / out[name][fig]
    mc = out["8bar_load_minmax_c"]
    for fig in ("compute_p50_us", "compute_p99_us", "compute_p99.9_us", "cycle_p99_us"):
        key = fig.removesuffix("_us")
        out[f"8bar_load_minmax_python_to_fused_c_{key}"] = (
            out["8bar_load_minmax_python"][fig] / mc[fig]
        )
    return out


if __name__ == "__main__":
    quick = "--quick" in sys.argv
    print(json.dumps(run(duration=3.0 if quick else 10.0), indent=2))
