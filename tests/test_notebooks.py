"""The study notebooks run top to bottom on a fresh kernel (nbclient)."""

from __future__ import annotations

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"


def _execute(name: str) -> list:
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}
    )
    client.execute()
    return [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]


def _figures(outputs: list) -> int:
    return sum("image/png" in o.get("data", {}) for o in outputs)


def test_notebooks_are_generated_from_the_script():
    """Every notebook the generator defines exists with the generator's cell sources."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_notebooks", NOTEBOOKS / "make_notebooks.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    for name, cells in mod.NOTEBOOKS.items():
        nb = nbformat.read(NOTEBOOKS / name, as_version=4)
        assert [c.source for c in nb.cells] == [c.source for c in cells]


@pytest.mark.slow
def test_thesis_chapter5_notebook_runs():
    """Notebook 1 runs and draws the moment chart, the polygons and the torque plots."""
    assert _figures(_execute("01_thesis_chapter5.ipynb")) >= 3


@pytest.mark.slow
def test_workspace_notebook_runs():
    """Notebook 2 runs and draws every map (layouts, best layout, gain, singular, workspace)."""
    assert _figures(_execute("02_workspace_studies.ipynb")) >= 6


@pytest.mark.slow
def test_control_run_notebook_runs():
    """Notebook 3 simulates PID and hybrid runs and draws errors, forces, torques, capability."""
    assert _figures(_execute("03_control_run.ipynb")) >= 5
