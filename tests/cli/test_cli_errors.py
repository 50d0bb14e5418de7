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
from rppm_opt.errors import OptionValueError, RPPMError, SolverError, UnreachablePoseError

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


# --- --json on failure: a JSON error object on stdout, nothing else there ------------------

#: Per command with --json: (arguments with a bad option value, flag, value given, a phrase
#: of the message), and arguments whose computation fails (None: see the test that
#: provokes it).
JSON_FAILURES = {
    "distribute": [
        (["--tau-max", "abc"], "--tau-max", "abc", "not a number"),
        (["--fx", "abc"], "--fx", "abc", "not a number"),
        (["--method", "best"], "--method", "best", "minmax"),
    ],
    "capability": [
        (["--tau-max", "1,2"], "--tau-max", "1,2", "not 2"),
        (["--x", "nan"], "--x", "nan", "finite"),
        (["--preset", "nope"], "--preset", "nope", "8bar-a"),
    ],
    "plan": [
        (["--grid", "2"], "--grid", 2, "4 to 5000"),
        (["--grid", "1.5"], "--grid", "1.5", "whole number"),
        (["--voltage", "abc"], "--voltage", "abc", "not a number"),
        (["--path", "circle"], "--path", "circle", "thesis"),
    ],
    "design": [
        (["--link-scale", "-1"], "--link-scale", -1.0, "positive multiple"),
        (["--tau-max", "abc"], "--tau-max", "abc", "not a number"),
    ],
    "feedforward": [
        (["--controller", "pdq"], "--controller", "pdq", "pid"),
        (["--duration", "0"], "--duration", 0.0, "(0, 59]"),
        (["--duration", "abc"], "--duration", "abc", "not a number"),
        (["--speeds", "1,x"], "--speeds", "1,x", "'x' is not a number"),
    ],
    "bench": [(["--only", "nope"], "--only", "nope", "unknown benchmark")],
}
UNREACHABLE = {
    "distribute": ["--x", "0", "--y", "0"],
    "capability": ["--x", "0", "--y", "0"],
    "plan": ["--path", "line", "--start", "0,0,0", "--goal", "0.25,0.18,0"],
}


def _json_fails(args: list[str], code: int = 2) -> dict:
    """The run of ``args`` with --json: non-zero exit, stdout exactly one strict JSON
    object with the four keys, the message also on stderr."""
    res = runner.invoke(app, [*args, "--json"])
    assert res.exit_code == code, (res.exit_code, res.stdout, res.stderr)
    report = _strict_json(res.stdout)  # the whole of stdout parses: nothing else is there
    assert set(report) == {"error", "type", "option", "value"}, report
    assert isinstance(report["error"], str) and report["error"]

    def squash(text):  # rich may wrap and box the message on stderr
        return "".join(ch for ch in text if ch.isalnum())

    assert squash(report["error"]) in squash(res.stderr), res.stderr
    return report


def test_every_command_with_json_is_covered():
    """The commands that take --json are exactly the ones tested here (a new one joins)."""
    from typer.main import get_command

    group = get_command(app)
    with_json = {
        name for name, cmd in group.commands.items()
        if any("--json" in p.opts for p in cmd.params)
    }  # fmt: skip
    assert with_json == set(JSON_FAILURES)


@pytest.mark.parametrize(
    ("command", "args", "option", "value", "phrase"),
    [(c, *case) for c, cases in JSON_FAILURES.items() for case in cases],
)
def test_json_bad_option_value_is_a_json_error(command, args, option, value, phrase):
    """A bad option value with --json, whether typer's parser or the command refuses it:
    the error object names the flag, quotes the value and says why; exit 2."""
    report = _json_fails([command, *args])
    # the command's named error, or typer's when its parser refuses the text
    assert report["type"] in ("OptionValueError", "BadParameter"), report
    assert issubclass(OptionValueError, RPPMError)
    assert report["option"] == option
    assert report["value"] == value
    assert phrase in report["error"] and option in report["error"], report
    assert repr(value) in report["error"] or f"'{value}'" in report["error"], report


@pytest.mark.parametrize("command", list(UNREACHABLE))
def test_json_unreachable_pose_is_a_json_error(command):
    """A computation that fails (a pose out of reach) with --json: the library's named
    error as the object, no option blamed; the pose is out of reach by the model's own
    inverse kinematics."""
    with pytest.raises(UnreachablePoseError):
        ro.RPPM.thesis().wrench_matrix(ro.Pose(0.0, 0.0, -np.pi / 12))
    report = _json_fails([command, *UNREACHABLE[command]])
    assert report["type"] == "UnreachablePoseError" and issubclass(UnreachablePoseError, RPPMError)
    assert "unreachable" in report["error"] and "(0, 0" in report["error"]
    assert report["option"] is None and report["value"] is None


def test_json_feedforward_with_a_corrupt_cache_is_a_json_error(tmp_path):
    """feedforward --json reading a truncated cached row: a JSON error (the row's parse
    error), not a traceback; every cached row truncated, so whichever key is read fails."""
    cached = sorted((ROOT / "benchmarks" / "calibration").glob("feedforward-*.json"))
    if not cached:
        pytest.skip("no cached feed-forward rows in this checkout")
    for path in cached:
        (tmp_path / path.name).write_text(path.read_text()[:20])
    args = ["feedforward", "--controller", "pid", "--speeds", "1", "--cache", str(tmp_path)]
    report = _json_fails(args)
    assert report["type"] == "JSONDecodeError" and report["option"] is None


class _Failing:
    def __init__(self, exc):
        self.exc = exc

    def run(self):
        raise self.exc


def test_json_bench_whose_benchmark_fails_is_a_json_error(monkeypatch):
    """bench --json with a benchmark that raises a named error: that error as the object."""
    import rppm_opt.cli.bench as bench

    monkeypatch.setattr(bench, "load_benchmark", lambda name: _Failing(SolverError("boom 7")))
    report = _json_fails(["bench", "--only", "problems"])
    assert report == {"error": "boom 7", "type": "SolverError", "option": None, "value": None}


def test_json_unexpected_exception_is_still_a_json_error(monkeypatch):
    """An exception no one names (a bug) with --json: a JSON object naming its class on
    stdout, exit 1, the traceback kept for stderr (the exception re-raised)."""
    import rppm_opt.cli.bench as bench

    monkeypatch.setattr(bench, "load_benchmark", lambda name: _Failing(TypeError("bug 3")))
    res = runner.invoke(app, ["bench", "--only", "problems", "--json"])
    assert res.exit_code == 1 and isinstance(res.exception, TypeError)
    report = _strict_json(res.stdout)
    assert report["type"] == "TypeError" and report["error"] == "TypeError: bug 3"


def test_without_json_stdout_stays_empty_on_failure():
    """Without --json the same failures print nothing on stdout (the message on stderr)."""
    _fails(["distribute", *UNREACHABLE["distribute"]], "unreachable")
    _fails(["plan", "--grid", "2"], "--grid", "4 to 5000")
    res = runner.invoke(app, ["distribute", "--fx", "abc"])
    assert res.exit_code == 2 and res.stdout == "" and "'abc'" in res.stderr


def test_json_as_an_option_value_after_double_dash_is_not_json_mode():
    """--json after ``--`` is an argument, not the flag: no JSON on stdout."""
    res = runner.invoke(app, ["distribute", "--fx", "abc", "--", "--json"])
    assert res.exit_code == 2 and res.stdout == ""
