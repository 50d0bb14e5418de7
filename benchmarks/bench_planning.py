"""Benchmarks of the motion planners: TOPP by reachability and SOCP against toppra, moves, jerk.

``run()`` measures everything in one process and returns one flat dict (``rppm-opt bench
--only planning --json`` prints it):

- ``topp_ms``: Clarabel's solve of the time-optimal SOCP at ``grid`` intervals on the one
  problem both solvers take as it is (``PEER_POSES``: a C2 spline through five poses around
  the 6-bar's start pose, no breakpoints or reversals; 6-bar e1 s2 e2, thesis masses,
  ideal drives, ``tau`` within 4.2 N m); ``topp_build_ms`` the assembly of its matrices;
- ``topp_toppra_ms``: toppra (reachability analysis, seidel LPs) on the same problem and
  grid: the task-space dynamics as a ``SecondOrderConstraint`` with the zonotope facets;
- ``topp_duration_s``, ``toppra_duration_s`` and their relative difference (both raw
  solutions on the grid; ``benchmarks/planning_convergence.py`` checks each between its
  grid points and converges them in N);
- ``topp_{ra,socp,toppra}_N{200,1000}_ms`` (p50 / p99 / max): the reachability TOPP on the
  facets (``solve_topp_ra``, from the path's dynamics; ``topp_ra_from_path_*`` with them
  computed from the path; ``topp_ra_torques_*`` with the torques distributed), the SOCP
  (build and solve; ``topp_socp_solve_*`` Clarabel's solve alone) and toppra, side by
  side on the same problem and grid, their durations, the reachability's speed-ups and its
  difference from the SOCP, and each profile's worst torque ratio resampled at 10 instants
  per interval with the path's dynamics evaluated afresh (``resampled_ratio``);
- the point-to-point move, cold and warm (``move_*``, ``benchmarks/moves.py``) and the
  jerk-limited planner (``jerk_*``, ``benchmarks/jerk.py``).

Run it directly: ``python benchmarks/bench_planning.py``.
"""

from __future__ import annotations

import json
import time

import numpy as np

import rppm_opt as ro
from rppm_opt.planning.drive_limits import _dynamics, _plan_limits, min_max_ratio
from rppm_opt.planning.path import Path
from rppm_opt.planning.time_optimal import path_dynamics
from rppm_opt.planning.toppra_peer import toppra_parametrisation
from rppm_opt.problems.kernels import backend
from rppm_opt.problems.reachability import solve_topp_ra
from rppm_opt.problems.topp import solve_topp

#: The peer comparison's path: a C2 spline through these poses (6-bar, m and rad); the same
#: in ``benchmarks/planning_convergence.py``.
PEER_POSES = [(0.27, 0.20, 0.0), (0.31, 0.24, 0.1), (0.34, 0.21, 0.0), (0.30, 0.18, -0.1),
              (0.27, 0.22, 0.05)]  # fmt: skip


def _best_of(fn, repeat: int) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _timed(fn, repeat: int) -> tuple[dict, object]:
    """p50 / p99 / max wall time (ms) of ``repeat`` calls, and the last result."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    ms = 1e3 * np.asarray(times)
    return {"p50": float(np.percentile(ms, 50)), "p99": float(np.percentile(ms, 99)),
            "max": float(ms.max())}, out  # fmt: skip


def resampled_ratio(robot, path, s, b, per: int = 10) -> float:
    """Worst min-max torque ratio of a profile ``b = sdot^2`` on grid ``s`` between and at
    its grid points, found independently of every planner: ``per`` samples inside each
    interval (``b`` linear in ``s`` there, ``sddot`` constant), the path's dynamics
    evaluated afresh at each sample and the ratio as the wrench zonotope's gauge
    (closed form, checked against HiGHS LPs in tests/problems)."""
    lam = (np.arange(per + 1) / per)[None, :]
    ss = (s[:-1, None] + lam * np.diff(s)[:, None]).ravel()
    a = np.diff(b) / (2 * np.diff(s))
    bb = (b[:-1, None] + lam * np.diff(b)[:, None]).ravel()
    aa = np.repeat(a, per + 1)
    pd = path_dynamics(robot, path, np.unique(ss))
    order = np.searchsorted(pd.s, ss)
    w = pd.m[order] * aa[:, None] + pd.c[order] * bb[:, None] + pd.g[order]
    lim = _plan_limits(robot, 4.2, _dynamics(robot), False)[0]
    ratio, _, _ = min_max_ratio(pd.A[order], w, lim)
    return float(np.max(ratio))


def topp_figures(robot, path, grid: int, repeat: int = 20) -> dict:
    """Reachability TOPP, the SOCP and toppra on one problem and grid, side by side."""
    s = path.grid(grid)
    lim = _plan_limits(robot, 4.2, _dynamics(robot), False)[0]
    pd = path_dynamics(robot, path, s)
    solve_topp_ra(pd, lim)  # numba's kernels loaded once per process
    ra_t, ra = _timed(lambda: solve_topp_ra(pd, lim, torques=False), repeat)
    ra_tau_t, _ = _timed(lambda: solve_topp_ra(pd, lim), max(repeat // 4, 3))
    # from the path itself: its dynamics on the grid (CasADi maps, the wrench matrices pose
    # by pose), then the profile, as toppra's time includes its constraints' evaluation
    ra_path_t, _ = _timed(
        lambda: solve_topp_ra(path_dynamics(robot, path, s), lim, torques=False), 5
    )
    socp_t, socp = _timed(lambda: solve_topp(pd, lim), max(repeat // 4, 3))
    socp_solve = 1e3 * socp.stats.solve_time
    tp_t, (dur_tp, sd_tp) = _timed(
        lambda: toppra_parametrisation(robot, path, s, friction=False), 3
    )
    n = f"N{grid}"
    return {
        f"topp_ra_{n}_ms": ra_t,
        f"topp_ra_torques_{n}_ms": ra_tau_t,
        f"topp_ra_from_path_{n}_ms": ra_path_t,
        f"topp_ra_from_path_vs_toppra_speedup_{n}": tp_t["p50"] / ra_path_t["p50"],
        f"topp_socp_{n}_ms": socp_t,
        f"topp_socp_solve_{n}_ms": socp_solve,
        f"topp_toppra_{n}_ms": tp_t,
        f"topp_ra_vs_toppra_speedup_{n}": tp_t["p50"] / ra_t["p50"],
        f"topp_ra_vs_socp_speedup_{n}": socp_t["p50"] / ra_t["p50"],
        f"topp_ra_duration_{n}_s": ra.duration,
        f"topp_socp_duration_{n}_s": socp.duration,
        f"topp_toppra_duration_{n}_s": dur_tp,
        f"topp_ra_vs_socp_rel_diff_{n}": abs(ra.duration / socp.duration - 1.0),
        f"topp_ra_worst_ratio_resampled_{n}": resampled_ratio(robot, path, s, ra.b),
        f"topp_socp_worst_ratio_resampled_{n}": resampled_ratio(robot, path, s, socp.b),
        f"topp_toppra_worst_ratio_resampled_{n}": resampled_ratio(robot, path, s, sd_tp**2),
        f"topp_kernels_{n}": backend(),
    }


def run(preset: str = "6bar", grid: int = 200, repeat: int = 3) -> dict:
    """Measure the planners side by side (see the module docstring)."""
    robot = ro.RPPM.preset(preset)
    path = Path.waypoints(PEER_POSES)  # no breakpoints: toppra's path is this one
    s = path.grid(grid)
    pd = path_dynamics(robot, path, s)
    lim = _plan_limits(robot, 4.2, _dynamics(robot), False)[0]
    _, res = _best_of(lambda: solve_topp(pd, lim), 1)
    t_topp = min(solve_topp(pd, lim).stats.solve_time for _ in range(repeat))
    t_build = res.stats.build_time
    t_toppra, (dur_toppra, _) = _best_of(
        lambda: toppra_parametrisation(robot, path, s, friction=False), 1
    )
    out = {
        "topp_ms": 1e3 * t_topp,
        "topp_build_ms": 1e3 * t_build,
        "topp_toppra_ms": 1e3 * t_toppra,
        "topp_duration_s": res.duration,
        "toppra_duration_s": dur_toppra,
        "topp_vs_toppra_rel_diff": abs(res.duration / dur_toppra - 1.0),
        "topp_grid_points": int(s.size),
    }
    for n in (200, 1000):
        out.update(topp_figures(robot, path, n))
    out["topp_targets_met"] = bool(
        all(out[f"topp_ra_vs_toppra_speedup_N{n}"] >= 50 for n in (200, 1000))
        and all(out[f"topp_ra_vs_socp_rel_diff_N{n}"] <= 1e-3 for n in (200, 1000))
    )
    import moves  # benchmarks/moves.py: the point-to-point OCP, cold and warm

    out.update(moves.run(preset))
    import jerk as jerk_bench  # benchmarks/jerk.py: the jerk-limited planner

    out.update({f"jerk_{k}": v for k, v in jerk_bench.run().items()})
    out["targets_met"] = bool(out["topp_targets_met"] and out["move_targets_met"])
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
