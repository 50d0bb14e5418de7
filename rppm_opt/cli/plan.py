"""``rppm-opt plan``: the fastest motion along a path or between two poses."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rppm_opt.cli._common import (
    ANALYSIS,
    Actuated,
    AsJson,
    Mechanism,
    Modes,
    Preset,
    TauMax,
    about,
    app,
    computing,
    console,
    float_option,
    heading,
    int_option,
    limits_from_text,
    numbers,
    output_path,
    print_json,
    robot_from_options,
    table,
)
from rppm_opt.errors import OptionValueError

PATHS = ("thesis", "line", "move")


def _pose(option: str, text: str | None, default):
    if text is None:
        return default
    vals = numbers(option, text)
    if len(vals) not in (2, 3):
        raise OptionValueError(option, text, "give x,y or x,y,phi")
    return tuple(vals) if len(vals) == 3 else (*vals, 0.0)


@app.command(rich_help_panel=ANALYSIS)
def plan(
    preset: Preset = "6bar",
    mechanism: Mechanism = "8bar",
    actuated: Actuated = "s1,s2,s3,e1,e2,e3",
    modes: Modes = None,
    path: Annotated[
        str, typer.Option(help="thesis (the test trajectory's path), line or move")
    ] = "thesis",
    start: Annotated[str | None, typer.Option(help="x,y,phi (default: the start pose)")] = None,
    goal: Annotated[
        str | None, typer.Option(help="x,y,phi of a line's end or a move's goal")
    ] = None,
    tau_max: TauMax = "4.2",
    voltage: Annotated[
        float | None, float_option("amplifier range, V (default: torque limits only)")
    ] = None,
    grid: Annotated[int, int_option("grid intervals of a path")] = 200,
    solver: Annotated[
        str,
        typer.Option(help="a path's torque-limited solver: socp (Clarabel) or reachability"),
    ] = "socp",
    jerk: Annotated[
        float | None, float_option("bound on a path's jerk d^3s/dt^3, 1/s^3 (jerk-limited plan)")
    ] = None,
    torque_rate: Annotated[
        float | None, float_option("bound on the drives' torque rate, N m/s (non-redundant)")
    ] = None,
    png: Annotated[
        Path | None,
        typer.Option(help="write PNG_phase.png (paths) and PNG_torques.png with this prefix"),
    ] = None,
    as_json: AsJson = False,
) -> None:
    """Time-optimal motion: duration, the joints that saturate where, solve time, figures."""
    import numpy as np

    from rppm_opt.figures.plan import phase_plane_figure, torque_figure
    from rppm_opt.planning.jerk import plan_path_jerk
    from rppm_opt.planning.path import MAX_GRID_INTERVALS
    from rppm_opt.planning.path import Path as GeoPath
    from rppm_opt.planning.point_to_point import MovePlanner
    from rppm_opt.planning.time_optimal import TOPP_SOLVERS, plan_path
    from rppm_opt.planning.trajectory import start_pose

    with computing():
        if path not in PATHS:
            raise OptionValueError("--path", path, f"choose one of {', '.join(PATHS)}")
        if grid < 4 or grid > MAX_GRID_INTERVALS:
            raise OptionValueError("--grid", grid, f"give 4 to {MAX_GRID_INTERVALS} intervals")
        if solver not in TOPP_SOLVERS:
            raise OptionValueError("--solver", solver, f"choose one of {', '.join(TOPP_SOLVERS)}")
        if voltage is not None and not (np.isfinite(voltage) and voltage > 0):
            raise OptionValueError("--voltage", voltage, "give a positive range in volts")
        robot = robot_from_options(preset, mechanism, actuated, modes)
        limits = limits_from_text(tau_max)
        if png is not None:
            png = output_path("--png", png)
        a = _pose("--start", start, tuple(start_pose(robot)))
        bounded = jerk is not None or torque_rate is not None
        if bounded and path == "move":
            raise OptionValueError("--jerk", jerk, "jerk and torque-rate bounds are for paths")

        def along(geo):
            kw = {"limits": limits, "voltage": voltage, "grid": grid, "solver": solver}
            if bounded:
                return plan_path_jerk(robot, geo, jerk=jerk, torque_rate=torque_rate, **kw)
            return plan_path(robot, geo, **kw)

        if path == "thesis":
            with about("--start", start):
                geo = GeoPath.thesis(robot, start=None if start is None else _as_pose(a))
            result = along(geo)
        else:
            if goal is None:
                raise OptionValueError("--goal", None, f"--path {path} needs a goal")
            b = _pose("--goal", goal, None)
            if path == "line":
                result = along(GeoPath.line(a, b))
            else:
                result = MovePlanner(robot, limits=limits, voltage=voltage).plan(a, b)
        written = []
        if png is not None and result.ok:
            stem = str(png.with_suffix(""))
            if result.kind == "path":
                fig = phase_plane_figure(result)
                fig.savefig(f"{stem}_phase.png", dpi=110)
                written.append(f"{stem}_phase.png")
            fig = torque_figure(result)
            fig.savefig(f"{stem}_torques.png", dpi=110)
            written.append(f"{stem}_torques.png")
    runs = result.saturation_summary() if result.ok else []
    out = {
        "robot": repr(robot),
        "path": path,
        "status": result.status,
        "message": result.message,
        "duration_s": result.duration,
        "unlimited_duration_s": getattr(result, "unlimited_duration", None),
        "infeasible_at": result.infeasible_at,
        "grid_points": int(result.t.size),
        "margin": result.margin,
        "check_max_torque_ratio": None if result.check is None else result.check.max_torque_ratio,
        "check_max_voltage_ratio": None if result.check is None else result.check.max_voltage_ratio,
        "max_abs_voltage_v": None
        if result.voltages is None
        else float(np.nanmax(np.abs(result.voltages))),
        "solve_time_s": result.solve_time,
        "solver": None if result.stats is None else result.stats.solver,
        "saturating": [{"joint": q, "from_s": t0, "to_s": t1} for q, t0, t1 in runs],
        "png": written,
    }
    if as_json:
        print_json(out)
        return
    heading(f"{robot!r}: {path} plan")
    rows = [
        ("status", result.status),
        ("duration (s)", result.duration),
        *(
            [("without the jerk / torque-rate bound (s)", out["unlimited_duration_s"])]
            if out["unlimited_duration_s"] is not None
            else []
        ),
        ("grid points", out["grid_points"]),
        ("limit margin after the fine check", result.margin),
        ("solve time, with the checks (s)", result.solve_time),
        ("solver", out["solver"] or "-"),
    ]
    if out["check_max_torque_ratio"] is not None:
        rows.append(("largest min-max torque ratio, fine check", out["check_max_torque_ratio"]))
    if out["max_abs_voltage_v"] is not None:
        rows.append(("largest |voltage| (V)", out["max_abs_voltage_v"]))
    if result.message:
        rows.append(("why", result.message))
    console.print(table("Plan", ["", "value"], rows, fmt="{:.4g}"))
    if runs:
        rows = []
        for q in sorted({r[0] for r in runs}):
            mine = [(t0, t1) for j, t0, t1 in runs if j == q]
            where = ", ".join(f"{t0:.2f}-{t1:.2f}" for t0, t1 in mine[:6])
            at = sum(t1 - t0 for t0, t1 in mine)
            rows.append((q, len(mine), at, where + (" ..." if len(mine) > 6 else "")))
        console.print(
            table(
                "Joints at their limit (runs, time at the limit, where: from-to s)",
                ["joint", "runs", "time (s)", "where"],
                rows,
                fmt="{:.3f}",
            )
        )
    for f in written:
        console.print(f"wrote {f}")


def _as_pose(a):
    from rppm_opt.models import Pose

    return Pose(*a)
