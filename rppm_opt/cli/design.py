"""``rppm-opt design``: optimise the geometry (or rank the layouts) for force capability."""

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
    app,
    computing,
    console,
    float_option,
    heading,
    int_option,
    limits_from_text,
    output_path,
    print_json,
    robot_from_options,
    table,
)
from rppm_opt.errors import OptionValueError


@app.command(rich_help_panel=ANALYSIS)
def design(
    preset: Preset = "8bar-3dor",
    mechanism: Mechanism = "8bar",
    actuated: Actuated = "s1,s2,s3,e1,e2,e3",
    modes: Modes = None,
    objective: Annotated[
        str, typer.Option(help="worst_force, worst_moment or min_torque")
    ] = "worst_force",
    tau_max: Annotated[
        str, typer.Option(help="torque limit (N m): one value, or one per actuated joint")
    ] = "4.2",
    poses: Annotated[int, int_option("poses of the thesis task region")] = 200,
    region: Annotated[str, typer.Option(help="task region: trajectory or box")] = "trajectory",
    link_scale: Annotated[
        float, float_option("total link length as a multiple of the start's (0: free)")
    ] = 1.0,
    margin: Annotated[float, float_option("smallest |sin t2| of every branch")] = 0.2,
    force: Annotated[float, float_option("min_torque: in-plane force to hold (N)")] = 20.0,
    moment: Annotated[float, float_option("min_torque: moment to hold (N m)")] = 0.5,
    parametrisation: Annotated[str, typer.Option(help="symmetric or full")] = "symmetric",
    rank: Annotated[
        int, int_option("rank every 8-bar layout with this many actuators instead (3-6)")
    ] = 0,
    png: Annotated[Path | None, typer.Option(help="draw the design here")] = None,
    as_json: AsJson = False,
) -> None:
    """Optimise the geometry for the worst-case capability over the task region."""
    from rppm_opt.design import optimize_geometry, rank_actuation, task_region

    if link_scale < 0:
        raise OptionValueError("--link-scale", link_scale, "give a positive multiple, or 0")
    with computing():
        P = task_region(poses, region)
        limits = limits_from_text(tau_max)
        kw = {
            "region": P,
            "tau_max": limits,
            "margin": margin,
            "load": (force, moment),
            "parametrisation": parametrisation,
        }
        if rank:
            rows = rank_actuation(rank, objective=objective, **kw)
            data = [
                {
                    "actuated": list(r.actuated),
                    "preset": r.preset,
                    "before": r.before,
                    "after": r.after,
                    "status": r.result.status if r.result else "error",
                    "message": r.result.message if r.result else r.error,
                }
                for r in rows
            ]
        else:
            robot = robot_from_options(preset, mechanism, actuated, modes)
            if link_scale != 1.0:
                links = robot.geometry.links.sum()
                kw["link_total"] = None if link_scale == 0 else float(link_scale * links)
            res = optimize_geometry(robot, objective=objective, **kw)
            data = res.summary()
            if png is not None:
                from rppm_opt.figures.design import plot_design

                png = output_path("--png", png)
                plot_design(res).savefig(png, dpi=110)
                data["png"] = str(png)
    if as_json:
        print_json(data)
        return
    if rank:
        heading(f"8-bar layouts with {rank} actuators, {objective} optimised ({len(P)} poses)")
        console.print(
            table(
                "Ranked by the optimised value",
                ["#", "actuated", "preset", "thesis geometry", "optimised", "status"],
                [
                    (
                        k + 1,
                        " ".join(d["actuated"]),
                        d["preset"],
                        d["before"],
                        d["after"],
                        d["status"],
                    )
                    for k, d in enumerate(data)
                ],
                fmt="{:.3f}",
            )
        )
        return
    heading(f"{' '.join(res.actuated)}: {objective} over {len(P)} poses ({res.status})")
    if res.message:
        console.print(res.message)
    rows = [("value", res.units, res.before, res.objective)]
    rows += [(k, "m", res.start_parameters[k], v) for k, v in res.parameters.items()]
    console.print(table("Design", ["", "unit", "start", "optimised"], rows, fmt="{:.4f}"))
    console.print(
        f"gain {100 * res.gain:+.2f} %; IPOPT {res.solve_time:.2f} s over {res.sign_rounds} "
        f"round(s), {res.iterations} iterations (build {res.build_time:.2f} s)"
    )
    for a in res.active[:8]:
        console.print(
            f"active: pose {a.pose_index} {tuple(round(v, 4) for v in a.pose)}, facet of "
            f"{'/'.join(a.pair)}, at limit {' '.join(a.joints_at_limit)}"
        )
    if png is not None:
        console.print(f"wrote {png}")
