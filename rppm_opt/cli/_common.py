"""What every command shares: the app, the consoles, tables, errors and common options.

A command module imports :data:`app` from here and decorates its function with
``@app.command(rich_help_panel=...)``; see :mod:`rppm_opt.cli`. A failed command is
reported in one place, the app's command group: the message on stderr, exit code 2 (1 for
an unexpected exception), and for a command given ``--json`` the JSON object of
:func:`error_report` on stdout (``{"error", "type", "option", "value"}``).
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import math
import os
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated

import numpy as np

import rppm_opt as ro
from rppm_opt.errors import MissingExtraError, OptionValueError, RPPMError

try:
    import matplotlib
    import typer
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
    from rich.table import Table
    from rich.text import Text
    from typer.core import TyperGroup
except ImportError as exc:
    raise MissingExtraError.of(exc, "cli", "the rppm-opt command line") from exc

__all__ = [
    "ANALYSIS",
    "MACHINE",
    "PANELS",
    "TOOLS",
    "CommandError",
    "about",
    "app",
    "at_pose",
    "axis_from_text",
    "computing",
    "console",
    "err_console",
    "error_report",
    "fail",
    "finite",
    "float_option",
    "heading",
    "int_option",
    "joints_from_text",
    "limits_from_text",
    "modes_from_text",
    "number",
    "numbers",
    "output_path",
    "positive",
    "print_json",
    "progress_bar",
    "robot_from_options",
    "table",
]

#: The base class of every usage error typer raises while parsing options (``BadParameter``,
#: an unknown option, a missing value); typer exports only ``BadParameter`` of them.
_UsageFailure: type[Exception] = next(
    c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException"
)
#: ``ctx.meta`` key under which the command group keeps the arguments of a command given
#: ``--json`` (the meta dict is shared with the command's own context).
_JSON_ARGS = "rppm_opt.cli.json_args"


class CommandError(typer.Exit):
    """A command that failed with a message: exit code 2; ``error`` is the exception (or
    text) the message came from, for the ``--json`` report (:func:`error_report`)."""

    def __init__(self, error: Exception | str) -> None:
        super().__init__(code=2)
        self.error = error


def error_report(exc: Exception | str, option: str | None = None, value=None) -> dict:
    """The JSON object a ``--json`` command prints on stdout when it fails.

    ``{"error": message, "type": class name, "option": flag or None, "value": value given or
    None}``; an :class:`~rppm_opt.errors.OptionValueError` fills ``option`` and ``value``.
    """
    if isinstance(exc, OptionValueError):
        option, value = exc.option, exc.value
    kind = type(exc).__name__ if isinstance(exc, BaseException) else "error"
    return {"error": str(exc), "type": kind, "option": option, "value": value}


def _takes_json(command) -> bool:
    return any("--json" in getattr(p, "opts", ()) for p in command.params)


def _given(args: list[str], flags: list[str]) -> str | None:
    """The text last given to one of ``flags`` in ``args`` (``--x v`` or ``--x=v``)."""
    value = None
    for k, token in enumerate(args):
        if token == "--":
            break
        name, eq, text = token.partition("=")
        if name in flags:
            value = text if eq else (args[k + 1] if k + 1 < len(args) else None)
    return value


def _usage_report(exc: Exception, args: list[str]) -> dict:
    """:func:`error_report` of a usage error typer raised (the flag from its parameter)."""
    param = getattr(exc, "param", None)
    flags = [o for o in getattr(param, "opts", ()) if o.startswith("--")]
    option = flags[0] if flags else getattr(exc, "option_name", None)
    value = _given(args, flags) if flags else None
    message = exc.format_message() if hasattr(exc, "format_message") else str(exc)
    return {"error": message, "type": type(exc).__name__, "option": option, "value": value}


class _Commands(TyperGroup):
    """The command group: the one place a failed command is reported.

    A command ends in error through :func:`fail` (directly or by :func:`computing`), an
    option typer cannot parse, a named library error that escapes, or an unexpected
    exception. The message goes to stderr as always; a command given ``--json`` also prints
    :func:`error_report` as a JSON object on stdout (nothing else is on stdout then), so a
    script that parses stdout gets an answer either way. The exit code is non-zero: 2 for
    a named error or a bad option, 1 for an unexpected exception (its traceback on stderr).
    """

    def resolve_command(self, ctx, args):
        name, command, rest = super().resolve_command(ctx, args)
        if command is not None and _takes_json(command):
            head = rest[: rest.index("--")] if "--" in rest else rest
            if "--json" in head:
                ctx.meta[_JSON_ARGS] = list(rest)
        return name, command, rest

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except CommandError as exc:
            args = ctx.meta.get(_JSON_ARGS)
            if args is not None:
                print_json(error_report(exc.error))
            raise
        except (typer.Exit, typer.Abort):
            raise
        except RPPMError as exc:  # a named error a command did not catch: the same report
            args = ctx.meta.get(_JSON_ARGS)
            failure = fail(exc)
            if args is not None:
                print_json(error_report(exc))
            raise failure from None
        except Exception as exc:
            args = ctx.meta.get(_JSON_ARGS)
            if args is not None:
                if isinstance(exc, _UsageFailure):
                    print_json(_usage_report(exc, args))
                else:  # a bug: the class named here, the traceback on stderr
                    kind = type(exc).__name__
                    print_json({"error": f"{kind}: {exc}", "type": kind, "option": None,
                                "value": None})  # fmt: skip
            raise


app = typer.Typer(
    cls=_Commands,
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


def fail(exc: Exception | str) -> CommandError:
    """Print ``exc`` as an error on stderr (its text verbatim) and return the exit to raise;
    with ``--json`` the command group also prints it on stdout (see ``_Commands``)."""
    err_console.print(Text.assemble(("error:", "bold red"), " ", str(exc)))
    return CommandError(exc)


def _flush_c_stdio() -> None:
    # C libraries buffer their stdout; flush it before fd 1 changes
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).fflush(None)


@contextlib.contextmanager
def computing() -> Iterator[None]:
    """Run library code: its errors become a readable exit, its stray output goes to stderr.

    While the block runs, file descriptor 1 points at stderr, so whatever a C library writes
    there (HiGHS prints its banner to stdout) cannot get into a table or a ``--json``
    document; the command prints its results after the block. A :class:`RPPMError`, a
    ``ValueError`` or an ``OSError`` (an unwritable output path) ends the command with exit
    code 2 and its message on stderr (with ``--json`` also the error object on stdout, see
    :func:`error_report`).
    """
    sys.stdout.flush()
    _flush_c_stdio()
    try:
        saved = os.dup(1)
    except OSError:  # no fd 1 (embedded): nothing to protect
        saved = None
    if saved is not None:
        os.dup2(2, 1)
    try:
        yield
    except (RPPMError, ValueError, OSError) as exc:
        raise fail(exc) from None
    finally:
        if saved is not None:
            _flush_c_stdio()
            os.dup2(saved, 1)
            os.close(saved)


def print_json(data) -> None:
    """Print ``data`` as strict JSON on stdout: NaN and infinities become ``null``."""

    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {str(k): clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        if isinstance(v, np.ndarray):
            return clean(v.tolist())
        if isinstance(v, np.generic):
            return clean(v.item())
        return v

    sys.stdout.write(json.dumps(clean(data), indent=2, allow_nan=False, default=str) + "\n")
    sys.stdout.flush()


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


# ---------------------------------------------------------------- option values
def finite(option: str, value: float) -> float:
    """``value`` if it is a finite number, else a named error."""
    if not math.isfinite(value):
        raise OptionValueError(option, value, "must be a finite number")
    return value


def positive(option: str, value: float, zero: bool = False) -> float:
    """A finite ``value`` > 0 (>= 0 with ``zero``), else a named error."""
    finite(option, value)
    if value < 0 or (value == 0 and not zero):
        raise OptionValueError(option, value, f"must be {'>= 0' if zero else '> 0'}")
    return value


def number(option: str, text: str, whole: str | None = None) -> float:
    """One finite number from the text ``text`` (part of the option value ``whole``)."""
    whole = text if whole is None else whole
    try:
        value = float(text)
    except ValueError:
        raise OptionValueError(option, whole, f"{text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise OptionValueError(option, whole, f"{text.strip()!r} is not a finite number")
    return value


def numbers(option: str, text: str) -> list[float]:
    """Comma-separated finite numbers, e.g. ``"4.2"`` or ``"4.2,4.2,3"``."""
    parts = text.split(",")
    if not text.strip() or any(not p.strip() for p in parts):
        raise OptionValueError(option, text, "give comma-separated numbers, e.g. 4.2 or 4.2,3,3")
    return [number(option, p, text) for p in parts]


def limits_from_text(text: str, option: str = "--tau-max"):
    """``--tau-max``: one value >= 0, or a comma-separated one per actuated joint."""
    vals = numbers(option, text)
    if any(v < 0 for v in vals):
        raise OptionValueError(option, text, "torque limits are magnitudes, they must be >= 0")
    return vals[0] if len(vals) == 1 else np.array(vals)


def modes_from_text(text: str | None) -> tuple[int, ...] | None:
    """``--modes``: -1 or 1 per branch, comma separated."""
    if text is None:
        return None
    parts = [p.strip() for p in text.split(",")]
    if any(p not in ("-1", "1", "+1") for p in parts):
        raise OptionValueError(
            "--modes", text, "give -1 or 1 for each branch, comma separated, e.g. -1,-1,-1"
        )
    return tuple(int(p) for p in parts)


def joints_from_text(text: str, option: str = "--actuated") -> tuple[str, ...]:
    """``--actuated``: joint names, comma separated."""
    parts = tuple(p.strip() for p in text.split(","))
    if any(not p for p in parts):
        raise OptionValueError(option, text, "give joint names, comma separated, e.g. s1,s2,s3")
    return parts


def axis_from_text(option: str, text: str, max_points: int = 100_000) -> np.ndarray:
    """A grid axis: ``"start:stop:num"`` (inclusive, like ``linspace``) or ``"a,b,c"``."""
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise OptionValueError(option, text, "give start:stop:num or comma-separated values")
        start, stop = number(option, parts[0], text), number(option, parts[1], text)
        try:
            num = int(parts[2])
        except ValueError:
            raise OptionValueError(
                option, text, f"the number of points {parts[2].strip()!r} is not a whole number"
            ) from None
        if not 1 <= num <= max_points:
            raise OptionValueError(option, text, f"the number of points must be 1-{max_points}")
        return np.linspace(start, stop, num)
    return np.array(numbers(option, text))


@contextlib.contextmanager
def about(option: str, value) -> Iterator[None]:
    """Name ``option`` and quote ``value`` in any library error raised inside the block."""
    try:
        yield
    except OptionValueError:
        raise
    except (RPPMError, ValueError) as exc:
        raise OptionValueError(option, value, str(exc)) from exc


def output_path(option: str, path: Path, folder: bool = False) -> Path:
    """``path`` (a folder with ``folder``, else a file) after making sure it can be written."""
    target = path if folder else path.parent
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OptionValueError(option, str(path), f"cannot create {str(target)!r}: "
                               f"{exc.strerror or exc}") from None  # fmt: skip
    try:  # root passes os.access everywhere; creating a file is the real test
        with tempfile.TemporaryFile(dir=target):
            pass
    except OSError as exc:
        raise OptionValueError(
            option, str(path), f"cannot write in {str(target)!r}: {exc.strerror or exc}"
        ) from None
    if not folder and path.is_dir():
        raise OptionValueError(option, str(path), "is a folder; give a file name")
    return path


def _parse_float(value) -> float:
    """typer parser of every float option: a finite number, or an error quoting the text."""
    if isinstance(value, int | float):
        v = float(value)
    else:
        try:
            v = float(value)
        except ValueError:
            raise typer.BadParameter(f"{value!r} is not a number") from None
    if not math.isfinite(v):
        raise typer.BadParameter(f"{value!r} is not a finite number")
    return v


def _parse_int(value) -> int:
    """typer parser of every integer option: a whole number, or an error quoting the text."""
    if isinstance(value, int):
        return value
    try:
        return int(value)
    except ValueError:
        raise typer.BadParameter(f"{value!r} is not a whole number") from None


def float_option(help: str, **kwargs) -> typer.models.OptionInfo:
    """A float option whose bad values ('abc', 'nan', 'inf') name the flag and the text."""
    return typer.Option(help=help, parser=_parse_float, metavar="<float>", **kwargs)


def int_option(help: str, **kwargs) -> typer.models.OptionInfo:
    """An integer option whose bad values ('1.5', 'x') name the flag and the text."""
    return typer.Option(help=help, parser=_parse_int, metavar="<int>", **kwargs)


# ---------------------------------------------------------------- shared options
Preset = Annotated[str | None, typer.Option(help="a named layout, e.g. 8bar-a (see `presets`)")]
Mechanism = Annotated[str, typer.Option(help="5bar, 6bar or 8bar")]
Actuated = Annotated[str, typer.Option(help="actuated joints, comma separated")]
Modes = Annotated[str | None, typer.Option(help="working mode per branch, e.g. -1,-1,-1")]
X = Annotated[float, float_option("platform centre x (m)")]
Y = Annotated[float, float_option("platform centre y (m)")]
Phi = Annotated[float, float_option("platform orientation (rad)")]
TauMax = Annotated[
    str, typer.Option(help="torque limit (N m): one value, or one per actuated joint")
]
AsJson = Annotated[bool, typer.Option("--json", help="print JSON for scripts")]


def robot_from_options(preset, mechanism, actuated, modes) -> ro.RPPM:
    """The robot of ``--preset`` or of ``--mechanism``/``--actuated``/``--modes``."""
    modes_t = modes_from_text(modes)
    if preset is not None:
        if preset not in ro.PRESETS:
            raise OptionValueError("--preset", preset, f"choose one of {', '.join(ro.PRESETS)}")
        mechanism = ro.PRESETS[preset].mechanism
    elif mechanism not in ("5bar", "6bar", "8bar"):
        raise OptionValueError("--mechanism", mechanism, "choose 5bar, 6bar or 8bar")
    branches = 3 if mechanism == "8bar" else 2
    if modes_t is not None and len(modes_t) != branches:
        raise OptionValueError(
            "--modes", modes, f"give one mode per branch of the {mechanism} ({branches})"
        )
    if preset is not None:
        with about("--preset", preset):
            return ro.RPPM.preset(preset, modes=modes_t)
    joints = joints_from_text(actuated)
    with about("--actuated", actuated):
        return ro.RPPM(mechanism=mechanism, actuated=joints, modes=modes_t)


def at_pose(preset, mechanism, actuated, modes, x, y, phi, tau_max):
    """The command's robot, pose, wrench matrix there and torque limits (may raise).

    Each option is checked by itself first (a named error quoting it); what only the
    combination decides (a pose out of reach of this layout) is the library's error.
    """
    for option, value in (("--x", x), ("--y", y), ("--phi", phi)):
        finite(option, value)
    limits = limits_from_text(tau_max)
    robot = robot_from_options(preset, mechanism, actuated, modes)
    pose = ro.Pose(x, y, phi)
    a = robot.wrench_matrix(pose)
    if np.ndim(limits) == 1 and len(limits) != a.shape[1]:
        raise OptionValueError(
            "--tau-max", tau_max, f"give one value or {a.shape[1]} (one per actuated joint "
            f"{', '.join(robot.actuated)}), not {len(limits)}",
        )  # fmt: skip
    return robot, pose, a, limits
