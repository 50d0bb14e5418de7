"""The command line's bad input: named errors quoting the value, and JSON that parses."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import rppm_opt as ro
from rppm_opt.cli import app
from rppm_opt.cli._common import axis_from_text, limits_from_text, print_json
from rppm_opt.errors import OptionValueError

runner = CliRunner()
ROOT = Path(ro.__file__).resolve().parent.parent
POSE = ro.Pose(0.25, 0.18, -np.pi / 12)


def _strict_json(text: str):
    """json.loads that refuses NaN and Infinity, as jq and JavaScript do."""

    def refuse(constant):
        raise ValueError(f"non-standard JSON constant {constant}")

    return json.loads(text, parse_constant=refuse)


def _fails(args: list[str], *expected: str):
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    for text in expected:
        assert text in res.stderr, res.stderr
    assert res.stdout == ""
    return res.stderr


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["distribute", "--tau-max", "abc"], ("--tau-max", "'abc'")),
        (["distribute", "--tau-max", "[nan, 1]"], ("--tau-max", "'[nan, 1]'")),
        (["capability", "--tau-max", "nan"], ("--tau-max", "'nan'", "finite")),
        (["capability", "--tau-max", "4,,4"], ("--tau-max", "'4,,4'")),
        (["capability", "--tau-max=-1"], ("--tau-max", "'-1'", ">= 0")),
        (["capability", "--tau-max", "1,2"], ("--tau-max", "'1,2'", "6", "not 2")),
        (["capability", "--x", "nan"], ("--x", "'nan'", "finite")),
        (["capability", "--y", "[inf]"], ("--y", "'[inf]'")),
        (["distribute", "--fx", "abc"], ("--fx", "'abc'")),
        (["distribute", "--mz", "-inf"], ("--mz", "'-inf'", "finite")),
        (["distribute", "--method", "[bold]x"], ("--method", "'[bold]x'", "minmax")),
        (["distribute", "--modes", "ab"], ("--modes", "'ab'", "-1 or 1")),
        (["distribute", "--modes", "1,1"], ("--modes", "'1,1'", "8bar (3)")),
        (["capability", "--preset", "nope"], ("--preset", "'nope'", "8bar-a")),
        (["capability", "--mechanism", "7bar"], ("--mechanism", "'7bar'")),
        (["capability", "--actuated", "s1,,s2"], ("--actuated", "'s1,,s2'")),
        (["capability", "--actuated", "s1,s2,q3"], ("--actuated", "unknown joint", "q3")),
        (["run", "--duration", "-1"], ("--duration", "-1", "> 0")),
        (["run", "--duration", "0"], ("--duration", "> 0")),
        (["run", "--duration", "nan"], ("--duration", "'nan'", "finite")),
        (["run", "--duration", "abc"], ("--duration", "'abc'")),
        (["run", "--duration", "1e9"], ("--duration", "at most")),
        (["run", "--seed", "-1", "--duration", "0.01"], ("--seed", "-1", ">= 0")),
        (["run", "--seed", "1.5"], ("--seed", "'1.5'", "whole number")),
        (["run", "--controller", "pdq", "--duration", "0.1"], ("--controller", "'pdq'")),
        (["run", "--trajectory", "[x]", "--duration", "0.1"], ("--trajectory", "'[x]'")),
        (["run", "--preset", "nope"], ("--preset", "'nope'")),
        (["sweep", "--x", "abc"], ("--x", "'abc'")),
        (["sweep", "--x", "0:1:nan"], ("--x", "'0:1:nan'", "whole number")),
        (["sweep", "--y", "0:1:0"], ("--y", "'0:1:0'")),
        (["sweep", "--phi", "1:2"], ("--phi", "'1:2'", "start:stop:num")),
        (["sweep", "--x", "nan,1"], ("--x", "'nan,1'", "finite")),
        (["sweep", "--tau-max", "nan"], ("--tau-max", "'nan'")),
        (["sweep", "--tau-max", "0"], ("--tau-max", "> 0")),
        (["sweep", "--workers", "-1"], ("--workers", "-1")),
        (["sweep", "--layout", "nope"], ("--layout", "'nope'", "8bar-3dor")),
        (["bench", "--only", "nope"], ("--only", "'nope'", "problems")),
    ],
)
def test_bad_option_values_name_the_flag_and_quote_the_value(args, expected):
    """Each bad value exits 2 with a message naming its flag and quoting it verbatim."""
    _fails(args, *expected)


def test_sweep_checks_the_mapped_variable_before_sweeping(tmp_path):
    """An unknown --variable is named with the choices, and no dataset is written."""
    out = tmp_path / "s.nc"
    err = _fails(
        ["sweep", "--x", "0.2,0.3", "--y", "0.1", "--out", str(out), "--variable", "capacity:q"],
        "--variable",
        "'capacity:q'",
        "capacity:fx",
        "worst_force",
    )
    assert "moment_ccw" in err
    assert not out.exists()


@pytest.mark.parametrize("command", ["run", "demo"])
def test_unwritable_output_folder_is_named(command):
    """An output folder that cannot be created is named with the option before any work."""
    _fails([command, "--out", "/proc/no/such/dir", "--duration", "0.1"][: 3 if command == "demo"
           else 5], "--out", "'/proc/no/such/dir'")  # fmt: skip


def test_output_file_that_is_a_folder_is_named(tmp_path):
    """--png pointing at a folder is refused with the option and the path."""
    _fails(["capability", "--png", str(tmp_path)], "--png", repr(str(tmp_path)), "folder")


def test_parsers_agree_with_numpy_on_good_values():
    """Good option text parses to what numpy makes of it (linspace, comma lists)."""
    np.testing.assert_array_equal(axis_from_text("--x", "0:0.5:11"), np.linspace(0, 0.5, 11))
    np.testing.assert_array_equal(axis_from_text("--x", " 0.1, 0.2 "), [0.1, 0.2])
    assert limits_from_text("4.2") == 4.2
    np.testing.assert_array_equal(limits_from_text("1,2.5,3"), [1.0, 2.5, 3.0])
    with pytest.raises(OptionValueError) as info:
        limits_from_text("1,x")
    assert (info.value.option, info.value.value) == ("--tau-max", "1,x")


def test_values_with_brackets_reach_the_user_verbatim():
    """A message carrying '[nan, 1.0]' prints it whole (no markup eats the brackets)."""
    res = runner.invoke(app, ["capability", "--x", "0", "--y", "0", "--phi", "0.5"])
    assert res.exit_code == 2
    assert "pose (0, 0, 0.5" in res.stderr  # the library's message, quoted whole


def test_print_json_is_strict(capsys):
    """NaN and infinities become null, numpy scalars plain numbers: strict JSON parses."""
    print_json({"a": float("nan"), "b": [np.float64(np.inf), 1.5], "c": np.arange(2)})
    assert _strict_json(capsys.readouterr().out) == {"a": None, "b": [None, 1.5], "c": [0, 1]}


def test_distribute_json_is_strict_with_locked_joints():
    """Locked joints (limit 0, where HiGHS is called): strict JSON, torques within the limits."""
    res = runner.invoke(app, ["distribute", "--tau-max", "0,0,0,4,4,4", "--json"])
    assert res.exit_code == 0, res.output
    out = _strict_json(res.stdout)
    a = ro.RPPM.thesis().wrench_matrix(POSE)
    lim = np.array([0, 0, 0, 4, 4, 4.0])
    for method, r in out.items():
        if None in r["tau"]:  # a value JSON cannot carry (NaN) is null, never "optimal"
            assert r["status"] != "optimal", method
            continue
        tau = np.array(r["tau"])
        assert np.all(np.abs(tau) <= lim + 1e-9), method
        if r["status"] == "optimal":
            np.testing.assert_allclose(a @ tau, [20, 0, 0], atol=1e-9)


def test_json_stdout_stays_clean_when_c_libraries_print():
    """In a real process, HiGHS's banner (written to fd 1) lands on stderr, not in the JSON."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    code = (
        "import highspy, sys\n"
        "from rppm_opt.cli import app\n"
        "from rppm_opt.cli import _common\n"
        "real = _common.computing\n"
        "import contextlib\n"
        "@contextlib.contextmanager\n"
        "def noisy():\n"
        "    with real():\n"
        "        h = highspy.Highs(); h.setOptionValue('output_flag', True); h.run()\n"
        "        yield\n"
        "_common.computing = noisy\n"
        "import rppm_opt.cli.distribute as d; d.computing = noisy\n"
        "app()\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, "distribute", "--tau-max", "0,0,0,4,4,4", "--json"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "HiGHS" in proc.stderr  # the library did speak ...
    out = _strict_json(proc.stdout)  # ... and stdout is only the JSON document
    assert set(out) == {"pinv", "minmax", "qp", "pnorm_bfgs"}


@pytest.mark.slow  # importing distributed and a connect timeout: several seconds
def test_unreachable_scheduler_is_named(tmp_path):
    """A dask scheduler nobody listens at is an error of --scheduler quoting the address."""
    dask = pytest.importorskip("dask")
    pytest.importorskip("distributed")
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        _fails(
            ["sweep", "--x", "0.2,0.3", "--y", "0.1", "--out", str(tmp_path / "s.nc"),
             "--scheduler", "tcp://127.0.0.1:9"],
            "--scheduler", "'tcp://127.0.0.1:9'", "cannot reach",
        )  # fmt: skip
    assert not (tmp_path / "s.nc").exists()
