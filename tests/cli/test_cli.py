"""The rppm-opt command line prints what the library computes."""

from __future__ import annotations

import json

import matplotlib.image as mpimg
import numpy as np
import pytest
from typer.testing import CliRunner

import rppm_opt as ro
from rppm_opt.cli import app
from rppm_opt.problems.capability import capacity_lp

runner = CliRunner()
POSE = ro.Pose(0.25, 0.18, -np.pi / 12)


def test_demo_prints_the_table_and_writes_figures(tmp_path):
    """demo shows the exact fx capacity (checked by LP) and writes two real PNG figures."""
    res = runner.invoke(app, ["demo", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    a6 = ro.RPPM.thesis().wrench_matrix(POSE)
    assert f"{capacity_lp(a6, 4.2, (1, 0, 0)):.3f}" in res.output
    assert "1.8607" in res.output  # s1 of the IDS, docs/reference.md section 5
    for name in ("force_polygons.png", "torques_vs_angle.png"):
        img = mpimg.imread(tmp_path / name)
        assert img.shape[0] > 400 and img.shape[1] > 400
        assert img[..., :3].std() > 0.05  # not a blank canvas


def test_capability_json_matches_lp():
    """capability --json gives the LP capacities of the chosen preset."""
    res = runner.invoke(app, ["capability", "--preset", "8bar-c", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    a = ro.RPPM.preset("8bar-c").wrench_matrix(POSE)
    assert out["fx_capacity_n"][0] == pytest.approx(capacity_lp(a, 4.2, (1, 0, 0)), rel=1e-9)
    assert out["fy_capacity_n"][1] == pytest.approx(capacity_lp(a, 4.2, (0, -1, 0)), rel=1e-9)


def test_distribute_json_produces_the_wrench():
    """distribute --json torques reproduce the asked wrench with the robot's matrix."""
    res = runner.invoke(
        app, ["distribute", "--fx", "10", "--fy", "-5", "--mz", "0.3", "--tau-max", "4.2", "--json"]
    )
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    a = ro.RPPM.thesis().wrench_matrix(POSE)
    for m in ("pinv", "minmax", "qp", "pnorm_bfgs"):
        np.testing.assert_allclose(a @ np.array(out[m]["tau"]), [10, -5, 0.3], atol=1e-9)
    assert out["minmax"]["max_ratio"] <= out["pinv"]["max_ratio"] + 1e-12


def test_bad_input_exits_with_a_named_error():
    """An unreachable pose is a readable error with exit code 2, not a traceback."""
    res = runner.invoke(app, ["capability", "--x", "0", "--y", "0"])
    assert res.exit_code == 2
    assert "branch 2" in res.output and "out of reach" in res.output
    res = runner.invoke(app, ["capability", "--actuated", "s1,s2,q3"])
    assert res.exit_code == 2 and "unknown joint" in res.output
    res = runner.invoke(app, ["run", "--controller", "pdq", "--duration", "0.1"])
    assert res.exit_code == 2 and "unknown controller 'pdq'" in res.output


def test_capability_of_a_five_bar_with_its_figure(tmp_path):
    """A 2-row (5-bar) layout: fx capacity equals the LP and the polygon figure is written."""
    png = tmp_path / "poly.png"
    res = runner.invoke(
        app,
        [
            "capability",
            "--preset",
            "5bar-1dor",
            "--x",
            "0.25",
            "--y",
            "0.25",
            "--png",
            str(png),
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    a = ro.RPPM.preset("5bar-1dor").wrench_matrix(ro.Pose(0.25, 0.25))
    assert out["fx_capacity_n"][0] == pytest.approx(capacity_lp(a, 4.2, (1, 0)), rel=1e-9)
    # the worst force is the smallest polygon radius (sampled densely, it can only be above)
    radii = [capacity_lp(a, 4.2, (np.cos(t), np.sin(t))) for t in np.linspace(0, 2 * np.pi, 73)]
    assert out["worst_case_force_n"] <= min(radii) + 1e-9
    assert out["worst_case_force_n"] >= 0.97 * min(radii)
    assert mpimg.imread(png).shape[0] > 300
