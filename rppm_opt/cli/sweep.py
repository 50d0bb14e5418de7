"""``rppm-opt sweep``: capability, reachability and conditioning over a pose grid."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Annotated, Any

import numpy as np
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
from rppm_opt.errors import LayoutError, OptionValueError, require
from rppm_opt.figures.sweep import plot_map, variable_label
from rppm_opt.models.joint_limits import JointLimits
from rppm_opt.models.layout import PRESETS
from rppm_opt.studies.sweeps import SweepCase, save_sweep
from rppm_opt.studies.sweeps import sweep as sweep_poses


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
    from rppm_opt.studies.sweeps import sweep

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


def sweep_command(
    layouts: Sequence[str] = ("8bar-3dor",),
    x: str = "0:0.5:101",
    y: str = "-0.1:0.45:111",
    phi: str = "-0.2618",
    out: str | Path = "sweep.nc",
    png: str | Path | None = None,
    tau_max: float = 4.2,
    variable: str = "worst_force",
    joint_limits: bool = True,
    cable: bool = True,
    workers: int = 0,
    scheduler: str | None = None,
    chunk_size: int = 20_000,
    progress: Callable[[int, int], Any] | None = None,
) -> tuple[Path, Path]:
    """Run a sweep and write the dataset (netCDF) and a map PNG (the ``rppm-opt sweep``).

    Args:
        layouts: Preset names (see ``rppm_opt.PRESETS``).
        x, y, phi: Grid axes, ``"start:stop:num"`` or comma-separated values.
        out: Dataset path. png: Map path (``out`` with ``.png`` by default).
        tau_max: Torque limit of every joint (N m).
        variable: What the map shows (``worst_force``, ``capacity:fx``, ``moment_ccw``...).
        joint_limits, cable: Use the hardware's joint limits; with the load-cell cable.
        workers: Local worker processes (0: run in this process).
        scheduler: Address of a running dask scheduler to spread the chunks over instead.
        chunk_size: Poses per chunk.
        progress: ``progress(done, total)`` in poses, or None.

    Returns:
        The dataset and PNG paths.
    """
    import matplotlib.pyplot as plt

    unknown = [name for name in layouts if name not in PRESETS]
    if unknown:
        raise LayoutError(f"unknown layout(s) {unknown}; choose from {sorted(PRESETS)}")
    cases = [SweepCase.preset(name, tau_max) for name in layouts]
    jl = JointLimits.thesis(cases[0].geometry, cable=cable) if joint_limits else JointLimits.none()
    kwargs = dict(x=x, y=y, phi=phi, joint_limits=jl, chunk_size=chunk_size, progress=progress)
    if scheduler:
        distributed = require("distributed", "cluster", "rppm-opt sweep --scheduler")
        with distributed.Client(scheduler) as client:
            ds = sweep_poses(cases, executor=client, **kwargs)
    elif workers > 0:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(workers) as pool:
            ds = sweep_poses(cases, executor=pool, **kwargs)
    else:
        ds = sweep_poses(cases, **kwargs)
    out = save_sweep(ds, out)
    png = Path(png) if png is not None else out.with_suffix(".png")
    var, _, direction = variable.partition(":")
    n = len(cases)
    cols = min(n, 3)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.6 * rows), squeeze=False)
    vmax = float(np.nanmax(ds[var].values)) if np.isfinite(ds[var].values).any() else None
    for k, case in enumerate(cases):
        plot_map(
            ds, var, layout=case.label, direction=direction or None, ax=axes.flat[k], vmax=vmax
        )
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    fig.suptitle(
        f"RPPM {variable_label(var, direction or None)}, tau_max = {tau_max} N m; grey: "
        "unreachable (light) / singular (dark); hatched: outside joint limits or colliding",
        fontsize=10,
    )
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return out, png
