"""The ``rppm-opt`` command line: one module per command, thin over the library.

The library (models, problems, planning, runtime, studies, figures) computes and returns
data or figures and prints nothing; the modules of this package parse options, call it, and
print tables, progress bars and JSON. :data:`app` is the typer application behind the
``rppm-opt`` entry point (``rppm_opt.cli:app``); ``python -m rppm_opt.cli`` runs it too. It
needs the ``cli`` extra (typer and rich, with the figures, the studies and the simulated
machine its commands run; ``--scheduler`` of ``rppm-opt sweep`` also needs ``cluster``).

Adding a command takes one module and no edit elsewhere: write ``rppm_opt/cli/<name>.py``
with ::

    from rppm_opt.cli._common import ANALYSIS, app, console, fail

    @app.command(rich_help_panel=ANALYSIS)
    def name(...) -> None:
        \"\"\"One line for ``rppm-opt --help``.\"\"\"

Every module of this package whose name does not start with ``_`` is imported below, which
registers its commands (the ``@app.command`` line is the registration). Shared helpers
(consoles, :func:`~rppm_opt.cli._common.table`, :func:`~rppm_opt.cli._common.fail`, the
common options such as ``Preset`` and ``TauMax``) live in :mod:`rppm_opt.cli._common`. The
help panels are :data:`~rppm_opt.cli._common.MACHINE`,
:data:`~rppm_opt.cli._common.ANALYSIS` and :data:`~rppm_opt.cli._common.TOOLS` (a new panel
name is listed after them).
"""

from __future__ import annotations

import importlib
import pkgutil

from rppm_opt.cli._common import PANELS, app

__all__ = ["app"]

for _info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
    if not _info.name.startswith("_"):
        importlib.import_module(f"{__name__}.{_info.name}")

# `--help` lists the panels in PANELS order, then the commands by name within each
app.registered_commands.sort(
    key=lambda c: (
        PANELS.index(c.rich_help_panel) if c.rich_help_panel in PANELS else len(PANELS),
        c.name or c.callback.__name__,
    )
)
