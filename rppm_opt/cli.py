"""The ``rppm-opt`` command line: thin over models, problems and runtime."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import matplotlib
import numpy as np
import typer
from rich.console import Console
from rich.table import Table

import rppm_opt as ro

app = typer.Typer(
    help="Force capability, optimal torque distribution and control of the RPPM.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
# a pipe or a CI log gets wide tables rather than rich's 80-column default
console = Console(width=None if sys.stdout.isatty() else 130)
matplotlib.use("Agg")  # the command line only writes figures to files


def _table(title: str, columns: list[str], rows, fmt: str = "{:.4f}") -> Table:
    t = Table(title=title, title_justify="left")
    for c in columns:
        t.add_column(c, justify="right")
    for row in rows:
        t.add_row(*[fmt.format(v) if isinstance(v, float) else str(v) for v in row])
    return t


def _fail(exc: Exception) -> typer.Exit:
    console.print(f"[bold red]error:[/] {exc}")
    return typer.Exit(code=2)


# ---------------------------------------------------------------- shared options
Preset = Annotated[str | None, typer.Option(help="a named layout, e.g. 8bar-a (see `presets`)")]
Mechanism = Annotated[str, typer.Option(help="5bar, 6bar or 8bar")]
Actuated = Annotated[str, typer.Option(help="actuated joints, comma separated")]
Modes = Annotated[str | None, typer.Option(help="working mode per branch, e.g. -1,-1,-1")]
X = Annotated[float, typer.Option(help="platform centre x (m)")]
Y = Annotated[float, typer.Option(help="platform centre y (m)")]
Phi = Annotated[float, typer.Option(help="platform orientation (rad)")]
TauMax = Annotated[
    str, typer.Option(help="torque limit (N m): one value, or one per actuated joint")
]
AsJson = Annotated[bool, typer.Option("--json", help="print JSON for scripts")]


def _robot(preset, mechanism, actuated, modes) -> ro.RPPM:
    modes_t = None if modes is None else tuple(int(m) for m in modes.split(","))
    if preset is not None:
        return ro.RPPM.preset(preset, modes=modes_t)
    return ro.RPPM(mechanism=mechanism, actuated=tuple(actuated.split(",")), modes=modes_t)


def _limits(text: str):
    vals = [float(v) for v in text.split(",")]
    return vals[0] if len(vals) == 1 else np.array(vals)


def _at_pose(preset, mechanism, actuated, modes, x, y, phi, tau_max):
    """The command's robot, pose, wrench matrix there and torque limits (may raise)."""
    robot = _robot(preset, mechanism, actuated, modes)
    pose = ro.Pose(x, y, phi)
    return robot, pose, robot.wrench_matrix(pose), _limits(tau_max)


# ---------------------------------------------------------------- reports
def print_model_report(robot: ro.RPPM, pose: ro.Pose) -> None:
    """Joint angles, wrists, the wrench matrix and its conditioning, and the FDS at ``pose``."""
    console.rule(f"[bold]{robot!r} at {pose}")
    q = robot.ik(pose)
    rows = []
    wrists = robot.wrists(pose)
    for k, j in enumerate(robot.branches):
        rows.append(
            (
                f"branch {j}",
                q[f"s{j}"],
                q[f"e{j}"],
                q.get(f"w{j}", "-"),
                float(wrists[k, 0]),
                float(wrists[k, 1]),
            )
        )
    console.print(
        _table(
            "Inverse displacement solution (rad, m)",
            ["", "shoulder", "elbow", "wrist", "wrist x", "wrist y"],
            rows,
        )
    )
    a = robot.wrench_matrix(pose)
    labels = ("fx (N)", "fy (N)", "mz (N m)")[: a.shape[0]]
    console.print(
        _table(
            "Wrench matrix [$'*] (per N m of joint torque)",
            ["", *robot.actuated],
            [(lab, *map(float, row)) for lab, row in zip(labels, a, strict=True)],
        )
    )
    cond = robot.conditioning(pose)
    console.print(
        f"conditioning: inverse condition number {cond.inverse_condition:.4f}, "
        f"smallest branch |sin t2| {cond.branch_sine:.4f}"
    )
    if robot.mechanism == "8bar":
        minimal = ro.RPPM(mechanism="8bar", actuated=("s1", "s2", "s3"), modes=robot.modes)
        sols = minimal.fk({k: q[k] for k in minimal.actuated})
        rows = [
            (i + 1, p.x, p.y, p.phi, "<- this pose" if p.distance(pose) < 1e-9 else "")
            for i, p in enumerate(sols)
        ]
        console.print(
            _table(
                f"Forward solutions sensing only s1, s2, s3 ({len(sols)} real)",
                ["#", "x (m)", "y (m)", "phi (rad)", ""],
                rows,
            )
        )


def print_chapter5_table() -> list:
    """The thesis's Tables 5.1 and 5.2 beside rppm_opt's values."""
    from rppm_opt.thesis import chapter5_rows

    rows = chapter5_rows()
    table = Table(
        title="Thesis Tables 5.1-5.2 at x = 0.25, y = 0.18, phi = -pi/12, tau_max = 4.2 N m",
        title_justify="left",
    )
    for c in ("quantity", "method", "thesis", "rppm_opt", "diff", "what rppm_opt reports"):
        table.add_column(c, justify="left" if c in ("method", "what rppm_opt reports") else "right")
    for r in rows:
        diff = "" if r.thesis is None else f"{100 * r.relative_difference:+.2f} %"
        table.add_row(
            r.quantity,
            r.method,
            "" if r.thesis is None else f"{r.thesis:g}",
            f"{r.value:.3f}",
            diff,
            r.note,
        )
    console.print(table)
    console.print(
        "The thesis's moment figures sit between the pure-moment capacity and the largest "
        "|mz| of each method's capability set: they were read off a sampled moment shading "
        "over the force polygon, not at fx = fy = 0."
    )
    return rows


def write_chapter5_figures(out: Path) -> list[Path]:
    """Force polygons with moment shading and torques vs load angle (thesis Figs 5.1-5.7)."""
    from rppm_opt.plotting import plot_force_polygons, plot_torques_vs_angle
    from rppm_opt.thesis import THESIS_POSE, THESIS_TAU_MAX, chapter5_robots

    out.mkdir(parents=True, exist_ok=True)
    nonred, full = chapter5_robots()
    fig = plot_force_polygons(
        full,
        THESIS_POSE,
        THESIS_TAU_MAX,
        methods=("nonredundant", "pinv", "pnorm_bfgs", "minmax"),
        nonredundant=nonred,
    )
    paths = [out / "force_polygons.png"]
    fig.savefig(paths[-1], dpi=110)
    a3, a6 = nonred.wrench_matrix(THESIS_POSE), full.wrench_matrix(THESIS_POSE)
    fig = plot_torques_vs_angle(
        [
            ("nonredundant", a3, nonred.actuated),
            ("pinv", a6, full.actuated),
            ("pnorm_bfgs", a6, full.actuated),
            ("minmax", a6, full.actuated),
        ],
        THESIS_TAU_MAX,
        title="Joint torques at capacity vs load angle (mz = 0)",
    )
    paths.append(out / "torques_vs_angle.png")
    fig.savefig(paths[-1], dpi=110)
    return paths


# ---------------------------------------------------------------- commands
@app.command()
def demo(
    out: Annotated[Path, typer.Option(help="folder for the figures")] = Path("out/demo"),
) -> None:
    """The main job: the thesis machine at the thesis pose, Chapter 5 reproduced."""
    from rppm_opt.thesis import THESIS_POSE

    print_model_report(ro.RPPM.thesis(), THESIS_POSE)
    print_chapter5_table()
    with console.status("drawing the Chapter 5 figures"):
        paths = write_chapter5_figures(out)
    for p in paths:
        console.print(f"wrote {p}")
    print_hybrid_demo(out)


def print_hybrid_demo(out: Path) -> dict:
    """A short simulated hybrid run of the 8-bar holding a load, with its figures."""
    from rppm_opt.runtime.demo import DEMO_LOAD, run_hybrid_demo

    console.rule("[bold]Hybrid position/force control, min-max distribution in the loop")
    with console.status("simulating the 8-bar (all six actuated) holding a load"):
        s = run_hybrid_demo(out)
    held = [-v for v in s["mean_measured_wrench"]]
    rows = [
        ("external load fx, fy (N), mz (N m)", " ".join(f"{v:g}" for v in DEMO_LOAD)),
        ("held, as the wrist cells measure it", " ".join(f"{v:.2f}" for v in held)),
        (
            "peak distribution torque, min-max / pinv (N m)",
            f"{s['peak_tau_des_nm']:.3f} / {s['peak_tau_pinv_nm']:.3f}",
        ),
        (
            "distribution solve p50 / p99 (us)",
            f"{s['dist_solve_us']['p50']:.0f} / {s['dist_solve_us']['p99']:.0f}",
        ),
        (
            "whole cycle p50 / p99 (us), period 1000",
            f"{s['cycle_compute_us']['p50']:.0f} / {s['cycle_compute_us']['p99']:.0f}",
        ),
        ("max joint error (rad)", f"{s['max_joint_error_rad']:.4f}"),
        ("stop", s["stop_reason"]),
    ]
    console.print(
        _table(f"{s['duration_s']:.0f} s simulated, {s['cycles']} cycles", ["", "value"], rows)
    )
    for name in s.get("plots", []):
        console.print(f"wrote {out / name}")
    return s


@app.command()
def presets() -> None:
    """List the named actuation layouts."""
    rows = [
        (
            name,
            p.mechanism,
            " ".join(p.actuated),
            len(p.actuated) - (2 if p.mechanism == "5bar" else 3),
            p.description,
        )
        for name, p in ro.PRESETS.items()
    ]
    console.print(_table("Presets", ["name", "mechanism", "actuated", "DOR", ""], rows))


@app.command()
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

    try:
        robot, pose, a, limits = _at_pose(preset, mechanism, actuated, modes, x, y, phi, tau_max)
        z = wrench_zonotope(a, limits)
        poly = z.slice(0.0)
    except (ro.RPPMError, ValueError) as exc:
        raise _fail(exc) from None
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
        "polygon_edge_joints_at_limit": [[names[i] for i in e] for e in poly.edge_joints_at_limit],
        "worst_case_force_n": worst_force(a, limits),
    }
    if a.shape[0] == 3:
        result["pure_moment_nm"] = list(z.moment_capacity())
        result["max_moment_nm"] = list(z.max_moment())
    if png is not None:
        from rppm_opt.plotting import plot_force_polygons

        methods = ("pinv", "minmax") if robot.dor > 0 else ("minmax",)
        png.parent.mkdir(parents=True, exist_ok=True)
        plot_force_polygons(robot, pose, limits, methods=methods).savefig(png, dpi=110)
        result["png"] = str(png)
    if as_json:
        print(json.dumps(result, indent=2))
        return
    console.rule(f"[bold]{robot!r} at {pose}")
    rows = [
        ("+fx / -fx (N)", *result["fx_capacity_n"]),
        ("+fy / -fy (N)", *result["fy_capacity_n"]),
    ]
    if a.shape[0] == 3:
        rows += [
            ("pure moment ccw / cw (N m)", *result["pure_moment_nm"]),
            ("largest |mz| in the set ccw / cw (N m)", *result["max_moment_nm"]),
        ]
    console.print(_table("Exact capability", ["", "+", "-"], rows, fmt="{:.3f}"))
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
        _table(
            "Force polygon at mz = 0 (vertex, then the joints at a limit on "
            "the edge to the next vertex)",
            ["#", "fx (N)", "fy (N)", "at limit"],
            rows,
            fmt="{:.3f}",
        )
    )
    if png is not None:
        console.print(f"wrote {png}")


@app.command()
def distribute(
    fx: Annotated[float, typer.Option(help="required force x (N)")] = 20.0,
    fy: Annotated[float, typer.Option(help="required force y (N)")] = 0.0,
    mz: Annotated[float, typer.Option(help="required moment (N m)")] = 0.0,
    method: Annotated[str | None, typer.Option(help="one method; all of them when omitted")] = None,
    preset: Preset = None,
    mechanism: Mechanism = "8bar",
    actuated: Actuated = "s1,s2,s3,e1,e2,e3",
    modes: Modes = None,
    x: X = 0.25,
    y: Y = 0.18,
    phi: Phi = -np.pi / 12,
    tau_max: TauMax = "4.2",
    as_json: AsJson = False,
) -> None:
    """Joint torques for a required platform wrench, by every distribution method."""
    from rppm_opt.problems.distribution import METHODS
    from rppm_opt.problems.distribution import distribute as solve

    try:
        robot, pose, a, limits = _at_pose(preset, mechanism, actuated, modes, x, y, phi, tau_max)
        wrench = np.array([fx, fy, mz][: a.shape[0]])
        methods = (
            [method]
            if method
            else [m for m in METHODS if m != "nonredundant" or a.shape[0] == a.shape[1]]
        )
        results = {m: solve(a, wrench, limits, method=m) for m in methods}
    except (ro.RPPMError, ValueError) as exc:
        raise _fail(exc) from None
    if as_json:
        print(
            json.dumps(
                {
                    m: {
                        "tau": r.tau.tolist(),
                        "max_ratio": r.max_ratio,
                        "status": r.status.value,
                        "scale": r.scale,
                        "joints_at_limit": [robot.actuated[i] for i in r.joints_at_limit],
                        "solve_time_s": r.solve_time,
                        "backend": r.backend,
                    }
                    for m, r in results.items()
                },
                indent=2,
            )
        )
        return
    console.rule(f"[bold]{robot!r} at {pose}, wrench {wrench.tolist()}")
    rows = [
        (name, *(float(r.tau[i]) for r in results.values()))
        for i, name in enumerate(robot.actuated)
    ]
    rows += [
        ("max |tau|/limit", *(r.max_ratio for r in results.values())),
        ("status", *(r.status.value for r in results.values())),
        ("reachable fraction", *(r.scale for r in results.values())),
        ("solve time (us)", *(f"{1e6 * r.solve_time:.0f}" for r in results.values())),
    ]
    console.print(_table("Joint torques (N m)", ["", *results], rows))


BENCHMARKS = ("problems", "runtime", "hybrid", "sweep")


def _load_benchmark(name: str):
    """Import ``benchmarks/bench_<name>.py`` of this source checkout."""
    import importlib.util

    folder = Path(ro.__file__).resolve().parent.parent / "benchmarks"
    path = folder / f"bench_{name}.py"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: `rppm-opt bench` runs from a source checkout")
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))
    spec = importlib.util.spec_from_file_location(f"bench_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@app.command()
def bench(
    only: Annotated[
        list[str] | None, typer.Option(help=f"run only these: {', '.join(BENCHMARKS)}")
    ] = None,
    as_json: AsJson = False,
) -> None:
    """Measure the performance figures side by side in one run on this machine."""
    chosen = only or list(BENCHMARKS)
    unknown = sorted(set(chosen) - set(BENCHMARKS))
    if unknown:
        raise _fail(ValueError(f"unknown benchmark(s) {unknown}; choose from {BENCHMARKS}"))
    results: dict = {}
    for name in chosen:
        try:
            module = _load_benchmark(name)
        except FileNotFoundError as exc:
            results[name] = {"skipped": str(exc)}
            continue
        with console.status(f"benchmark {name}"):
            results[name] = module.run()
    flat = {
        f"{k}" if name == "problems" else f"{name}.{k}": v
        for name, res in results.items()
        for k, v in res.items()
    }
    if as_json:
        print(json.dumps(flat, indent=2, default=float))
        return
    console.print(
        _table(
            "Benchmarks (this machine, one run)",
            ["figure", "value"],
            [(k, v if isinstance(v, float) else str(v)) for k, v in flat.items()],
            fmt="{:.4g}",
        )
    )


@app.command()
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
        )
    except (ro.RPPMError, ValueError, KeyError) as exc:
        raise _fail(exc) from None
    console.print(f"wrote {nc} and {image}")


@app.command()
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
) -> None:
    """Run a controller on the simulated machine; print the summary beside the thesis's."""
    from rppm_opt.runtime.cli_run import run_command

    try:  # bad settings are readable errors; a run that stops still writes its log
        summary = run_command(
            preset=preset,
            controller=controller,
            trajectory=trajectory,
            duration=duration,
            seed=seed,
            out=out,
            plots=plots,
            console=console,
        )
    except (ro.RPPMError, ValueError) as exc:
        raise _fail(exc) from None
    if summary["stop_reason"] != "completed":
        raise typer.Exit(code=1)


@app.command()
def version() -> None:
    """Print the version."""
    console.print(ro.__version__)


if __name__ == "__main__":  # pragma: no cover
    app()
