"""Benchmark of jerk-limited path following: :func:`rppm_opt.planning.jerk.plan_path_jerk`.

``run()`` returns one flat dict, on the peer path of ``bench_planning.py`` (``PEER_POSES``: a
C2 spline through five poses around the 6-bar's start pose), 6-bar e1 s2 e2, thesis masses,
the drives' and bearings' friction, torque limits 4.2 N m, ``grid`` intervals:

- ``unlimited_duration_s``: :func:`plan_path`'s time-optimal plan; ``jerk_duration_s`` the
  plan with ``|d^3 s/dt^3| <= jerk``, ``ratio`` the two's quotient;
- ``jerk_bound``, ``measured_max_jerk``: the bound and the jerk by third differences of the
  plan's ``s(t)`` on 4000 steps (:func:`~rppm_opt.planning.jerk.measure_motion`);
- ``worst_torque_ratio``: the largest ``|command| / limit`` of the model's own
  ``Dynamics.inverse_dynamics`` at 20 instants per grid interval (not the planner's 16),
  its smooth friction included (<= 1: the limits hold between the grid points);
- ``torque_rate_*``: the same with ``|d tau/dt| <= torque_rate`` N m/s instead of the jerk
  bound; ``measured_max_torque_rate`` by differences of the inverse dynamics' torques (no
  Coulomb share) on a uniform re-sampling;
- ``ff_step_nm_unlimited/jerk/torque_rate``: the largest change of a drive's feed-forward
  command (``feedforward_table`` at 1 kHz, the model's own friction smoothing) from one
  cycle to the next, N m, for the three plans;
- ``solve_ms_p50/p99/max``: wall time of ``plan_path_jerk`` (both stages and every check)
  over ``repeat`` calls; ``stage2_ms_p50`` without the first stage.

``convergence()`` gives the jerk-limited duration against the grid. Run it directly:
``python benchmarks/jerk.py``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path as FsPath

import numpy as np

import rppm_opt as ro
from rppm_opt.planning import Path, feedforward_table, plan_path
from rppm_opt.planning.jerk import plan_path_jerk

sys.path.insert(0, str(FsPath(__file__).resolve().parent))
from planning_convergence import resampled_ratio

#: The peer path's poses (6-bar, m and rad): as ``bench_planning.PEER_POSES``.
PEER_POSES = [(0.27, 0.20, 0.0), (0.31, 0.24, 0.1), (0.34, 0.21, 0.0), (0.30, 0.18, -0.1),
              (0.27, 0.22, 0.05)]  # fmt: skip
TAU = 4.2


def _worst_torque_ratio(robot, plan) -> float:
    """The worst drive command ratio at 20 instants per interval through the model's own
    ``inverse_dynamics`` (``planning_convergence.resampled_ratio``)."""
    return resampled_ratio(robot.dynamics(), plan, True, limit=TAU)[0]


def _torque_rate(robot, plan, steps: int = 4000) -> float:
    dyn = robot.dynamics()
    t = np.linspace(0.0, plan.duration, steps + 1)
    x, v, u = plan.state(t)
    # the rigid-body torques and the bearings' viscous share: inverse dynamics without
    # friction, plus the viscous wrench distributed (non-redundant: A^-1 w)
    tau = np.array([dyn.inverse_dynamics(x[k], v[k], u[k], limits=TAU, friction=False).tau
                    for k in range(t.size)])  # fmt: skip
    if plan.friction:
        w = dyn.bearing_viscous_wrench(x, v)
        A = np.array([robot.wrench_matrix(p) for p in x])
        tau = tau + np.linalg.solve(A, w[:, :, None])[:, :, 0]
    return float((np.abs(np.diff(tau, axis=0)) / np.diff(t)[:, None]).max())


def _ff_step(robot, plan, period: float = 1e-3) -> float:
    ff = feedforward_table(robot.dynamics(), plan, period, limits=TAU, passive_friction_rate=None)
    return float(np.abs(np.diff(ff.tau, axis=0)).max())


def run(preset: str = "6bar", grid: int = 200, jerk: float = 1000.0, torque_rate: float = 150.0,
        repeat: int = 3) -> dict:  # fmt: skip
    """Measure the jerk-limited planner (see the module docstring)."""
    robot = ro.RPPM.preset(preset)
    path = Path.waypoints(PEER_POSES)
    times, stage2 = [], []
    plan = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        plan = plan_path_jerk(robot, path, jerk=jerk, grid=grid, limits=TAU)
        times.append(time.perf_counter() - t0)
        stage2.append(times[-1] - plan.unlimited_solve_time)
    assert plan.ok, plan.message
    rate_plan = plan_path_jerk(robot, path, torque_rate=torque_rate, grid=grid, limits=TAU)
    assert rate_plan.ok, rate_plan.message
    ms = 1e3 * np.asarray(times)
    free = plan_path(robot, path, grid=grid, limits=TAU)
    return {
        "grid_intervals": int(grid),
        "unlimited_duration_s": plan.unlimited_duration,
        "jerk_duration_s": plan.duration,
        "ratio": plan.duration / plan.unlimited_duration,
        "jerk_bound": jerk,
        "measured_max_jerk": plan.rates.max_jerk,
        "worst_torque_ratio": _worst_torque_ratio(robot, plan),
        "planner_check_torque_ratio": plan.check.max_torque_ratio,
        "torque_rate_bound": torque_rate,
        "torque_rate_duration_s": rate_plan.duration,
        "torque_rate_ratio": rate_plan.duration / rate_plan.unlimited_duration,
        "measured_max_torque_rate": _torque_rate(robot, rate_plan),
        "torque_rate_worst_torque_ratio": _worst_torque_ratio(robot, rate_plan),
        "ff_step_nm_unlimited": _ff_step(robot, free),
        "ff_step_nm_jerk": _ff_step(robot, plan),
        "ff_step_nm_torque_rate": _ff_step(robot, rate_plan),
        "solve_ms_p50": float(np.percentile(ms, 50)),
        "solve_ms_p99": float(np.percentile(ms, 99)),
        "solve_ms_max": float(ms.max()),
        "stage2_ms_p50": float(np.percentile(1e3 * np.asarray(stage2), 50)),
        "ipopt_iterations": int(plan.stats.iterations),
    }


def convergence(preset: str = "6bar", jerk: float = 1000.0,
                grids=(25, 50, 100, 200, 400)) -> dict:  # fmt: skip
    """The jerk-limited and the unlimited durations on refining grids."""
    robot = ro.RPPM.preset(preset)
    path = Path.waypoints(PEER_POSES)
    out = {}
    for g in grids:
        p = plan_path_jerk(robot, path, jerk=jerk, grid=g, limits=TAU)
        out[g] = {"status": p.status, "jerk_duration_s": p.duration,
                  "unlimited_duration_s": getattr(p, "unlimited_duration", None),
                  "measured_max_jerk": p.rates.max_jerk if p.ok else None}  # fmt: skip
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
