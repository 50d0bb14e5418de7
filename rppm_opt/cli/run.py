"""``rppm-opt run``: simulate a controller on a layout, print the summary beside the thesis.

:func:`run_command` simulates with a progress bar, prints the summary (with the thesis's
figures where the run is one of its experiments) and writes the log, summary and plots to
``out``; the ``run`` command is a thin wrapper over it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

import rppm_opt as ro
from rppm_opt.cli._common import MACHINE, app, console, fail, progress_bar

__all__ = ["print_summary", "print_thesis_figures", "run", "run_command"]

_ROWS = (
    ("max joint error (rad)", "max_joint_error_rad", "{:.4f}"),
    ("max x error (m)", "max_x_error_m", "{:.5f}"),
    ("max y error (m)", "max_y_error_m", "{:.5f}"),
    ("max orientation error (rad)", "max_orientation_error_rad", "{:.4f}"),
    ("max wrist force (N)", "max_wrist_force_n", "{:.3f}"),
    ("max voltage (V)", "max_voltage_v", "{:.3f}"),
    ("true max joint error (rad)", "true_max_joint_error_rad", "{:.4f}"),
    ("true max position error (m)", "true_max_position_error_m", "{:.5f}"),
    ("true max orientation error (rad)", "true_max_orientation_error_rad", "{:.4f}"),
)


def print_summary(summary: dict, console: Console, reference: dict | None = None) -> None:
    """The run's figures of merit as a table, beside ``reference`` (the thesis's) if given."""
    t = Table(
        title=Text(
            f"{summary['mechanism']} {','.join(summary['actuated'])}: "
            f"{summary['controller']}, stop: {summary['stop_reason']}"
        ),
        title_justify="left",
    )
    t.add_column("quantity")
    t.add_column("simulated", justify="right")
    if reference is not None:
        t.add_column("thesis", justify="right")
    for label, key, fmt in _ROWS:
        row = [label, fmt.format(summary[key])]
        if reference is not None:
            row.append(fmt.format(reference[key]) if key in reference else "-")
        t.add_row(*row)
    if "max_sensed_torque_nm" in summary:  # a force-controlled run
        row = ["max sensed torque (N m)", f"{summary['max_sensed_torque_nm']:.3f}"]
        if reference is not None:
            ref = reference.get("max_sensed_torque_nm")
            row.append("-" if ref is None else f"{ref:.3f}")
        t.add_row(*row)
        d = summary["dist_solve_us"]
        t.add_row(
            f"distribution ({summary['distribution_method']}) solve p50 / p99 (us)",
            f"{d['p50']:.0f} / {d['p99']:.0f}",
        )
    c = summary["cycle_compute_us"]
    t.add_row(
        "cycle compute p50 / p99 / max (us)", f"{c['p50']:.0f} / {c['p99']:.0f} / {c['max']:.0f}"
    )
    t.add_row("cycles / overruns", f"{summary['cycles']} / {summary['overruns']}")
    console.print(t)
    if summary["stop_detail"]:
        console.print(f"stop detail: {summary['stop_detail']}", markup=False)


def print_thesis_figures(rows, console: Console) -> None:
    """The thesis's maxima beside the run's, each with its time and joint or wrist
    (:func:`rppm_opt.runtime.calibrate.compare` rows)."""
    t = Table(title=Text("beside the thesis (maxima, where and when)"), title_justify="left")
    for col in ("quantity", "thesis", "at (s)", "where", "simulated", "at (s)", "where", "ratio"):
        t.add_column(col, justify="left" if col in ("quantity", "where") else "right")
    for r in rows:
        t.add_row(
            f"{r.quantity} ({r.unit})", f"{r.thesis:.4g}", f"{r.thesis_at_s:.0f}",
            r.thesis_where or "-", f"{r.sim:.4g}", f"{r.sim_at_s:.1f}", r.sim_where or "-",
            f"{r.ratio:.2f}",
        )  # fmt: skip
    console.print(t)


def run_command(
    preset: str | None = "6bar",
    mechanism: str = "6bar",
    actuated: str = "e1,s2,e2",
    controller: str = "pid",
    trajectory: str = "thesis",
    duration: float = 59.0,
    seed: int = 0,
    out: Path | None = Path("runs/latest"),
    plots: bool = True,
    console: Console = console,
    machine: str = "calibrated",
) -> dict:
    """Simulate, print the summary, write log/summary/plots to ``out``; returns the summary.

    ``machine``: ``"calibrated"`` (the default simulated machine, calibrated against the
    thesis's PID runs) or ``"ideal"`` (rigid gears, light friction, no cell lag or latency).
    """
    from rppm_opt.runtime import THESIS_PID, PlantParams, SensorParams, simulate
    from rppm_opt.runtime.calibrate import compare, measured_figures
    from rppm_opt.runtime.hybrid import THESIS_HYBRID
    from rppm_opt.runtime.plots import plot_run

    if preset is not None:
        robot = ro.RPPM.preset(preset)
    else:
        robot = ro.RPPM(mechanism=mechanism, actuated=tuple(actuated.split(",")))
    if machine not in ("calibrated", "ideal"):
        raise ValueError(f"machine must be 'calibrated' or 'ideal', not {machine!r}")
    kw = {}
    if machine == "ideal":
        kw = {"plant": PlantParams.ideal(), "sensors": SensorParams.uncalibrated()}
    with progress_bar("simulating", "cycles") as progress:
        result = simulate(
            robot,
            **kw,
            controller=controller,
            trajectory=trajectory,
            duration=duration,
            seed=seed,
            out_dir=out,
            progress=progress,
        )
    # the thesis's figures where the run is one of its experiments (reference.md section 7)
    layout = set(robot.actuated) if robot.mechanism == "6bar" else None
    reference = {
        ("pid", frozenset({"e1", "s2", "e2"})): THESIS_PID,
        ("hybrid", frozenset({"s1", "e1", "s2", "e2"})): THESIS_HYBRID,
    }.get((controller, frozenset(layout or ())))
    print_summary(result.summary, console, reference)
    console.print(f"machine: {machine}", markup=False)
    if reference is not None and trajectory == "thesis":
        experiment = "pid" if controller == "pid" else "hybrid"
        print_thesis_figures(compare(experiment, measured_figures(result)), console)
    if out is not None:
        paths = list(result.paths.values()) + (plot_run(result, out) if plots else [])
        console.print("wrote " + ", ".join(str(p) for p in paths), markup=False)
    return result.summary


@app.command(rich_help_panel=MACHINE)
def run(
    preset: Annotated[str, typer.Option(help="a named layout (see `presets`)")] = "6bar",
    controller: Annotated[
        str, typer.Option(help="pid or hybrid (thesis law, min-max distribution)")
    ] = "pid",
    trajectory: Annotated[str, typer.Option(help="thesis or hold")] = "thesis",
    duration: Annotated[float, typer.Option(help="run length (s)")] = 59.0,
    seed: Annotated[int, typer.Option(help="seed of the simulated sensors")] = 0,
    out: Annotated[Path, typer.Option(help="folder for log.parquet, summary.json, plots")] = Path(
        "runs/latest"
    ),
    plots: Annotated[bool, typer.Option(help="write the thesis-style figures")] = True,
    machine: Annotated[
        str, typer.Option(help="calibrated (errs like the lab) or ideal (rigid, no lag)")
    ] = "calibrated",
) -> None:
    """Run a controller on the simulated machine; print the summary beside the thesis's."""
    try:  # bad settings are readable errors; a run that stops still writes its log
        summary = run_command(
            preset=preset,
            controller=controller,
            trajectory=trajectory,
            duration=duration,
            seed=seed,
            out=out,
            plots=plots,
            machine=machine,
        )
    except (ro.RPPMError, ValueError) as exc:
        raise fail(exc) from None
    if summary["stop_reason"] != "completed":
        raise typer.Exit(code=1)
