"""``rppm-opt feedforward``: what the model's feed-forward buys on the simulated machine.

Runs :func:`rppm_opt.studies.lab.calibrate.feedforward_comparison`: the thesis's PID and hybrid
experiments along the whole thesis trajectory at 1x, 2x and 3x its speed, each with the
thesis's law alone and with the model's feed-forward, on the calibrated machine; every row
is cached as JSON in ``--cache`` (keyed by the machine's parameters), so a repeat prints at
once.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from rppm_opt.cli._common import (
    MACHINE,
    app,
    computing,
    console,
    err_console,
    fail,
    float_option,
    numbers,
    print_json,
    table,
)
from rppm_opt.errors import OptionValueError

__all__ = ["feedforward"]

_COLUMNS = ("controller", "speed", "feedforward", "stop", "joint rad", "x mm", "y mm",
            "phi rad", "V max", "wrist N", "ff ratio")  # fmt: skip


def _speeds(text: str) -> tuple[float, ...]:
    vals = tuple(numbers("--speeds", text))
    if any(v <= 0 for v in vals):
        raise OptionValueError("--speeds", text, "give positive speed factors, e.g. 1,2,3")
    return vals


@app.command(rich_help_panel=MACHINE)
def feedforward(
    controller: Annotated[str, typer.Option(help="pid, hybrid or both")] = "both",
    speeds: Annotated[str, typer.Option(help="trajectory speed factors, e.g. 1,2,3")] = "1,2,3",
    duration: Annotated[
        float, float_option("how much of the trajectory, in its own time (s)")
    ] = 59.0,
    cache: Annotated[Path, typer.Option(help="folder caching each run's row")] = Path(
        "benchmarks/calibration"
    ),
    as_json: Annotated[bool, typer.Option("--json", help="print the rows as JSON")] = False,
) -> None:
    """Max tracking errors with and without the model's feed-forward at 1x, 2x, 3x speed."""
    from rppm_opt.studies.lab.calibrate import feedforward_comparison

    if controller not in ("pid", "hybrid", "both"):
        raise fail(OptionValueError("--controller", controller, "choose pid, hybrid or both"))
    if not (math.isfinite(duration) and 0 < duration <= 59.0):
        raise fail(OptionValueError("--duration", duration, "must be in (0, 59] s"))
    try:
        factors = _speeds(speeds)
    except OptionValueError as exc:
        raise fail(exc) from None
    names = ("pid", "hybrid") if controller == "both" else (controller,)

    def progress(row):
        err_console.print(
            f"{row['controller']} {row['speed']:g}x {row['feedforward']}: {row['stop']}",
            markup=False,
        )

    rows = []
    with computing():  # a corrupt cached row, an unwritable cache: named, not a traceback
        for name in names:
            rows += feedforward_comparison(name, factors, duration=duration, cache_dir=cache,
                                           progress=progress)  # fmt: skip
    if as_json:
        print_json(rows)
        return
    cells = []
    for r in rows:
        ratio = r.get("feedforward_max_ratio") if r["feedforward"] == "model" else ""
        cells.append((r["controller"], f"{r['speed']:g}x", r["feedforward"], r["stop"],
                      r["max_joint_error_rad"], 1e3 * r["max_x_error_m"],
                      1e3 * r["max_y_error_m"], r["max_orientation_error_rad"],
                      r["max_voltage_v"], r.get("max_wrist_force_n", ""), ratio))  # fmt: skip
    title = (f"thesis trajectory, first {duration:g} s of its own time, calibrated machine, "
             "seed 0")  # fmt: skip
    console.print(table(title, list(_COLUMNS), cells))
