"""What every command shares: the app, the consoles, tables, errors and common options.

A command module imports :data:`app` from here and decorates its function with
``@app.command(rich_help_panel=...)``; see :mod:`rppm_opt.cli`.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator
from typing import Annotated

import matplotlib
import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table
from rich.text import Text

import rppm_opt as ro

__all__ = [
    "ANALYSIS",
    "MACHINE",
    "PANELS",
    "TOOLS",
    "app",
    "at_pose",
    "console",
    "err_console",
    "fail",
    "heading",
    "limits_from_text",
    "progress_bar",
    "robot_from_options",
    "table",
]

app = typer.Typer(
    help="Force capability, optimal torque distribution and control of the RPPM.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

#: Help panels the commands are grouped in (``@app.command(rich_help_panel=ANALYSIS)``).
ANALYSIS = "Analysis"
MACHINE = "The machine"
TOOLS = "Tools"
#: The order ``rppm-opt --help`` lists the panels in.
PANELS = (MACHINE, ANALYSIS, TOOLS)

# A pipe or a CI log gets wide tables rather than rich's 80-column default. Markup is off:
# text is printed verbatim, so a value such as "[nan, 1.0]" in a message or a cell is never
# taken for a style tag; styled text is built with `rich.text.Text` (see `heading`).
console = Console(width=None if sys.stdout.isatty() else 130, markup=False)
# errors, progress and status lines go to stderr, so `--json` output on stdout always parses
err_console = Console(stderr=True, width=None if sys.stderr.isatty() else 130, markup=False)
matplotlib.use("Agg")  # the command line only writes figures to files


def table(title: str, columns: list[str], rows, fmt: str = "{:.4f}") -> Table:
    """A rich table; floats formatted with ``fmt``, everything else shown verbatim."""
    t = Table(title=Text(title), title_justify="left")
    for c in columns:
        t.add_column(Text(c), justify="right")
    for row in rows:
        t.add_row(*[Text(fmt.format(v) if isinstance(v, float) else str(v)) for v in row])
    return t


def heading(text: str) -> None:
    """A bold rule across the console, ``text`` verbatim."""
    console.rule(Text(text, style="bold"))


def fail(exc: Exception | str) -> typer.Exit:
    """Print ``exc`` as an error on stderr (its text verbatim) and return the exit to raise."""
    err_console.print(Text.assemble(("error:", "bold red"), " ", str(exc)))
    return typer.Exit(code=2)


@contextlib.contextmanager
def progress_bar(label: str, unit: str) -> Iterator[Callable[[int, int], None]]:
    """A transient rich bar on stderr; yields the ``progress(done, total)`` callback."""
    columns = (
        TextColumn(label, style="bold", markup=False),
        BarColumn(),
        TextColumn(f"{{task.completed}}/{{task.total}} {unit}", markup=False),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=err_console, transient=True) as bar:
        task = bar.add_task(label, total=None)
        yield lambda done, total: bar.update(task, completed=done, total=total)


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


def robot_from_options(preset, mechanism, actuated, modes) -> ro.RPPM:
    """The robot of ``--preset`` or of ``--mechanism``/``--actuated``/``--modes``."""
    modes_t = None if modes is None else tuple(int(m) for m in modes.split(","))
    if preset is not None:
        return ro.RPPM.preset(preset, modes=modes_t)
    return ro.RPPM(mechanism=mechanism, actuated=tuple(actuated.split(",")), modes=modes_t)


def limits_from_text(text: str):
    """``--tau-max``: one value or a comma-separated one per actuated joint."""
    vals = [float(v) for v in text.split(",")]
    return vals[0] if len(vals) == 1 else np.array(vals)


def at_pose(preset, mechanism, actuated, modes, x, y, phi, tau_max):
    """The command's robot, pose, wrench matrix there and torque limits (may raise)."""
    robot = robot_from_options(preset, mechanism, actuated, modes)
    pose = ro.Pose(x, y, phi)
    return robot, pose, robot.wrench_matrix(pose), limits_from_text(tau_max)
