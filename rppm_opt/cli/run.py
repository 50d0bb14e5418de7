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
from rppm_opt.cli._common import (
    MACHINE,
    about,
    app,
    computing,
    console,
    float_option,
    int_option,
    output_path,
    positive,
    progress_bar,
)
from rppm_opt.errors import OptionValueError

#: Longest run the command accepts, s: the run log keeps every 1 kHz cycle in memory.
MAX_DURATION = 3600.0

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
    (:func:`rppm_opt.studies.lab.calibrate.compare` rows)."""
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
    feedforward: str = "none",
    speed: float = 1.0,
    machine: str = "sim",
    config: Path | None = None,
    plant: str = "calibrated",
) -> dict:
    """Run, print the summary, write log/summary/plots to ``out``; returns the summary.

    ``machine``: ``"sim"`` (the simulated machine), ``"canopen-virtual"`` (the loop over
    CANopen against simulated nodes on python-can's virtual bus) or ``"canopen"`` (a real
    bus described by the TOML file ``config``). ``plant``: ``"calibrated"`` (the default
    simulated machine, calibrated against the thesis's PID runs) or ``"ideal"`` (rigid
    gears, light friction, no cell filter or latency), for ``sim`` and ``canopen-virtual``.
    Every setting is checked before the run starts; a bad one ends the command with a
    message naming the option and quoting its value (exit code 2).
    """
    from rppm_opt.cli._common import joints_from_text
    from rppm_opt.figures.run import plot_run
    from rppm_opt.planning.trajectory import start_pose
    from rppm_opt.runtime import PlantParams, SensorParams, simulate
    from rppm_opt.runtime.run import make_controller, make_trajectory
    from rppm_opt.studies.lab.calibrate import compare, measured_figures
    from rppm_opt.studies.lab.experiments import THESIS_HYBRID, THESIS_PID

    with computing():
        positive("--duration", duration)
        if duration > MAX_DURATION:
            raise OptionValueError(
                "--duration", duration, f"at most {MAX_DURATION:g} s (the log keeps every cycle)"
            )
        if seed < 0:
            raise OptionValueError("--seed", seed, "must be >= 0")
        if feedforward not in ("none", "model"):
            raise OptionValueError("--feedforward", feedforward, "choose none or model")
        if machine not in ("sim", "canopen-virtual", "canopen"):
            raise OptionValueError("--machine", machine, "choose sim, canopen-virtual or canopen")
        positive("--speed", speed)
        if plant not in ("calibrated", "ideal"):
            raise OptionValueError("--plant", plant, "choose calibrated or ideal")
        kw = {}
        if plant == "ideal":
            if machine == "canopen":
                raise OptionValueError("--plant", plant, "a real bus has no simulated plant")
            kw = {"plant": PlantParams.ideal(), "sensors": SensorParams.uncalibrated()}
        ff = None if feedforward == "none" else feedforward
        if preset is not None:
            with about("--preset", preset):
                robot = ro.RPPM.preset(preset)
        else:
            with about("--actuated", actuated):
                robot = ro.RPPM(mechanism=mechanism, actuated=joints_from_text(actuated))
        with about("--controller", controller):
            ctrl = make_controller(controller, ff)
        with about("--trajectory", trajectory):
            traj = make_trajectory(robot, trajectory, start_pose(robot))
        if out is not None:
            out = output_path("--out", out, folder=True)
        label = "simulating" if machine == "sim" else f"running on {machine}"
        if machine != "sim":
            from rppm_opt.runtime import run_on_bus

            kw.update(machine=machine, config=config)
        with progress_bar(label, "cycles") as progress:
            result = (simulate if machine == "sim" else run_on_bus)(
                robot,
                controller=ctrl,
                trajectory=traj,
                duration=duration,
                seed=seed,
                out_dir=out,
                progress=progress,
                feedforward=ff,
                speed=speed,
                **kw,
            )
        if machine != "sim":
            console.print(f"bus: {result.summary['bus']}", markup=False)
        paths = []
        if out is not None:
            paths = list(result.paths.values()) + (plot_run(result, out) if plots else [])
    # the thesis's figures where the run is one of its experiments (docs/reference.md section 7)
    layout = set(robot.actuated) if robot.mechanism == "6bar" else None
    reference = {
        ("pid", frozenset({"e1", "s2", "e2"})): THESIS_PID,
        ("hybrid", frozenset({"s1", "e1", "s2", "e2"})): THESIS_HYBRID,
    }.get((controller, frozenset(layout or ())))
    if speed != 1.0 or ff is not None:
        reference = None  # the thesis ran its own speed without a model
    print_summary(result.summary, console, reference)
    console.print(f"machine: {machine}", markup=False)
    if reference is not None and trajectory == "thesis":
        experiment = "pid" if controller == "pid" else "hybrid"
        print_thesis_figures(compare(experiment, measured_figures(result)), console)
    if "feedforward_status" in result.summary:
        s = result.summary
        where = (
            f" (first at t = {s['feedforward_exceeded_at_s']:.3f} s, "
            f"{s['feedforward_exceeded_joint']})"
            if s["feedforward_exceeded_at_s"] is not None
            else ""
        )
        console.print(
            f"model feed-forward: {s['feedforward_status']}{where}, peak torque ratio "
            f"{s['feedforward_max_ratio']:.3f}",
            markup=False,
        )
    if paths:
        console.print("wrote " + ", ".join(str(p) for p in paths), markup=False)
    return result.summary


@app.command(rich_help_panel=MACHINE)
def run(
    preset: Annotated[str, typer.Option(help="a named layout (see `presets`)")] = "6bar",
    controller: Annotated[
        str,
        typer.Option(
            help="pid, hybrid (the thesis's laws), ctc (computed torque), preload (ctc with "
            "an internal preload), hybrid-internal (force loop on the internal forces), mpc"
        ),
    ] = "pid",
    trajectory: Annotated[str, typer.Option(help="thesis or hold")] = "thesis",
    duration: Annotated[
        float, float_option(f"run length (s), > 0, at most {MAX_DURATION:g}")
    ] = 59.0,
    seed: Annotated[int, int_option("seed of the simulated sensors (>= 0)")] = 0,
    out: Annotated[Path, typer.Option(help="folder for log.parquet, summary.json, plots")] = Path(
        "runs/latest"
    ),
    plots: Annotated[bool, typer.Option(help="write the thesis-style figures")] = True,
    feedforward: Annotated[
        str, typer.Option(help="none (the thesis's laws) or model (inverse-dynamics torques)")
    ] = "none",
    speed: Annotated[
        float,
        float_option("trajectory speed factor, > 0 (same path; --duration in its own time)"),
    ] = 1.0,
    machine: Annotated[
        str,
        typer.Option(help="sim, canopen-virtual (simulated CANopen nodes) or canopen (real bus)"),
    ] = "sim",
    config: Annotated[
        Path | None, typer.Option(help="bus configuration (TOML) for --machine canopen")
    ] = None,
    plant: Annotated[
        str,
        typer.Option(
            help="simulated plant: calibrated (errs like the lab) or ideal (rigid, no lag)"
        ),
    ] = "calibrated",
) -> None:
    """Run a controller on the machine (simulated by default); the summary beside the thesis's."""
    summary = run_command(
        preset=preset,
        controller=controller,
        trajectory=trajectory,
        duration=duration,
        seed=seed,
        out=out,
        plots=plots,
        feedforward=feedforward,
        speed=speed,
        machine=machine,
        config=config,
        plant=plant,
    )
    if summary["stop_reason"] != "completed":
        raise typer.Exit(code=1)
