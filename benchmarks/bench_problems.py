"""Benchmarks of rppm_opt.problems: per-cycle min-max vs the thesis's BFGS, exact vs LP polygon.

``run()`` measures everything in one process and returns one flat dict (``rppm-opt bench
--json`` prints it). The matrices are the 8-bar's with all six joints along a smooth pose
loop around the thesis pose (``benchmarks/paths.py``), the wrench a rotating planar force
of 20 N, the limits the thesis's 4.2 N m.

Run it directly: ``python benchmarks/bench_problems.py``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence

import numpy as np

from rppm_opt.problems import (
    DistributionSolver,
    distribute,
    force_polygon,
    polygon_lp,
)

TAU_MAX = 4.2


def _best_of(fn: Callable[[], object], repeat: int) -> float:
    """Smallest wall time of ``repeat`` calls, seconds (the least disturbed by other load)."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run(
    As: Sequence[np.ndarray] | None = None,
    wrenches: Sequence[np.ndarray] | None = None,
    limits: float = TAU_MAX,
    bfgs_samples: int = 20,
    repeat: int = 5,
) -> dict:
    """Measure the per-cycle solvers, the BFGS reference and the polygons, side by side.

    Args:
        As: Wrench matrices along a path (default: the 8-bar with all six joints on a
            smooth pose loop, ``benchmarks/paths.py``).
        wrenches: One wrench per matrix.
        limits: Torque limits.
        bfgs_samples: Path samples the (slow) BFGS reference is timed on.
        repeat: Repetitions of each timing (the best is kept).

    Returns:
        Flat dict of timings (``*_us``, ``*_ms``), torque ratios and speed-ups.
    """
    if As is None:
        from paths import thesis_path  # benchmarks/paths.py: the 8-bar on a pose loop

        _, As, wrenches = thesis_path()
    As, wrenches = list(As), list(wrenches)
    n = As[0].shape[1]
    out: dict = {"cycles": len(As), "joints": n}

    def cycle(method: str, backend: str | None) -> tuple[float, float]:
        solver = DistributionSolver(n, limits, method, backend)
        solver.solve(As[0], wrenches[0])
        t = _best_of(
            lambda: [solver.solve(A, w) for A, w in zip(As, wrenches, strict=True)], repeat
        )
        worst = max(solver.solve(A, w).max_ratio for A, w in zip(As, wrenches, strict=True))
        return 1e6 * t / len(As), worst

    for method, backend in (("minmax", "zonotope"), ("minmax", "daqp"), ("minmax", "osqp"),
                            ("qp", "daqp"), ("qp", "osqp")):  # fmt: skip
        us, worst = cycle(method, backend)
        out[f"{method}_{backend}_cycle_us"] = us
        out[f"{method}_{backend}_max_ratio"] = worst
    out["minmax_cycle_us"] = out["minmax_zonotope_cycle_us"]
    out["qp_cycle_us"] = out["qp_daqp_cycle_us"]

    idx = np.linspace(0, len(As) - 1, bfgs_samples).astype(int)
    sub = [(As[i], wrenches[i]) for i in idx]
    t = _best_of(
        lambda: [distribute(A, w, limits, "pnorm_bfgs") for A, w in sub], max(1, repeat // 2)
    )
    out["pnorm_bfgs_us"] = 1e6 * t / len(sub)
    out["pnorm_bfgs_max_ratio"] = max(
        distribute(A, w, limits, "pnorm_bfgs").max_ratio for A, w in sub
    )
    out["pinv_max_ratio"] = max(distribute(A, w, limits, "pinv").max_ratio for A, w in sub)
    out["minmax_max_ratio_bfgs_samples"] = max(distribute(A, w, limits).max_ratio for A, w in sub)
    out["minmax_max_ratio"] = out["minmax_zonotope_max_ratio"]
    out["minmax_max_torque_nm"] = limits * out["minmax_max_ratio_bfgs_samples"]
    out["pnorm_bfgs_max_torque_nm"] = limits * out["pnorm_bfgs_max_ratio"]
    out["pinv_max_torque_nm"] = limits * out["pinv_max_ratio"]
    out["minmax_not_above_bfgs"] = bool(
        out["minmax_max_ratio_bfgs_samples"] <= out["pnorm_bfgs_max_ratio"] * (1 + 1e-12)
    )
    out["speedup_minmax_vs_bfgs"] = out["pnorm_bfgs_us"] / out["minmax_cycle_us"]

    A = As[0]
    t_exact = _best_of(lambda: force_polygon(A, limits), repeat * 4)
    t_lp = _best_of(lambda: polygon_lp(A, limits, n=360), 1)
    poly, lp = force_polygon(A, limits), polygon_lp(A, limits, n=360)
    out["polygon_exact_ms"] = 1e3 * t_exact
    out["polygon_lp_ms"] = 1e3 * t_lp
    out["polygon_vertices"] = len(poly)
    out["polygon_max_rel_diff"] = float(
        np.max(np.abs(poly.radius(lp.angles) - lp.radii) / lp.radii)
    )
    out["speedup_polygon_exact_vs_lp"] = t_lp / t_exact
    out["targets_met"] = bool(
        out["speedup_minmax_vs_bfgs"] >= 100.0
        and out["minmax_not_above_bfgs"]
        and out["speedup_polygon_exact_vs_lp"] >= 100.0
        and out["polygon_max_rel_diff"] <= 1e-9
    )
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
