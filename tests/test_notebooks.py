"""The study notebooks run top to bottom on a fresh kernel (nbclient)."""

from __future__ import annotations

import json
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


def _executed(background, name: str) -> list:
    """The outputs of ``name`` run top to bottom on a fresh kernel by nbclient, in the child
    that tests/conftest.py started as soon as collection ended."""
    run = background(name)
    assert run.returncode == 0, run.stderr[-4000:]
    return json.loads(run.out.read_text())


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


def _checks_passed(outputs: list) -> bool:
    return any("checks passed" in o.get("text", "") for o in outputs)


@pytest.mark.parametrize(
    ("name", "figures"),
    [
        ("01_thesis_chapter5.ipynb", 3),
        # a minute each (workspace maps; a control run on the calibrated machine): slow
        pytest.param("02_workspace_studies.ipynb", 6, marks=pytest.mark.slow),
        pytest.param("03_control_run.ipynb", 5, marks=pytest.mark.slow),
    ],
)
def test_notebook_runs_and_its_checks_pass(background, name, figures):
    """Each notebook runs top to bottom; its closing cell asserts its claims against
    independent references (LP optimum, thesis figures, single-pose calls, Monte Carlo)."""
    outputs = _executed(background, name)
    assert _checks_passed(outputs)
    assert _figures(outputs) >= figures


@pytest.mark.slow
def test_simulated_machine_notebook_runs_and_its_checks_pass():
    """Notebook 04 (the thesis runs on four seeds, the K_F and clamp sweeps and the
    feed-forward table from the repository's cache, one live PID run): its closing cell
    asserts the thesis figures within x1.5 / x2 but the listed mismatches."""
    outputs = _execute("04_simulated_machine.ipynb")
    assert _checks_passed(outputs)
    assert _figures(outputs) >= 2


@pytest.mark.slow
def test_optimal_control_notebook_runs_and_its_checks_pass():
    """Notebook 06 (the controllers' table from the repository's cache, the preload and the
    internal-force runs, their figures): its closing cell asserts the preload's true
    position error at most half the computed torque's without it, and the internal-force
    law's wrist-force error at most half the thesis hybrid's, holding a squeeze and a load."""
    outputs = _execute("06_optimal_control.ipynb")
    assert _checks_passed(outputs)
    assert _figures(outputs) >= 4


@pytest.mark.slow
def test_design_notebook_runs_and_its_checks_pass():
    """Notebook 07 (the thesis 8-bar's geometry optimised, the motor-size design, the
    layouts ranked; the machines, their capacity maps and load-feasible areas drawn): its
    closing cell holds the optimum against HiGHS LPs at 10x the poses, both values against
    the closed form of ordinary RPPM wrench matrices, the facet derivatives against central
    differences and the gradient solution against CMA-ES from three seeds."""
    outputs = _execute("07_designing_the_machine.ipynb")
    assert _checks_passed(outputs)
    assert _figures(outputs) >= 3
