"""``rppm-opt sweep``: capability, reachability and conditioning over a pose grid."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated

import typer

import rppm_opt as ro
from rppm_opt.cli._common import (
    ANALYSIS,
    app,
    axis_from_text,
    computing,
    console,
    float_option,
    int_option,
    output_path,
    positive,
    progress_bar,
)
from rppm_opt.errors import OptionValueError


@contextlib.contextmanager
def _naming_scheduler(scheduler: str | None) -> Iterator[None]:
    """A dask scheduler that cannot be reached is an error of ``--scheduler``."""
    try:
        yield
    except OSError as exc:
        if scheduler is None:
            raise
        raise OptionValueError("--scheduler", scheduler, f"cannot reach it: {exc}") from None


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
    tau_max: Annotated[float, float_option("torque limit of every joint (N m)")] = 4.2,
    variable: Annotated[
        str, typer.Option(help="mapped quantity: worst_force, capacity:fx, moment_ccw, ...")
    ] = "worst_force",
    joint_limits: Annotated[bool, typer.Option(help="apply the hardware joint limits")] = True,
    cable: Annotated[bool, typer.Option(help="wrist limits with the load-cell cable")] = True,
    workers: Annotated[int, int_option("local worker processes (0: this one)")] = 0,
    scheduler: Annotated[
        str | None, typer.Option(help="address of a running dask scheduler")
    ] = None,
) -> None:
    """Sweep capability, reachability and conditioning over a pose grid; write data and a map."""
    from rppm_opt.studies import sweep, sweep_command

    layouts = layout or ["8bar-3dor"]
    with computing():
        unknown = [name for name in layouts if name not in ro.PRESETS]
        if unknown:
            raise OptionValueError(
                "--layout", unknown[0], f"unknown layout; choose from {', '.join(ro.PRESETS)}"
            )
        axes = {o: axis_from_text(o, t) for o, t in (("--x", x), ("--y", y), ("--phi", phi))}
        positive("--tau-max", tau_max)
        if workers < 0:
            raise OptionValueError("--workers", workers, "must be >= 0 (0: this process)")
        out = output_path("--out", out)
        png = None if png is None else output_path("--png", png)
        # the mapped variable is checked on one pose before the whole grid is swept
        probe = sweep(layouts[0], poses=[[0.25, 0.18, 0.0]], tau_max=tau_max)
        name, _, direction = variable.partition(":")
        choices = sorted(
            [k for k, v in probe.data_vars.items() if v.dtype.kind == "f" and k != "capacity"]
            + ["capacity"]
            + [f"capacity:{d}" for d in probe["direction"].values]
        )
        ok = name in probe.data_vars and (
            not direction or f"capacity:{direction}" in choices
            if name == "capacity"
            else not direction
        )
        if not ok:
            raise OptionValueError("--variable", variable, f"choose one of {', '.join(choices)}")
        with progress_bar("sweeping", "poses") as progress, _naming_scheduler(scheduler):
            nc, image = sweep_command(
                layouts=layouts,
                x=axes["--x"],
                y=axes["--y"],
                phi=axes["--phi"],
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
    console.print(f"wrote {nc} and {image}")
