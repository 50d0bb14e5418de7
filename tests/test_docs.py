"""The documentation site builds warning-free and shows what the library computes."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import rppm_opt as ro

ROOT = Path(ro.__file__).resolve().parent.parent

pytest.importorskip("sphinx")
pytest.importorskip("myst_parser")
pytest.importorskip("furo")


@pytest.fixture(scope="module")
def html(background) -> Path:
    """``sphinx -W --keep-going -b html docs/`` into a temporary folder (started by
    tests/conftest.py as soon as collection ends, so that it runs beside the other tests)."""
    build = background("docs")
    assert build.returncode == 0, build.stderr[-4000:]
    return build.out


def test_docs_build_with_warnings_as_errors(html):
    """sphinx-build -W succeeds and writes every page of the guide and the API reference."""
    for page in ("index", "getting-started", "thesis", "api", "guide/capability"):
        assert (html / f"{page}.html").is_file(), page
    modules = {p.stem for p in (html / "_autosummary").glob("*.html")}
    # every public module of the package has a reference page, found without a list
    expected = {
        ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        for p in (ROOT / "rppm_opt").rglob("*.py")
        if not any(part.startswith("_") for part in p.relative_to(ROOT / "rppm_opt").parts[:-1])
        and (p.name == "__init__.py" or not p.name.startswith("_"))
    }
    assert expected <= modules, sorted(expected - modules)


def test_thesis_page_shows_the_lp_capacity_and_the_thesis_figures(html):
    """The thesis page's table carries the LP's fx capacity and Tables 5.1-5.2's numbers."""
    from rppm_opt.problems.capability import capacity_lp
    from rppm_opt.studies.chapter5 import THESIS_POSE, THESIS_TABLE

    text = re.sub(r"<[^>]+>", " ", (html / "thesis.html").read_text())
    a = ro.RPPM.thesis().wrench_matrix(THESIS_POSE)
    assert f"{capacity_lp(a, 4.2, (1.0, 0.0, 0.0)):.3f}" in text
    for value in THESIS_TABLE.values():
        assert f" {value:g} " in text
    for image in ("force_polygons.png", "torques_vs_angle.png"):
        assert (html / "_images" / image).stat().st_size > 10_000


def test_equations_are_left_to_mathjax(html):
    """Maths on the pages reaches the HTML as MathJax input, with MathJax loaded."""
    page = (html / "guide" / "capability.html").read_text()
    assert 'class="math' in page and "mathjax" in page.lower()
    assert np.char.count(page, r"\min_k").item() >= 1
