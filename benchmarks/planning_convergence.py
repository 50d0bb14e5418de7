"""The planning figures of the README and docs/guide/planning.md, regenerated.

``python benchmarks/planning_convergence.py [--quick] [--layouts | --solvers] [--out FILE]``
prints a JSON dict and writes it to ``benchmarks/results/planning-convergence.json`` (with
``--layouts``: ``planning-layouts.json``; with ``--solvers``: ``planning-solvers.json``, the
reachability TOPP and the jerk-limited planner against the grid, :func:`solver_rows`):

- ``thesis``: the README's problem (the thesis path without its pauses, ``6bar-1dor``:
  s1 e1 s2 e2, 4.2 N m on each drive command, ``MassParams.thesis()``, every friction term
  of the model) at N = 100, 200, 400, 800 grid intervals, planned with each tightening of
  :func:`~rppm_opt.planning.plan_path` (``"points"``, the default; ``"local"``;
  ``"uniform"``, the planner before); per row the duration, the margin, and the worst drive
  command ratio of the plan resampled at 20 instants per interval through the model's own
  ``Dynamics.inverse_dynamics`` (its smooth friction, min-max distribution), with the
  number of samples it calls infeasible.
- ``peer``: the same problem handed to both solvers, the project's SOCP and toppra
  (:func:`~rppm_opt.planning.toppra_parametrisation`): a C2 spline through five poses
  around the 6-bar's start pose (``PEER_POSES``; no breakpoints, no reversals, so toppra's
  single-valued path is the project's path), 6-bar e1 s2 e2, ideal drives (``tau`` within
  4.2 N m, no friction: toppra's constraint has no sign-dependent term), the same grid and
  the same (interpolation) discretisation. Per N the project's raw SOCP (no re-check), the
  project's checked plan (``plan_path``), and toppra; each with its duration and its worst
  torque ratio resampled at 20 instants per interval through ``inverse_dynamics``
  (``friction=False``), a plan's own motion between its grid points (constant ``sddot`` per
  interval for both).
- ``layouts`` (with ``--layouts``): the README's table, every 6-bar and 8-bar preset on the
  thesis path at N = 200, torque limits only and with the 12 V range
  (:func:`~rppm_opt.studies.redundancy.compare_layouts`, the study of notebook 05).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import replace
from pathlib import Path as FsPath

import numpy as np

import rppm_opt as ro
from rppm_opt.planning import Path, plan_path, toppra_parametrisation

GRIDS = (100, 200, 400, 800)
MODES = ("points", "local", "uniform")
#: The peer comparison's path: a C2 spline through these poses (6-bar, m and rad), the same
#: as ``bench_planning.PEER_POSES``.
PEER_POSES = [(0.27, 0.20, 0.0), (0.31, 0.24, 0.1), (0.34, 0.21, 0.0), (0.30, 0.18, -0.1),
              (0.27, 0.22, 0.05)]  # fmt: skip
SAMPLES = 20


def resampled_ratio(dyn, plan, friction: bool, limit: float = 4.2, samples: int = SAMPLES):
    """Worst drive command ratio of ``plan`` at ``samples`` instants per interval (and its
    end) through ``dyn.inverse_dynamics``, and the number of infeasible samples."""
    sub = np.arange(samples) / samples
    t = np.append((plan.t[:-1, None] + np.diff(plan.t)[:, None] * sub).ravel(), plan.duration)
    x, v, u = plan.state(t)
    worst, bad = 0.0, 0
    for k in range(t.size):
        r = dyn.inverse_dynamics(x[k], v[k], u[k], limits=limit, friction=friction)
        worst = max(worst, r.max_ratio if r.ok else 1.0 / max(r.scale, 1e-12))
        bad += not r.ok
    return float(worst), int(bad), int(t.size)


def _profile(plan, sdot):
    """``plan`` with another speed profile on its grid (constant ``sddot`` per interval)."""
    s = plan.s
    b = np.asarray(sdot, float) ** 2
    a = np.diff(b) / (2 * np.diff(s))
    root = np.sqrt(b)
    dt = 2.0 * np.diff(s) / np.maximum(root[:-1] + root[1:], 1e-300)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return replace(plan, t=t, sdot=root, a=a, duration=float(t[-1]))


def thesis_rows(grids=GRIDS, modes=MODES) -> list[dict]:
    robot = ro.RPPM.preset("6bar-1dor")
    dyn = robot.dynamics()
    path = Path.thesis(robot)
    rows = []
    for N in grids:
        for mode in modes:
            t0 = time.perf_counter()
            plan = plan_path(robot, path, grid=N, tightening=mode)
            wall = time.perf_counter() - t0
            row = {"N": N, "tightening": mode, "status": plan.status, "wall_s": wall}
            if plan.ok:
                worst, bad, n = resampled_ratio(dyn, plan, True)
                row.update(duration_s=plan.duration, margin=plan.margin,
                           check_ratio=plan.check.max_torque_ratio,
                           inverse_dynamics_ratio=worst, infeasible_samples=bad,
                           samples=n)  # fmt: skip
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    return rows


def peer_rows(grids=GRIDS) -> list[dict]:
    from rppm_opt.planning.drive_limits import _plan_limits
    from rppm_opt.planning.time_optimal import path_dynamics
    from rppm_opt.problems.topp import solve_topp

    robot = ro.RPPM.preset("6bar")
    dyn = robot.dynamics()
    path = Path.waypoints(PEER_POSES)
    assert not path.breakpoints and not path.reversals()
    lim = _plan_limits(robot, 4.2, dyn, False)[0]
    rows = []
    for N in grids:
        s = path.grid(N)
        checked = plan_path(robot, path, grid=N, friction=False)
        raw = solve_topp(path_dynamics(robot, path, s), lim)
        raw_plan = _profile(checked, raw.sdot)
        t0 = time.perf_counter()
        dur_tp, sd_tp = toppra_parametrisation(robot, path, s, friction=False)
        t_tp = time.perf_counter() - t0
        row = {"N": N}
        for name, plan in (("socp", raw_plan), ("plan_path", checked)):
            worst, bad, _ = resampled_ratio(dyn, plan, False)
            row[name] = {"duration_s": plan.duration, "inverse_dynamics_ratio": worst,
                         "infeasible_samples": bad}  # fmt: skip
        tp_plan = _profile(checked, sd_tp)
        worst, bad, n = resampled_ratio(dyn, tp_plan, False)
        row["toppra"] = {"duration_s": dur_tp, "inverse_dynamics_ratio": worst,
                         "infeasible_samples": bad, "wall_s": t_tp}  # fmt: skip
        row["samples"] = n
        rows.append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
    return rows


def solver_rows(grids=GRIDS) -> dict:
    """The reachability TOPP and the jerk-limited planner against the grid, each plan
    resampled at 20 instants per interval through ``inverse_dynamics``: the reachability
    profile raw on the peer spline (ideal drives) beside the SOCP's, ``plan_path(...,
    solver="reachability")`` on the README problem, and ``plan_path_jerk`` (jerk 1000
    1/s^3) on the peer spline with every friction term (its jerk measured on its motion)."""
    from rppm_opt.planning import measure_motion, plan_path_jerk
    from rppm_opt.planning.drive_limits import _plan_limits
    from rppm_opt.planning.time_optimal import path_dynamics
    from rppm_opt.problems.reachability import solve_topp_ra
    from rppm_opt.problems.topp import solve_topp

    out = {"peer_reachability": [], "thesis_reachability": [], "peer_jerk": []}
    six = ro.RPPM.preset("6bar")
    dyn6 = six.dynamics()
    peer = Path.waypoints(PEER_POSES)
    lim = _plan_limits(six, 4.2, dyn6, False)[0]
    for N in grids:
        s = peer.grid(N)
        pd = path_dynamics(six, peer, s)
        checked = plan_path(six, peer, grid=N, friction=False)
        ra, socp = solve_topp_ra(pd, lim), solve_topp(pd, lim)
        worst, bad, n = resampled_ratio(dyn6, _profile(checked, ra.sdot), False)
        row = {"N": N, "duration_s": ra.duration, "socp_duration_s": socp.duration,
               "rel_diff": ra.duration / socp.duration - 1, "inverse_dynamics_ratio": worst,
               "infeasible_samples": bad, "samples": n}  # fmt: skip
        out["peer_reachability"].append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
    robot = ro.RPPM.preset("6bar-1dor")
    dyn = robot.dynamics()
    path = Path.thesis(robot)
    for N in grids:
        t0 = time.perf_counter()
        plan = plan_path(robot, path, grid=N, solver="reachability")
        row = {"N": N, "status": plan.status, "wall_s": time.perf_counter() - t0}
        if plan.ok:
            worst, bad, n = resampled_ratio(dyn, plan, True)
            row.update(duration_s=plan.duration, inverse_dynamics_ratio=worst,
                       infeasible_samples=bad, samples=n)  # fmt: skip
        out["thesis_reachability"].append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
    for N in (50, *grids[:3]):
        plan = plan_path_jerk(six, peer, jerk=1000.0, grid=N)
        row = {"N": N, "status": plan.status}
        if plan.ok:
            worst, bad, n = resampled_ratio(dyn6, plan, True)
            row.update(duration_s=plan.duration, unlimited_s=plan.unlimited_duration,
                       measured_jerk=measure_motion(plan).max_jerk,
                       inverse_dynamics_ratio=worst, infeasible_samples=bad, samples=n)  # fmt: skip
        out["peer_jerk"].append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
    return out


def layout_rows(grid: int = 200) -> list[dict]:
    from rppm_opt.models import PRESETS
    from rppm_opt.studies.redundancy import compare_layouts

    names = [n for n in PRESETS if n.startswith(("8bar", "6bar"))]
    torque = compare_layouts(names, grid=grid, moves=False)
    volts = compare_layouts(names, grid=grid, moves=False, voltage=12.0)
    return [{"preset": a.preset, "actuators": a.actuators, "torque_s": a.path_s,
             "torque_status": a.status, "voltage_s": b.path_s, "voltage_status": b.status}
            for a, b in zip(torque.itertuples(), volts.itertuples(), strict=True)]  # fmt: skip


def main(argv=None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    grids = (100, 200) if "--quick" in argv else GRIDS
    out = FsPath(__file__).parent / "results" / "planning-convergence.json"
    if "--out" in argv:
        out = FsPath(argv[argv.index("--out") + 1])
    if "--layouts" in argv:
        result = {"layouts": layout_rows()}
        out = out.with_name("planning-layouts.json")
    elif "--solvers" in argv:
        result = solver_rows(grids)
        out = out.with_name("planning-solvers.json")
    else:
        result = {"peer": peer_rows(grids), "thesis": thesis_rows(grids)}
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main()
