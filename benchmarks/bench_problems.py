"""Benchmarks of rppm_opt.problems: the per-cycle min-max, the other solvers, the polygons.

``run()`` measures everything in one process and returns one flat dict (``rppm-opt bench
--json`` prints it). Every timing is a distribution over calls (p50, p99, p99.9, max of the
per-call wall time); nothing keeps the best of several runs.

1. The per-cycle min-max (:class:`~rppm_opt.problems.DistributionSolver`, closed form) over
   ``cycles`` (default 10^5) control cycles of the 8-bar with all six joints actuated:
   smooth motion on loops around the thesis pose, with abrupt jumps mixed in (every
   ``jump_every`` cycles a new pose far away, and the wrench flips sign). Three layouts of
   limits: all six at 4.2 N m, one joint locked (``lo = hi = 0``), two one-sided joints
   (push only / pull only). Three variants side by side, interleaved cycle by cycle:
   ``solve_into`` (the lean per-cycle call, keys ``minmax_<layout>_*``), ``solve`` (the
   result object, ``minmax_<layout>_solve_*``) and the former path (warm facet check, else
   the general closed form; ``minmax_<layout>_before_*``), with the count of cycles per
   path. Exactness against an independent LP (``scipy.optimize.linprog`` with HiGHS,
   formulated here) on a sample of cycles, every jump included.
2. The other per-cycle back-ends (DAQP, OSQP; min-max and qp) and the thesis's p-norm
   BFGS, per call, on the smooth thesis path (``benchmarks/paths.py``), each after one
   warm-up call.
3. The exact force polygon against the LP polygon (360 directions).

Run it directly: ``python benchmarks/bench_problems.py [cycles]``.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np
from scipy.optimize import linprog

import rppm_opt as ro
from rppm_opt.problems import DistributionSolver, Status, distribute, force_polygon, polygon_lp

TAU_MAX = 4.2

#: Limits of the three layouts timed by the per-cycle min-max benchmark.
LAYOUTS = {
    "all6": ([-TAU_MAX] * 6, [TAU_MAX] * 6),
    "locked": ([-TAU_MAX] * 5 + [0.0], [TAU_MAX] * 5 + [0.0]),
    "one_sided": ([0.0] + [-TAU_MAX] * 4 + [-TAU_MAX], [TAU_MAX] * 5 + [0.0]),
}


def percentiles(samples_s: Sequence[float], prefix: str) -> dict:
    """p50, p99, p99.9 and max of per-call times (seconds in, microseconds out)."""
    us = 1e6 * np.asarray(samples_s, dtype=float)
    p50, p99, p999 = np.percentile(us, [50.0, 99.0, 99.9])
    return {
        f"{prefix}_p50_us": float(p50),
        f"{prefix}_p99_us": float(p99),
        f"{prefix}_p99.9_us": float(p999),
        f"{prefix}_max_us": float(us.max()),
    }


def _per_call(fn: Callable[[object], object], items: Sequence) -> list[float]:
    """Wall time of ``fn(item)`` for each item (after one warm-up call on the first)."""
    fn(items[0])
    out = []
    for it in items:
        t0 = time.perf_counter()
        fn(it)
        out.append(time.perf_counter() - t0)
    return out


def lp_minmax(A: np.ndarray, w: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Independent LP of the min-max problem (``inf`` when no scaled copy of w is reachable)."""
    m, n = A.shape
    c = np.zeros(n + 1)
    c[-1] = 1.0
    eye = np.eye(n)
    res = linprog(
        c,
        A_ub=np.block([[eye, -hi[:, None]], [-eye, lo[:, None]]]),
        b_ub=np.zeros(2 * n),
        A_eq=np.hstack([A, np.zeros((m, 1))]),
        b_eq=w,
        bounds=[(None, None)] * n + [(0.0, None)],
        method="highs",
        options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
    )
    if res.status == 2:
        return np.inf
    if res.status != 0:
        raise RuntimeError(f"reference LP failed: {res.message}")
    return float(res.x[-1])


def jumpy_motion(cycles: int, jump_every: int = 997, force_n: float = 20.0, seed: int = 0):
    """Wrench matrices and wrenches of smooth motion with abrupt jumps (see module docstring).

    Returns:
        ``(As (cycles, 3, 6), ws (cycles, 3), jumps)``: ``jumps`` the cycle indices at which
        the pose jumps and the wrench flips.
    """
    robot = ro.RPPM.thesis()
    rng = np.random.default_rng(seed)
    f = robot.functions.wrench_matrix.function
    poses = np.empty((cycles, 3))
    ws = np.empty((cycles, 3))
    jumps = list(range(0, cycles, jump_every))
    sign = 1.0
    for start in jumps:
        stop = min(start + jump_every, cycles)
        # a new loop centre, far from the last one (up to 6 cm and 0.3 rad away)
        while True:
            centre = np.array([0.25, 0.18, -np.pi / 12]) + rng.uniform(
                [-0.06, -0.05, -0.3], [0.06, 0.05, 0.3]
            )
            try:
                robot.wrench_matrix(ro.Pose(*centre))
                break
            except ro.RPPMError:
                continue
        t = np.arange(stop - start) / 2000.0 + rng.uniform()
        poses[start:stop, 0] = centre[0] + 0.01 * np.cos(2 * np.pi * t)
        poses[start:stop, 1] = centre[1] + 0.01 * np.sin(2 * np.pi * t)
        poses[start:stop, 2] = centre[2] + 0.05 * np.sin(4 * np.pi * t)
        sign = -sign  # the wrench flips at every jump
        ang = 2 * np.pi * (t + rng.uniform())
        ws[start:stop] = (
            sign * force_n * np.stack([np.cos(ang), np.sin(ang), 0.02 * np.sin(3 * ang)], axis=1)
        )
    As = np.empty((cycles, 3, 6))
    chunk = 2000
    fmap = f.map(chunk)
    for s in range(0, cycles, chunk):
        e = min(s + chunk, cycles)
        block = np.zeros((3, chunk))
        block[:, : e - s] = poses[s:e].T
        block[:, e - s :] = poses[s][:, None]
        a = np.asarray(fmap(block)[0]).reshape(3, 6, chunk, order="F")  # columns 6k..6k+5
        As[s:e] = np.moveaxis(a, 2, 0)[: e - s]
    if not np.isfinite(As).all():
        raise RuntimeError("a pose of the benchmark motion has no wrench matrix")
    for k in (0, cycles // 2, cycles - 1):  # the batch equals the robot's own, per pose
        if not np.allclose(As[k], robot.wrench_matrix(ro.Pose(*poses[k])), rtol=1e-12):
            raise RuntimeError("the batched wrench matrices differ from robot.wrench_matrix")
    return As, ws, jumps


#: The variants of the per-cycle min-max timed side by side (section 1).
VARIANTS = ("before", "solve", "into")


def _ok_vs_lp(status: Status, ratio: float, scale: float, s: float) -> tuple[bool, float]:
    """Whether an answer ``(status, ratio, scale)`` is the LP optimum ``s``, and its error."""
    if np.isinf(s):
        ok = status is Status.INFEASIBLE and scale == 0.0
        return ok, 0.0 if ok else np.inf
    if s <= 1.0:
        err = abs(ratio - s) / s
        return status is Status.OPTIMAL and err <= 1e-9, err
    err = abs(scale - 1.0 / s) * s
    return status is Status.INFEASIBLE and err <= 1e-9, err


def minmax_cycles(cycles: int = 100_000, jump_every: int = 997, sample: int = 400) -> dict:
    """The per-cycle min-max over ``cycles`` cycles, three layouts (module docstring).

    Three variants run side by side, interleaved cycle by cycle (so they share the
    machine's load), each with its own solver: ``into`` (the keys ``minmax_<layout>_*``),
    :meth:`~rppm_opt.problems.DistributionSolver.solve_into` into a preallocated buffer;
    ``solve`` (``minmax_<layout>_solve_*``), the call that returns a
    :class:`~rppm_opt.problems.Distribution`; ``before`` (``minmax_<layout>_before_*``),
    the former per-cycle path (warm facet check, else the general closed form over every
    facet), kept in the solver as its general path. Path counts of ``into``:
    ``minmax_<layout>_paths_<path>`` (warm, walk, full, general, zero-wrench).
    """
    As, ws, jumps = jumpy_motion(cycles, jump_every)
    out: dict = {"minmax_cycles": cycles, "minmax_jumps": len(jumps)}
    check = sorted(set(np.linspace(0, cycles - 1, sample).astype(int).tolist()) | set(jumps))
    # check the answer at a jump and at the cycle after it (the warm start's first try)
    check = sorted(set(check) | {j + 1 for j in jumps if j + 1 < cycles})
    check_set = set(check)
    clock = time.perf_counter
    for name, (lo, hi) in LAYOUTS.items():
        lo_a, hi_a = np.array(lo), np.array(hi)
        solvers = {v: DistributionSolver(6, (lo_a, hi_a)) for v in VARIANTS}
        solvers["before"]._lean = False  # the former path (see the docstring)
        before, new = solvers["before"].solve, solvers["solve"].solve
        into = solvers["into"].solve_into
        last = solvers["into"]
        times = {v: np.empty(cycles) for v in VARIANTS}
        t_b, t_s, t_i = times["before"], times["solve"], times["into"]
        results: dict = {v: {} for v in VARIANTS}
        paths: dict[str, int] = {}
        buf = np.empty(6)
        for k in range(cycles):
            A, w = As[k], ws[k]
            t0 = clock()
            rb = before(A, w)
            t1 = clock()
            rs = new(A, w)
            t2 = clock()
            ri = into(A, w, buf)
            t3 = clock()
            t_b[k], t_s[k], t_i[k] = t1 - t0, t2 - t1, t3 - t2
            paths[last.last_path] = paths.get(last.last_path, 0) + 1
            if k in check_set:
                results["before"][k] = (rb.status, rb.max_ratio, rb.scale)
                results["solve"][k] = (rs.status, rs.max_ratio, rs.scale)
                results["into"][k] = ri
        for v in VARIANTS:
            key = f"minmax_{name}" if v == "into" else f"minmax_{name}_{v}"
            out.update(percentiles(times[v], key))
            out[f"{key}_warm_hits"] = solvers[v].warm_hits
            out[f"{key}_cold_solves"] = solvers[v].cold_solves
        for p in ("warm", "walk", "full", "general", "zero-wrench"):
            out[f"minmax_{name}_paths_{p}"] = paths.get(p, 0)
        worst = {v: 0.0 for v in VARIANTS}
        wrong = {v: 0 for v in VARIANTS}
        for k in check:
            s = lp_minmax(As[k], ws[k], lo_a, hi_a)
            for v in VARIANTS:
                ok, err = _ok_vs_lp(*results[v][k], s)
                worst[v] = max(worst[v], err)
                wrong[v] += not ok
        for v in VARIANTS:
            key = f"minmax_{name}" if v == "into" else f"minmax_{name}_{v}"
            out[f"{key}_lp_checked"] = len(check)
            out[f"{key}_lp_max_rel_err"] = float(worst[v])
            out[f"{key}_lp_mismatches"] = wrong[v]
    return out


def run(
    As: Sequence[np.ndarray] | None = None,
    wrenches: Sequence[np.ndarray] | None = None,
    limits: float = TAU_MAX,
    bfgs_samples: int = 20,
    cycles: int = 100_000,
) -> dict:
    """Measure the per-cycle solvers, the BFGS reference and the polygons, side by side.

    Args:
        As: Wrench matrices along a path for section 2 (default: the 8-bar with all six
            joints on a smooth pose loop, ``benchmarks/paths.py``).
        wrenches: One wrench per matrix.
        limits: Torque limits of section 2.
        bfgs_samples: Path samples the (slow) BFGS reference is timed on.
        cycles: Cycles of the per-cycle min-max benchmark (section 1).

    Returns:
        Flat dict of per-call time percentiles (``*_us``), torque ratios, LP checks and
        whether the targets are met.
    """
    out = minmax_cycles(cycles)
    if As is None:
        from paths import thesis_path  # benchmarks/paths.py: the 8-bar on a pose loop

        _, As, wrenches = thesis_path()
    As, wrenches = list(As), list(wrenches)
    n = As[0].shape[1]
    out.update({"path_cycles": len(As), "joints": n})
    pairs = list(zip(As, wrenches, strict=True))

    for method, backend in (("minmax", "zonotope"), ("minmax", "daqp"), ("minmax", "osqp"),
                            ("qp", "daqp"), ("qp", "osqp")):  # fmt: skip
        solver = DistributionSolver(n, limits, method, backend)
        res = []
        times = _per_call(lambda p, s=solver, r=res: r.append(s.solve(*p)), pairs)
        out.update(percentiles(times, f"{method}_{backend}"))
        out[f"{method}_{backend}_max_ratio"] = max(r.max_ratio for r in res[1:])

    idx = np.linspace(0, len(As) - 1, bfgs_samples).astype(int)
    sub = [pairs[i] for i in idx]
    bfgs = []
    times = _per_call(lambda p: bfgs.append(distribute(p[0], p[1], limits, "pnorm_bfgs")), sub)
    out.update(percentiles(times, "pnorm_bfgs"))
    out["pnorm_bfgs_max_ratio"] = max(r.max_ratio for r in bfgs[1:])
    out["pinv_max_ratio"] = max(distribute(A, w, limits, "pinv").max_ratio for A, w in sub)
    out["minmax_max_ratio_bfgs_samples"] = max(distribute(A, w, limits).max_ratio for A, w in sub)
    out["minmax_not_above_bfgs"] = bool(
        out["minmax_max_ratio_bfgs_samples"] <= out["pnorm_bfgs_max_ratio"] * (1 + 1e-12)
    )
    out["speedup_minmax_vs_bfgs_p50"] = out["pnorm_bfgs_p50_us"] / out["minmax_zonotope_p50_us"]

    A = As[0]
    t_exact = _per_call(lambda _: force_polygon(A, limits), range(40))
    t_lp = _per_call(lambda _: polygon_lp(A, limits, n=360), range(2))
    poly, lp = force_polygon(A, limits), polygon_lp(A, limits, n=360)
    out["polygon_exact_p50_ms"] = 1e3 * float(np.median(t_exact))
    out["polygon_exact_max_ms"] = 1e3 * float(np.max(t_exact))
    out["polygon_lp_p50_ms"] = 1e3 * float(np.median(t_lp))
    out["polygon_vertices"] = len(poly)
    out["polygon_max_rel_diff"] = float(
        np.max(np.abs(poly.radius(lp.angles) - lp.radii) / lp.radii)
    )
    out["speedup_polygon_exact_vs_lp_p50"] = out["polygon_lp_p50_ms"] / out["polygon_exact_p50_ms"]
    exact = all(out[f"minmax_{k}{v}_lp_mismatches"] == 0 for k in LAYOUTS for v in ("", "_solve"))
    fast = all(
        out[f"minmax_{k}_p50_us"] <= 10.0 and out[f"minmax_{k}_p99.9_us"] <= 50.0 for k in LAYOUTS
    )
    out["minmax_exact_vs_lp"] = exact
    # p50 <= 10 us, p99.9 <= 50 us (quiet machine), on solve_into
    out["minmax_timing_targets_met"] = fast
    out["minmax_solve_timing_targets_met"] = all(
        out[f"minmax_{k}_solve_p50_us"] <= 10.0 and out[f"minmax_{k}_solve_p99.9_us"] <= 50.0
        for k in LAYOUTS
    )
    out["targets_met"] = bool(
        exact
        and fast
        and out["minmax_not_above_bfgs"]
        and out["speedup_polygon_exact_vs_lp_p50"] >= 100.0
        and out["polygon_max_rel_diff"] <= 1e-9
    )
    return out


if __name__ == "__main__":
    print(json.dumps(run(cycles=int(sys.argv[1]) if len(sys.argv) > 1 else 100_000), indent=2))
