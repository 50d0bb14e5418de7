"""The thesis reproduction page's computed content: Tables 5.1-5.2 and the Chapter 5 figures.

``python docs/_ext/thesis_page.py [folder]`` writes them by hand; the Sphinx build calls
:func:`write_thesis_assets` itself. The table is recomputed every build (under a second);
the figures take several seconds, so they are redrawn only when the code that draws them
changed (a hash of its sources is kept beside them).
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FIGURES = ("force_polygons.png", "torques_vs_angle.png")
# the code the figures depend on: a change here redraws them
SOURCES = (
    "rppm_opt/studies/chapter5.py",
    "rppm_opt/figures/capability.py",
    "rppm_opt/problems/capability.py",
    "rppm_opt/problems/distribution.py",
    "rppm_opt/models/robot.py",
    "rppm_opt/cli/demo.py",
)


def table_markdown() -> str:
    """Tables 5.1 and 5.2 beside rppm_opt's values, as a MyST (GFM) table."""
    from rppm_opt.studies.chapter5 import chapter5_rows

    unit = {"fx": "N", "fy": "N", "mz": "N m"}
    lines = [
        "| quantity | method | thesis | rppm_opt | difference | what rppm_opt reports |",
        "| --- | --- | ---: | ---: | ---: | --- |",
    ]
    for r in chapter5_rows():
        thesis = "" if r.thesis is None else f"{r.thesis:g}"
        diff = "" if r.thesis is None else f"{100 * r.relative_difference:+.2f} %"
        lines.append(
            f"| {r.quantity} ({unit[r.quantity]}) | `{r.method}` | {thesis} | {r.value:.3f} "
            f"| {diff} | {r.note or 'capacity'} |"
        )
    return "\n".join(lines) + "\n"


def _sources_key() -> str:
    h = hashlib.sha256()
    for rel in SOURCES:
        path = ROOT / rel
        h.update(rel.encode())
        h.update(path.read_bytes() if path.exists() else b"")
    return h.hexdigest()


def write_thesis_assets(folder: Path) -> list[Path]:
    """Write ``chapter5_table.md`` and the figures into ``folder``; returns the paths."""
    folder.mkdir(parents=True, exist_ok=True)
    table = folder / "chapter5_table.md"
    text = table_markdown()
    if not table.exists() or table.read_text() != text:  # unchanged files keep their mtime
        table.write_text(text)
    key_file = folder / "figures.sha256"
    key = _sources_key()
    stale = not key_file.exists() or key_file.read_text() != key
    if stale or not all((folder / f).exists() for f in FIGURES):
        import matplotlib

        matplotlib.use("Agg")
        from rppm_opt.cli.demo import write_chapter5_figures

        write_chapter5_figures(folder)
        key_file.write_text(key)
    return [table, *(folder / f for f in FIGURES)]


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent.parent
    for p in write_thesis_assets(out / "_generated" if len(sys.argv) == 1 else out):
        sys.stdout.write(f"{p}\n")
