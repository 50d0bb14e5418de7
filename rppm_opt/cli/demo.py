"""``rppm-opt demo``: the thesis machine at the thesis pose, Chapter 5 reproduced.

It prints the model report (inverse displacement solution, wrench matrix, conditioning,
forward solutions), the thesis's Tables 5.1-5.2 beside rppm_opt's values
(:func:`rppm_opt.studies.chapter5.chapter5_rows`), writes the Chapter 5 figures, and ends with a
short simulated hybrid run holding a load (:func:`rppm_opt.studies.demo.hybrid_demo`)
and its figures (:func:`rppm_opt.figures.run.plot_hybrid`):

- ``force_polygons.png``, ``torques_vs_angle.png`` (thesis Figs 5.1-5.7);
- ``hybrid_sensed_torques.png``, ``hybrid_distribution.png``, ``hybrid_wrench.png``;
- the run plots of :mod:`rppm_opt.figures.run`, prefixed ``hybrid_``; the run's log and
  ``summary.json`` under ``hybrid_run/``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import matplotlib.pyplot as plt
import typer
from rich.table import Table
from rich.text import Text

import rppm_opt as ro
from rppm_opt.cli._common import (
    MACHINE,
    app,
    computing,
    console,
    err_console,
    heading,
    output_path,
    table,
)
from rppm_opt.studies.demo import DEMO_LOAD, DEMO_TAU_MAX, hybrid_demo

__all__ = [
    "demo",
    "print_chapter5_table",
    "print_hybrid_demo",
    "print_model_report",
    "run_hybrid_demo",
    "write_chapter5_figures",
]


def print_model_report(robot: ro.RPPM, pose: ro.Pose) -> None:
    """Joint angles, wrists, the wrench matrix and its conditioning, and the FDS at ``pose``."""
    with computing():
        q = robot.ik(pose)
        wrists = robot.wrists(pose)
        a = robot.wrench_matrix(pose)
        cond = robot.conditioning(pose)
        sols = None
        if robot.mechanism == "8bar":
            minimal = ro.RPPM(mechanism="8bar", actuated=("s1", "s2", "s3"), modes=robot.modes)
            sols = minimal.fk({k: q[k] for k in minimal.actuated})
    heading(f"{robot!r} at {pose}")
    rows = []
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
        table(
            "Inverse displacement solution (rad, m)",
            ["", "shoulder", "elbow", "wrist", "wrist x", "wrist y"],
            rows,
        )
    )
    labels = ("fx (N)", "fy (N)", "mz (N m)")[: a.shape[0]]
    console.print(
        table(
            "Wrench matrix [$'*] (per N m of joint torque)",
            ["", *robot.actuated],
            [(lab, *map(float, row)) for lab, row in zip(labels, a, strict=True)],
        )
    )
    console.print(
        f"conditioning: inverse condition number {cond.inverse_condition:.4f}, "
        f"smallest branch |sin t2| {cond.branch_sine:.4f}"
    )
    if sols is not None:
        rows = [
            (i + 1, p.x, p.y, p.phi, "<- this pose" if p.distance(pose) < 1e-9 else "")
            for i, p in enumerate(sols)
        ]
        console.print(
            table(
                f"Forward solutions sensing only s1, s2, s3 ({len(sols)} real)",
                ["#", "x (m)", "y (m)", "phi (rad)", ""],
                rows,
            )
        )


def print_chapter5_table() -> list:
    """The thesis's Tables 5.1 and 5.2 beside rppm_opt's values."""
    from rppm_opt.studies.chapter5 import chapter5_rows

    with computing():
        rows = chapter5_rows()
    t = Table(
        title="Thesis Tables 5.1-5.2 at x = 0.25, y = 0.18, phi = -pi/12, tau_max = 4.2 N m",
        title_justify="left",
    )
    for c in ("quantity", "method", "thesis", "rppm_opt", "diff", "what rppm_opt reports"):
        t.add_column(c, justify="left" if c in ("method", "what rppm_opt reports") else "right")
    for r in rows:
        diff = "" if r.thesis is None else f"{100 * r.relative_difference:+.2f} %"
        t.add_row(
            r.quantity,
            r.method,
            "" if r.thesis is None else f"{r.thesis:g}",
            f"{r.value:.3f}",
            diff,
            r.note,
        )
    console.print(t)
    console.print(
        "The thesis's moment figures sit between the pure-moment capacity and the largest "
        "|mz| of each method's capability set: they were read off a sampled moment shading "
        "over the force polygon, not at fx = fy = 0."
    )
    return rows


def write_chapter5_figures(out: Path) -> list[Path]:
    """Force polygons with moment shading and torques vs load angle (thesis Figs 5.1-5.7)."""
    from rppm_opt.figures.capability import plot_force_polygons, plot_torques_vs_angle
    from rppm_opt.studies.chapter5 import THESIS_POSE, THESIS_TAU_MAX, chapter5_robots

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
    plt.close(fig)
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
    plt.close(fig)
    return paths


def run_hybrid_demo(out_dir: Path, duration: float = 5.0, seed: int = 0) -> dict:
    """Run :func:`~rppm_opt.studies.demo.hybrid_demo` and write its figures.

    Args:
        out_dir: Where the PNGs and ``hybrid_run/`` go (created).
        duration: Simulated seconds (the motion takes 0.5-4.5 s).
        seed: The simulated sensors' seed.

    Returns:
        The run's summary, with ``plots`` (the PNG names) and ``external_load``.
    """
    from rppm_opt.figures.run import plot_hybrid, plot_run

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run = hybrid_demo(duration=duration, seed=seed, out_dir=out / "hybrid_run")
    paths = []
    for name, fig in plot_hybrid(run.log, limit=DEMO_TAU_MAX).items():
        path = out / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    for path in plot_run(run, out / "hybrid_run"):
        target = out / f"hybrid_{path.name}"
        path.replace(target)
        paths.append(target)
    summary = dict(run.summary)
    summary["plots"] = [p.name for p in paths]
    summary["external_load"] = list(DEMO_LOAD)
    return summary


def print_hybrid_demo(out: Path) -> dict:
    """A short simulated hybrid run of the 8-bar holding a load, with its figures."""
    heading(
        "Hybrid position/force control, min-max distribution in the loop "
        "(the calibrated simulated machine)"
    )
    with err_console.status("simulating the 8-bar (all six actuated) holding a load"), computing():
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
            "cycle compute, machine I/O apart, p50 / p99 (us), period 1000",
            f"{s['cycle_compute_us']['p50']:.0f} / {s['cycle_compute_us']['p99']:.0f}",
        ),
        ("max joint error (rad)", f"{s['max_joint_error_rad']:.4f}"),
        ("stop", s["stop_reason"]),
    ]
    console.print(
        table(f"{s['duration_s']:.0f} s simulated, {s['cycles']} cycles", ["", "value"], rows)
    )
    for name in s.get("plots", []):
        console.print(Text(f"wrote {out / name}"))
    return s


@app.command(rich_help_panel=MACHINE)
def demo(
    out: Annotated[Path, typer.Option(help="folder for the figures")] = Path("out/demo"),
) -> None:
    """The main job: the thesis machine at the thesis pose, Chapter 5 reproduced."""
    from rppm_opt.studies.chapter5 import THESIS_POSE

    with computing():
        out = output_path("--out", out, folder=True)
    print_model_report(ro.RPPM.thesis(), THESIS_POSE)
    print_chapter5_table()
    with err_console.status("drawing the Chapter 5 figures"), computing():
        paths = write_chapter5_figures(out)
    for p in paths:
        console.print(Text(f"wrote {p}"))
    print_hybrid_demo(out)
