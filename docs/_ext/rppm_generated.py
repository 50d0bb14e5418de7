"""Sphinx extension of the rppm_opt docs: build-time content and docstring notation.

- At ``builder-inited`` it computes what the thesis reproduction page shows from the
  library (:func:`rppm_opt.studies.chapter5.chapter5_rows` and the Chapter 5 figures) into
  ``docs/_generated/``; nothing computed is committed.
- The thesis's name of the wrench matrix, ``[$'*]``, reads as the start of reST emphasis in
  a docstring; ``autodoc-process-docstring`` shows it as a literal wherever it is bare.
- A package docstring's relative module reference (``:mod:`.base```) is resolved against
  that package, so that modules of the same name in other packages do not compete.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

_BARE_WRENCH_MATRIX = re.compile(r"(?<![`\\])\[\$'\*\](?!`)")
# |x| written for an absolute value reads as a reST substitution reference
_ABSOLUTE_VALUE = re.compile(r"(?<![`\\|\w])\|([^|`\s][^|`]*?)\|(?![`|_\w])")


def _outside_literals(line: str, fix) -> str:
    parts = line.split("``")
    return "``".join(fix(p) if k % 2 == 0 else p for k, p in enumerate(parts))


def plain_notation(app, what, name, obj, options, lines: list[str]) -> None:
    """Keep the maths notation of docstrings as written.

    A bare ``[$'*]`` (the thesis's name of the wrench matrix) becomes an inline literal, an
    absolute value ``|x|`` is escaped so that reST does not read a substitution; inline
    literals and table rows are left alone.
    """
    for i, line in enumerate(lines):
        row = line.strip()
        table_row = row.startswith("|") and row.endswith("|") and row.count("|") > 2
        if row.startswith("+-") or table_row:
            continue  # a grid-table row
        if "[$'*]" in line:
            line = _outside_literals(line, lambda p: _BARE_WRENCH_MATRIX.sub("``[$'*]``", p))
        if "|" in line:
            line = _outside_literals(line, lambda p: _ABSOLUTE_VALUE.sub(r"\\|\1\\|", p))
        lines[i] = line


_RELATIVE_MODULE = re.compile(r"(:(?:py:)?mod:)`\.([A-Za-z_][\w.]*)`")


def absolute_module_refs(app, what, name, obj, options, lines: list[str]) -> None:
    """Resolve a package docstring's ``:mod:`.sub``` against that package.

    A relative module reference means a module of the package it is written in; Sphinx
    would instead look for any module whose name ends so (``.base``, ``.machine`` exist in
    several packages), and the package's summary line is also shown in its parent's table.
    """
    if what != "module" or not hasattr(obj, "__path__"):
        return
    for i, line in enumerate(lines):
        lines[i] = _RELATIVE_MODULE.sub(lambda m: f"{m[1]}`~{name}.{m[2]}`", line)


def generate(app) -> None:
    """Write the thesis tables and figures into ``_generated/`` next to the pages."""
    from thesis_page import write_thesis_assets

    write_thesis_assets(Path(app.srcdir) / "_generated")


class _GuideGlobMayBeEmpty(logging.Filter):
    """The index globs ``guide/*`` after the guide pages it names; none left is not an error."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not ("didn't match any documents" in str(record.msg) and record.args == ("guide/*",))


def setup(app):
    logging.getLogger("sphinx.sphinx.directives.other").addFilter(_GuideGlobMayBeEmpty())
    app.connect("autodoc-process-docstring", plain_notation)
    app.connect("autodoc-process-docstring", absolute_module_refs)
    app.connect("builder-inited", generate)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
