"""``rppm-opt design`` prints what optimize_geometry computes."""

from __future__ import annotations

import json

import numpy as np
import pytest

typer_testing = pytest.importorskip("typer.testing")

import rppm_opt as ro  # noqa: E402
from rppm_opt.cli import app  # noqa: E402
from rppm_opt.design import task_region  # noqa: E402
from rppm_opt.problems.capability import batch_worst_force, zonotope_batch  # noqa: E402

runner = typer_testing.CliRunner()


def test_design_json_geometry_gives_the_reported_force(tmp_path):
    png = tmp_path / "d.png"
    res = runner.invoke(app, ["design", "--poses", "12", "--json", "--png", str(png)])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["status"] == "optimal"
    g = ro.Geometry(**out["geometry"])
    robot = ro.RPPM.thesis(geometry=g)
    A = np.array([robot.wrench_matrix(p) for p in task_region(12)])
    assert out["after"] == pytest.approx(batch_worst_force(zonotope_batch(A, 4.2)).min(), rel=1e-10)
    assert png.stat().st_size > 10_000


def test_design_bad_objective_is_a_named_error():
    res = runner.invoke(app, ["design", "--poses", "12", "--objective", "area"])
    assert res.exit_code == 2
    assert "unknown objective 'area'" in res.output
