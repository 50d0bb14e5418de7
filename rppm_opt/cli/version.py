"""``rppm-opt version``."""

from __future__ import annotations

import rppm_opt as ro
from rppm_opt.cli._common import TOOLS, app, console


@app.command(rich_help_panel=TOOLS)
def version() -> None:
    """Print the version."""
    console.print(ro.__version__)
