"""`rppm-opt run --machine ...`: the bus back-end from the command line."""

import json

import pytest
from typer.testing import CliRunner

from rppm_opt.cli import app
from rppm_opt.runtime.machines.canopen import LAB_CONFIG

runner = CliRunner()


@pytest.mark.integration
def test_run_on_the_virtual_bus_prints_the_budget_and_writes_the_log(tmp_path):
    """--machine canopen-virtual completes, prints the bus budget and writes the summary."""
    res = runner.invoke(
        app,
        [
            "run",
            "--machine",
            "canopen-virtual",
            "--trajectory",
            "hold",
            "--duration",
            "0.05",
            "--out",
            str(tmp_path),
            "--no-plots",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "CAN FD 1000/5000 kbit/s" in res.output
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["machine"] == "canopen-virtual" and summary["stop_reason"] == "completed"
    assert summary["cycles"] == 51


def test_unknown_machine_and_absent_bus_are_named(tmp_path):
    """A bad --machine is refused by name; --machine canopen without can0 stops by name."""
    res = runner.invoke(app, ["run", "--machine", "ethercat", "--duration", "0.05"])
    assert res.exit_code != 0 and "'ethercat'" in res.output
    res = runner.invoke(
        app,
        [
            "run",
            "--machine",
            "canopen",
            "--config",
            str(LAB_CONFIG),
            "--duration",
            "0.05",
            "--out",
            str(tmp_path),
            "--no-plots",
        ],
    )
    assert res.exit_code == 1
    assert "socketcan" in res.output and "can0" in res.output
