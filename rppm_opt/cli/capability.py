"""``rppm-opt capability``: exact force capability of a layout at a pose."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from rppm_opt.cli._common import (
    ANALYSIS,
    Actuated,
    AsJson,
    Mechanism,
    Modes,
    Phi,
    Preset,
    TauMax,
    X,
    Y,
    app,
    at_pose,
    computing,
    console,
    heading,
    output_path,
    print_json,
    table,
)


@app.command(rich_help_panel=ANALYSIS)
def capability(
    preset: Preset = None,
    mechanism: Mechanism = "8bar",
    actuated: Actuated = "s1,s2,s3,e1,e2,e3",
    modes: Modes = None,
    x: X = 0.25,
    y: Y = 0.18,
    phi: Phi = -np.pi / 12,
    tau_max: TauMax = "4.2",
    png: Annotated[
        Path | None, typer.Option(help="also draw the force polygon over the manipulator here")
    ] = None,
    as_json: AsJson = False,
) -> None:
    """Exact force capability of any layout at any pose: capacities, moments, polygon."""
    from rppm_opt.problems.capability import worst_force, wrench_zonotope

    with computing():
        robot, pose, a, limits = at_pose(preset, mechanism, actuated, modes, x, y, phi, tau_max)
        if png is not None:
            png = output_path("--png", png)
        z = wrench_zonotope(a, limits)
        poly = z.slice(0.0)
        names = robot.actuated
        result = {
            "robot": repr(robot),
            "pose": pose._asdict(),
            "fx_capacity_n": [
                z.capacity((1, 0, 0)[: a.shape[0]]),
                z.capacity((-1, 0, 0)[: a.shape[0]]),
            ],
            "fy_capacity_n": [
                z.capacity((0, 1, 0)[: a.shape[0]]),
                z.capacity((0, -1, 0)[: a.shape[0]]),
            ],
            "polygon_vertices_n": poly.vertices.tolist(),
            "polygon_edge_joints_at_limit": [
                [names[i] for i in e] for e in poly.edge_joints_at_limit
            ],
            "worst_case_force_n": worst_force(a, limits),
        }
        if a.shape[0] == 3:
            result["pure_moment_nm"] = list(z.moment_capacity())
            result["max_moment_nm"] = list(z.max_moment())
        if png is not None:
            from rppm_opt.figures.capability import plot_force_polygons

            methods = ("pinv", "minmax") if robot.dor > 0 else ("minmax",)
            plot_force_polygons(robot, pose, limits, methods=methods).savefig(png, dpi=110)
            result["png"] = str(png)
    if as_json:
        print_json(result)
        return
    heading(f"{robot!r} at {pose}")
    rows = [
        ("+fx / -fx (N)", *result["fx_capacity_n"]),
        ("+fy / -fy (N)", *result["fy_capacity_n"]),
    ]
    if a.shape[0] == 3:
        rows += [
            ("pure moment ccw / cw (N m)", *result["pure_moment_nm"]),
            ("largest |mz| in the set ccw / cw (N m)", *result["max_moment_nm"]),
        ]
    console.print(table("Exact capability", ["", "+", "-"], rows, fmt="{:.3f}"))
    console.print(
        f"worst-case force over all directions (mz = 0): {result['worst_case_force_n']:.3f} N"
    )
    rows = [
        (i + 1, float(v[0]), float(v[1]), " ".join(j))
        for i, (v, j) in enumerate(
            zip(poly.vertices, result["polygon_edge_joints_at_limit"], strict=True)
        )
    ]
    console.print(
        table(
            "Force polygon at mz = 0 (vertex, then the joints at a limit on "
            "the edge to the next vertex)",
            ["#", "fx (N)", "fy (N)", "at limit"],
            rows,
            fmt="{:.3f}",
        )
    )
    if png is not None:
        console.print(f"wrote {png}")
