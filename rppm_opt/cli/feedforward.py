"""``rppm-opt feedforward``: what the model's feed-forward buys on the simulated machine.

Runs :func:`rppm_opt.studies.lab.calibrate.feedforward_comparison`: the thesis's PID and hybrid
experiments along the whole thesis trajectory at 1x, 2x and 3x its speed, each with the
thesis's law alone and with the model's feed-forward, on the calibrated machine; every row
is cached as JSON in ``--cache`` (keyed by the machine's parameters), so a repeat prints at
once.

``--controller all`` (or a comma-separated list of the comparison's controllers: ``pid``,
``pid+ff``, ``hybrid``, ``hybrid+ff``, ``ctc``, ``preload``, ``hybrid-internal``, ``mpc``)
runs :func:`rppm_opt.studies.controllers.controller_comparison` instead: every controller
on the thesis's 6-bar layouts and the 8-bar with all six drives (``--layouts``), the same
speeds, with the settled errors (from 1 s on), the peak drive command over its limit, the
stop (a safety trip by name) and the cycle's compute time; cached the same way
(``controllers-<key>.json``).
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

#: Columns of the controllers' comparison (``--controller all``).
_WIDE = ("controller", "layout", "speed", "stop", "joint mrad", "x mm", "y mm", "phi mrad",
         "settled joint mrad", "settled x mm", "settled y mm", "settled phi mrad", "wrist N",
         "cmd / limit", "p50 us", "p99 us")  # fmt: skip


def _num(v, scale: float = 1.0):
    return "" if v is None else float(v) * scale


def _wide_rows(rows) -> list[tuple]:
    cells = []
    for r in rows:
        g = r.get
        cells.append((r["controller"], r["layout"], f"{r['speed']:g}x", r["stop"],
                      _num(g("max_joint_error_rad"), 1e3), _num(g("max_x_error_m"), 1e3),
                      _num(g("max_y_error_m"), 1e3), _num(g("max_orientation_error_rad"), 1e3),
                      _num(g("settled_joint_error_rad"), 1e3), _num(g("settled_x_error_m"), 1e3),
                      _num(g("settled_y_error_m"), 1e3),
                      _num(g("settled_orientation_error_rad"), 1e3),
                      _num(g("max_wrist_force_n")), _num(g("peak_command_ratio")),
                      _num(g("compute_p50_us")), _num(g("compute_p99_us"))))  # fmt: skip
    return cells


def _speeds(text: str) -> tuple[float, ...]:
    vals = tuple(numbers("--speeds", text))
    if any(v <= 0 for v in vals):
        raise OptionValueError("--speeds", text, "give positive speed factors, e.g. 1,2,3")
    return vals


@app.command(rich_help_panel=MACHINE)
def feedforward(
    controller: Annotated[
        str,
        typer.Option(
            help="pid, hybrid or both (the thesis's experiments); all, or a comma list of "
            "pid,pid+ff,hybrid,hybrid+ff,ctc,preload,hybrid-internal,mpc (the comparison)"
        ),
    ] = "both",
    layouts: Annotated[
        str, typer.Option(help="the comparison's layouts (presets), e.g. 6bar,6bar-1dor,8bar-3dor")
    ] = "6bar,6bar-1dor,8bar-3dor",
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
    from rppm_opt.studies.controllers import CONTROLLERS, controller_comparison
    from rppm_opt.studies.lab.calibrate import feedforward_comparison

    labels = tuple(c[0] for c in CONTROLLERS)
    wide = controller not in ("pid", "hybrid", "both")
    chosen = labels if controller == "all" else tuple(controller.split(","))
    if wide and not set(chosen) <= set(labels):
        hint = f"choose pid, hybrid, both, all or from {','.join(labels)}"
        raise fail(OptionValueError("--controller", controller, hint))
    if not (math.isfinite(duration) and 0 < duration <= 59.0):
        raise fail(OptionValueError("--duration", duration, "must be in (0, 59] s"))
    try:
        factors = _speeds(speeds)
    except OptionValueError as exc:
        raise fail(exc) from None
    names = ("pid", "hybrid") if controller == "both" else (controller,)

    def progress(row):
        where = row.get("layout", row.get("feedforward"))
        err_console.print(f"{row['controller']} {row['speed']:g}x {where}: {row['stop']}",
                          markup=False)  # fmt: skip

    if wide:
        from rppm_opt.models.layout import PRESETS

        lays = tuple(x.strip() for x in layouts.split(","))
        bad = [x for x in lays if x not in PRESETS or PRESETS[x].mechanism == "5bar"]
        if bad:
            raise fail(OptionValueError("--layouts", layouts,
                                        f"{bad[0]!r} is not a 6- or 8-bar preset"))  # fmt: skip
        with computing():
            rows = controller_comparison(chosen, lays, factors, duration, cache_dir=cache,
                                         progress=progress)  # fmt: skip
        if as_json:
            print_json(rows)
            return
        title = (f"thesis trajectory, first {duration:g} s of its own time, calibrated machine, "
                 "seed 0; settled: from 1 s on")  # fmt: skip
        console.print(table(title, list(_WIDE), _wide_rows(rows), fmt="{:.3g}"))
        return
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
