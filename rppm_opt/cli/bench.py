"""``rppm-opt bench``: the performance figures of this machine, side by side."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

import rppm_opt as ro
from rppm_opt.cli._common import (
    TOOLS,
    AsJson,
    app,
    computing,
    console,
    err_console,
    fail,
    print_json,
    table,
)
from rppm_opt.errors import OptionValueError, SourceCheckoutError

BENCHMARKS = (
    "problems",
    "runtime",
    "hybrid",
    "control",
    "sweep",
    "canopen",
    "planning",
    "design",
    "paced",
)
#: run without ``--only``; ``paced`` takes a minute of wall clock, so it runs when asked
DEFAULT_BENCHMARKS = tuple(name for name in BENCHMARKS if name != "paced")


def load_benchmark(name: str):
    """Import ``benchmarks/bench_<name>.py`` of this source checkout."""
    import importlib.util

    folder = Path(ro.__file__).resolve().parent.parent / "benchmarks"
    path = folder / f"bench_{name}.py"
    if not path.exists():
        raise SourceCheckoutError(
            f"{str(path)!r} not found: `rppm-opt bench` runs from a source checkout"
        )
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))
    spec = importlib.util.spec_from_file_location(f"bench_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@app.command(rich_help_panel=TOOLS)
def bench(
    only: Annotated[
        list[str] | None,
        typer.Option(
            help=f"run only these: {', '.join(BENCHMARKS)} (default: all but paced, the "
            "60 s wall-clock run at 1 kHz)"
        ),
    ] = None,
    as_json: AsJson = False,
) -> None:
    """Measure the performance figures side by side in one run on this machine."""
    chosen = only or list(DEFAULT_BENCHMARKS)
    unknown = sorted(set(chosen) - set(BENCHMARKS))
    if unknown:
        raise fail(
            OptionValueError(
                "--only", unknown[0] if len(unknown) == 1 else unknown,
                f"unknown benchmark; choose from {', '.join(BENCHMARKS)}",
            )
        )  # fmt: skip
    results: dict = {}
    for name in chosen:
        try:
            module = load_benchmark(name)
        except SourceCheckoutError as exc:
            results[name] = {"skipped": str(exc)}
            continue
        with err_console.status(f"benchmark {name}"), computing():
            results[name] = module.run()
    flat = {
        f"{k}" if name == "problems" else f"{name}.{k}": v
        for name, res in results.items()
        for k, v in res.items()
    }
    if as_json:
        print_json(flat)
        return
    console.print(
        table(
            "Benchmarks (this machine, one run)",
            ["figure", "value"],
            [(k, v if isinstance(v, float) else str(v)) for k, v in flat.items()],
            fmt="{:.4g}",
        )
    )
