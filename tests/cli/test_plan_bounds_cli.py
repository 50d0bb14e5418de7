"""rppm-opt plan --solver / --jerk / --torque-rate: the library's plans, named bad options."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

import rppm_opt as ro
from rppm_opt.cli import app
from rppm_opt.planning import Path, measure_motion

runner = CliRunner()
LINE = ["--path", "line", "--start", "0.28,0.22,0", "--goal", "0.32,0.23,0.05", "--grid", "40"]


def test_jerk_limited_plan_keeps_its_bound_and_is_slower():
    """--jerk gives a plan whose jerk, measured on its motion, keeps the bound, and that
    takes longer than the unbounded plan it reports beside it."""
    res = runner.invoke(app, ["plan", *LINE, "--jerk", "2000", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["status"] == "optimal"
    assert out["duration_s"] > out["unlimited_duration_s"]
    plan = ro.planning.plan_path_jerk(ro.RPPM.preset("6bar"),
                                      Path.line((0.28, 0.22, 0.0), (0.32, 0.23, 0.05)),
                                      jerk=2000.0, grid=40)  # fmt: skip
    assert out["duration_s"] == pytest.approx(plan.duration, rel=1e-6)
    assert measure_motion(plan).max_jerk <= 2000.0 * (1 + 1e-4)


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (["--solver", "ipopt"], "--solver"),
        (["--jerk", "-3"], "-3"),
        (["--path", "move", "--jerk", "10"], "--jerk"),
    ],
)
def test_bad_bounds_are_named(args, name):
    res = runner.invoke(app, ["plan", *LINE, *args])
    assert res.exit_code != 0
    assert name in res.output and "Traceback" not in res.output
