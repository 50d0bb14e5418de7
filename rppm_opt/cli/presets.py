"""``rppm-opt presets``: the named actuation layouts."""

from __future__ import annotations

import rppm_opt as ro
from rppm_opt.cli._common import ANALYSIS, app, console, table


@app.command(rich_help_panel=ANALYSIS)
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
    console.print(table("Presets", ["name", "mechanism", "actuated", "DOR", ""], rows))
