"""``rppm-opt sweep``: capability, reachability and conditioning over a pose grid."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

import rppm_opt as ro
from rppm_opt.cli._common import ANALYSIS, app, console, fail, progress_bar


@app.command(rich_help_panel=ANALYSIS)
def sweep(
    layout: Annotated[
        list[str] | None, typer.Option(help="preset layout(s), repeat for several (see `presets`)")
    ] = None,
    x: Annotated[str, typer.Option(help="x axis (m): start:stop:num or a,b,c")] = "0:0.5:101",
    y: Annotated[str, typer.Option(help="y axis (m): start:stop:num or a,b,c")] = "-0.1:0.45:111",
    phi: Annotated[str, typer.Option(help="phi axis (rad): start:stop:num or a,b,c")] = "-0.2618",
    out: Annotated[Path, typer.Option(help="dataset path (netCDF)")] = Path("sweep.nc"),
    png: Annotated[Path | None, typer.Option(help="map path (default: OUT with .png)")] = None,
    tau_max: Annotated[float, typer.Option(help="torque limit of every joint (N m)")] = 4.2,
    variable: Annotated[
        str, typer.Option(help="mapped quantity: worst_force, capacity:fx, moment_ccw, ...")
    ] = "worst_force",
    joint_limits: Annotated[bool, typer.Option(help="apply the hardware joint limits")] = True,
    cable: Annotated[bool, typer.Option(help="wrist limits with the load-cell cable")] = True,
    workers: Annotated[int, typer.Option(help="local worker processes (0: this one)")] = 0,
    scheduler: Annotated[
        str | None, typer.Option(help="address of a running dask scheduler")
    ] = None,
) -> None:
    """Sweep capability, reachability and conditioning over a pose grid; write data and a map."""
    from rppm_opt.studies import sweep_command

    try:
        with progress_bar("sweeping", "poses") as progress:
            nc, image = sweep_command(
                layouts=layout or ["8bar-3dor"],
                x=x,
                y=y,
                phi=phi,
                out=out,
                png=png,
                tau_max=tau_max,
                variable=variable,
                joint_limits=joint_limits,
                cable=cable,
                workers=workers,
                scheduler=scheduler,
                progress=progress,
            )
    except (ro.RPPMError, ValueError, KeyError) as exc:
        raise fail(exc) from None
    console.print(f"wrote {nc} and {image}")
