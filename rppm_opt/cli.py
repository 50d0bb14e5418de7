"""The ``rppm-opt`` command line: thin over models, problems and runtime."""

from __future__ import annotations

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

import rppm_opt as ro

app = typer.Typer(
    help="Force capability, optimal torque distribution and control of the RPPM.",
    no_args_is_help=True,
    add_completion=False,
)
console = Console()

THESIS_POSE = ro.Pose(0.25, 0.18, -np.pi / 12)


def _table(title: str, columns: list[str], rows, fmt: str = "{:.4f}") -> Table:
    t = Table(title=title, title_justify="left")
    for c in columns:
        t.add_column(c, justify="right")
    for row in rows:
        t.add_row(*[fmt.format(v) if isinstance(v, float) else str(v) for v in row])
    return t


def print_model_report(robot: ro.RPPM, pose: ro.Pose) -> None:
    """Joint angles, wrists, the wrench matrix and its conditioning, and the FDS at ``pose``."""
    console.rule(f"[bold]{robot!r} at {pose}")
    q = robot.ik(pose)
    rows = []
    for j in robot.branches:
        w = robot.wrists(pose)[robot.branches.index(j)]
        rows.append(
            (
                f"branch {j}",
                q[f"s{j}"],
                q[f"e{j}"],
                q.get(f"w{j}", float("nan")),
                float(w[0]),
                float(w[1]),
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
    minimal = ro.RPPM(mechanism="8bar", actuated=("s1", "s2", "s3"), modes=robot.modes)
    sensed = {k: q[k] for k in minimal.actuated}
    sols = minimal.fk(sensed)
    rows = [
        (i + 1, p.x, p.y, p.phi, "<- this pose" if p.distance(pose) < 1e-9 else "")
        for i, p in enumerate(sols)
    ]
    console.print(
        _table(
            f"Forward solutions of the 8-bar sensing only s1 s2 s3 ({len(sols)} real)",
            ["#", "x (m)", "y (m)", "phi (rad)", ""],
            rows,
        )
    )


@app.command()
def demo() -> None:
    """The main job: the thesis machine at the thesis pose."""
    print_model_report(ro.RPPM.thesis(), THESIS_POSE)


@app.command()
def version() -> None:
    """Print the version."""
    console.print(ro.__version__)


if __name__ == "__main__":  # pragma: no cover
    app()
