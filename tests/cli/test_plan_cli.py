"""rppm-opt plan prints what plan_path computes, and names bad options."""

from __future__ import annotations

import json

import matplotlib.image as mpimg
import pytest
from typer.testing import CliRunner

import rppm_opt as ro
from rppm_opt.cli import app
from rppm_opt.planning.path import Path
from rppm_opt.planning.time_optimal import plan_path

runner = CliRunner()
LINE = ["--path", "line", "--start", "0.28,0.22,0", "--goal", "0.32,0.23,0.05", "--grid", "40"]


def test_plan_json_matches_the_library_and_writes_figures(tmp_path):
    """plan --json gives plan_path's duration for the same line; both PNGs are drawn."""
    res = runner.invoke(app, ["plan", *LINE, "--json", "--png", str(tmp_path / "p.png")])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    robot = ro.RPPM.preset("6bar")
    ref = plan_path(robot, Path.line((0.28, 0.22, 0.0), (0.32, 0.23, 0.05)), grid=40)
    assert out["status"] == "optimal"
    assert out["duration_s"] == pytest.approx(ref.duration, rel=1e-6)
    for name in ("p_phase.png", "p_torques.png"):
        img = mpimg.imread(tmp_path / name)
        assert img[..., :3].std() > 0.05  # not a blank canvas


def test_plan_bad_path_is_a_named_error():
    """An unknown --path exits 2 quoting the value, no traceback."""
    res = runner.invoke(app, ["plan", "--path", "circle"])
    assert res.exit_code == 2
    assert "--path" in res.output and "circle" in res.output
    assert "Traceback" not in res.output


def test_plan_goal_out_of_reach_is_a_named_error():
    """A line towards a goal outside the workspace exits 2 naming where along it it fails."""
    res = runner.invoke(
        app, ["plan", "--path", "line", "--start", "0.3,0.22,0", "--goal", "0.9,0.2,0"]
    )
    assert res.exit_code == 2
    assert "the path at s = " in res.output and "Traceback" not in res.output
