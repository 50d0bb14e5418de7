"""Bus faults on the virtual CANopen bus: every one ends named, with what the stop confirmed.

Each case injects one :class:`BusFaults` fault and checks, against the simulated nodes'
own state (independent of the host): the named stop reason, the drives' states and the I/O
node's enable output, that the summary claims no more than that state (a claim of
"disabled" or "off" is true; what the host could not confirm is said so and named in
``stop_path_errors``), and that the log on disk reads back whole.
"""

import itertools

import pytest

import rppm_opt as ro
from rppm_opt.runtime import Faults, Hold, run_on_bus
from rppm_opt.runtime.log import read_log
from rppm_opt.runtime.machines.canopen import BusConfig, BusFaults
from rppm_opt.runtime.machines.canopen.machine import RPDO_WATCHDOG_CYCLES

pytestmark = pytest.mark.integration

_channel = itertools.count()
DISABLED = {"SWITCH ON DISABLED", "FAULT"}


def _run(tmp_path, bus_faults=None, faults=None, duration=0.15):
    robot = ro.RPPM.preset("6bar")
    config = BusConfig.virtual(robot, channel=f"fault-bus-{next(_channel)}")
    return run_on_bus(
        robot,
        trajectory=Hold(None),
        duration=duration,
        config=config,
        bus_faults=bus_faults,
        faults=faults,
        out_dir=tmp_path,
    )


def _truth(run):
    """The nodes' own state at the end: each drive's CiA 402 state, the enable output."""
    bench = run.machine.bench
    drives = {d.name: v.state for d, v in zip(run.machine.drives, bench.drives, strict=True)}
    enable = bench.sim.safety_io.amplifiers_enabled()
    return drives, enable


def _assert_claims_true(run, tmp_path):
    """The summary's claims hold on the nodes; what it does not confirm is named."""
    s = run.summary
    drives, enable = _truth(run)
    assert set(s["drives_at_end"]) == set(drives)
    for name, claim in s["drives_at_end"].items():
        if claim == "unconfirmed":
            assert any(name in e and "not confirmed" in e for e in s["stop_path_errors"]), name
        else:
            assert claim == drives[name], name
    assert s["enable_output_at_end"] in ("off", "on", "unconfirmed")
    if s["enable_output_at_end"] == "off" or not s["amplifiers_enabled_at_end"]:
        assert not enable
    if s["enable_output_at_end"] != "off":
        assert s["amplifiers_enabled_at_end"]
        assert any("I/O node 41" in e for e in s["stop_path_errors"])
    log = read_log(tmp_path)
    assert len(log) == len(run.log) and list(log.columns) == list(run.log.columns)


def _assert_all_off(run, tmp_path):
    """Every drive disabled and the enable output off, on the nodes and in the summary."""
    drives, enable = _truth(run)
    assert set(drives.values()) <= DISABLED, drives
    assert not enable
    s = run.summary
    assert s["drives_at_end"] == drives
    assert s["enable_output_at_end"] == "off"
    assert s["amplifiers_enabled_at_end"] is False
    assert not [e for e in s["stop_path_errors"] if "not confirmed" in e]
    _assert_claims_true(run, tmp_path)


def test_a_normal_end_reads_the_enable_output_back_off(tmp_path):
    """A completed run leaves the I/O node's enable output off (the last frame, confirmed
    by reading 0x6200:1 back), every drive disabled and no command missed."""
    run = _run(tmp_path, duration=0.05)
    assert run.stop_reason == "completed"
    _assert_all_off(run, tmp_path)
    assert run.summary["stop_path_errors"] == []
    assert run.machine.bench.io_outputs == 0
    assert set(run.summary["rpdo_misses"].values()) == {0}
    assert {d.rpdo_misses for d in run.machine.bench.drives} == {0}


# fault, the stop reason, what the detail names
CONFIRMED = {
    "bus-off, recovering": (
        BusFaults(bus_off_at=0.05, bus_off_sends=6),
        "bus_error",
        "bus-off",
    ),
    "receive fails once": (
        BusFaults(receive_error_at=0.05, receive_errors=1),
        "bus_error",
        "receive failed",
    ),
    "drive EMCY": (BusFaults(drive_fault_at=0.05, drive_fault_node=2), "drive_fault", "drive 2"),
    "load-cell node EMCY": (
        BusFaults(node_emcy_at=0.05, node_emcy_node=40),
        "cell_node_fault",
        "load-cell node 40",
    ),
    "I/O node EMCY": (
        BusFaults(node_emcy_at=0.05, node_emcy_node=41),
        "io_node_fault",
        "I/O node 41",
    ),
    "RPDOs lost": (
        BusFaults(rpdo_lost_at=0.05, rpdo_lost_node=3),
        "rpdo_timeout",
        "drive 3 (e2)",
    ),
    "load-cell node silent": (
        BusFaults(silent_at=0.05, silent_node=40),
        "cell_node_silent",
        "load-cell node 40",
    ),
    "error frame": (BusFaults(error_frame_at=0.05), "bus_error", "error frame"),
    "refuses to enable": (BusFaults(refuse_enable_node=2), "enable_refused", "drive 2"),
}


@pytest.mark.parametrize("case", CONFIRMED)
def test_a_fault_stops_by_name_with_every_drive_and_the_enable_confirmed_off(tmp_path, case):
    """The named stop; the drives disabled and the enable output off, on the nodes and as
    the summary says."""
    bus_faults, reason, named = CONFIRMED[case]
    run = _run(tmp_path, bus_faults)
    assert run.stop_reason == reason, run.summary["stop_detail"]
    assert named in run.summary["stop_detail"]
    _assert_all_off(run, tmp_path)


def test_a_bus_off_that_recovers_is_retried_until_confirmed(tmp_path):
    """The controller refuses six sends (the trip's, the quick stop's, ...): the stop path
    resends until the drives answer disabled, and lists the failed sends on the way."""
    run = _run(tmp_path, BusFaults(bus_off_at=0.05, bus_off_sends=6))
    errors = run.summary["stop_path_errors"]
    assert any("bus-off" in e for e in errors)
    assert run.machine.bench.drives[0].state == "SWITCH ON DISABLED"


def test_a_dead_bus_is_not_reported_as_a_clean_stop(tmp_path):
    """Bus-off for good: nothing reaches the nodes, which stay enabled; the summary says
    the amplifiers are not known off and names every drive and the I/O node."""
    run = _run(tmp_path, BusFaults(bus_off_at=0.05))
    assert run.stop_reason == "bus_error"
    assert "bus-off" in run.summary["stop_detail"]
    s = run.summary
    drives, enable = _truth(run)
    assert set(drives.values()) == {"OPERATION ENABLED"} and enable  # the truth: still on
    assert s["amplifiers_enabled_at_end"] is True
    assert set(s["drives_at_end"].values()) == {"unconfirmed"}
    assert s["enable_output_at_end"] == "unconfirmed"
    for name in [*drives, "I/O node 41"]:
        assert any(name in e and "not confirmed" in e for e in s["stop_path_errors"]), name
    _assert_claims_true(run, tmp_path)


def test_a_receive_that_keeps_failing_confirms_nothing(tmp_path):
    """The host's receive fails from 0.05 s on: a bus_error (not an exception); its commands
    still reach the nodes (which disable), but it cannot read that back, and says so."""
    run = _run(tmp_path, BusFaults(receive_error_at=0.05, receive_errors=None))
    assert run.stop_reason == "bus_error"
    assert "receive failed" in run.summary["stop_detail"]
    drives, enable = _truth(run)
    assert set(drives.values()) <= DISABLED and not enable
    assert set(run.summary["drives_at_end"].values()) == {"unconfirmed"}
    _assert_claims_true(run, tmp_path)


def test_a_silent_drive_is_named_unconfirmed_with_the_enable_output_off(tmp_path):
    """A drive that stops answering: drive_silent; its state cannot be read, so the summary
    says unconfirmed for it (the others and the enable output confirmed off)."""
    run = _run(tmp_path, BusFaults(silent_at=0.05, silent_node=2))
    assert run.stop_reason == "drive_silent"
    assert "drive 2 (s2)" in run.summary["stop_detail"]
    s = run.summary
    assert s["drives_at_end"]["drive 2 (s2)"] == "unconfirmed"
    assert s["enable_output_at_end"] == "off" and s["amplifiers_enabled_at_end"] is False
    drives, enable = _truth(run)
    assert set(drives.values()) <= DISABLED and not enable  # unpowered on the node too
    _assert_claims_true(run, tmp_path)


def test_an_io_node_emcy_is_not_a_drive_fault(tmp_path):
    """An EMCY from the I/O node is io_node_fault, the EMCY decoded in the detail."""
    run = _run(tmp_path, BusFaults(node_emcy_at=0.05, node_emcy_node=41, node_emcy_code=0x5000))
    assert run.stop_reason == "io_node_fault"
    assert "I/O node 41: EMCY" in run.summary["stop_detail"]
    assert "0x5000" in run.summary["stop_detail"]


def test_a_few_lost_commands_are_counted_by_the_host_and_the_drive(tmp_path):
    """Two RPDOs to drive 1 lost (fewer than the watchdog's cycles): the run completes, and
    the host's count (statusword bit 12) equals the drive's and the frames dropped."""
    lost = RPDO_WATCHDOG_CYCLES - 1
    run = _run(tmp_path, BusFaults(rpdo_lost_at=0.05, rpdo_lost_node=1, rpdo_lost_frames=lost))
    assert run.stop_reason == "completed"
    bench = run.machine.bench
    assert bench.rpdos_lost == lost
    assert [d.rpdo_misses for d in bench.drives] == [lost, 0, 0]
    expected = {"drive 1 (e1)": lost, "drive 2 (s2)": 0, "drive 3 (e2)": 0}
    assert run.summary["rpdo_misses"] == expected
    _assert_all_off(run, tmp_path)


def test_lost_commands_fault_the_drive_at_its_deadline(tmp_path):
    """RPDOs to drive 3 lost from 0.05 s on: the drive's deadline monitoring (event timer
    0x1400:5 = 3 periods, written by the host) faults it with EMCY 0x8250 at the third
    missed SYNC, and the run stops as rpdo_timeout at that cycle."""
    run = _run(tmp_path, BusFaults(rpdo_lost_at=0.05, rpdo_lost_node=3))
    assert run.stop_reason == "rpdo_timeout"
    assert "0x8250" in run.summary["stop_detail"]
    d = run.machine.bench.drives[2]
    assert d.state == "FAULT" and d.fault_code == 0x8250
    assert d.od(0x1400, 5) == RPDO_WATCHDOG_CYCLES  # ms, at the 1 ms period
    t_end = 0.05 + RPDO_WATCHDOG_CYCLES * 1e-3
    assert run.log.t.dropna().iloc[-1] == pytest.approx(t_end, abs=2e-3)
    _assert_all_off(run, tmp_path)


def test_the_host_bounds_lost_commands_of_a_drive_without_a_watchdog(tmp_path):
    """A drive without deadline monitoring keeps running on its last command; the host
    sees statusword bit 12 clear and stops as rpdo_timeout after the same three cycles."""
    faults = BusFaults(rpdo_lost_at=0.05, rpdo_lost_node=2, no_watchdog_node=2)
    run = _run(tmp_path, faults)
    assert run.stop_reason == "rpdo_timeout"
    assert "drive 2 (s2)" in run.summary["stop_detail"]
    assert "bit 12" in run.summary["stop_detail"]
    assert run.summary["rpdo_misses"]["drive 2 (s2)"] == RPDO_WATCHDOG_CYCLES
    assert run.machine.bench.drives[1].fault_code == 0  # no EMCY: the host named it
    _assert_all_off(run, tmp_path)  # the enable output off unpowered it


def test_the_estop_input_ends_with_the_enable_output_confirmed_off(tmp_path):
    """The I/O node's E-stop input: estop, and the stop's claims hold on the nodes."""
    run = _run(tmp_path, faults=Faults(estop_at=0.05))
    assert run.stop_reason == "estop"
    _assert_all_off(run, tmp_path)


def test_a_bus_off_during_the_normal_end_takes_the_stop_path(tmp_path):
    """Bus-off as the last cycle ends (the shutdown's frames refused): the orderly end
    stops as bus_error, every cycle logged, and the stop path confirms everything off."""
    run = _run(tmp_path, BusFaults(bus_off_at=0.0495, bus_off_sends=3), duration=0.05)
    assert run.stop_reason == "bus_error"
    assert run.summary["cycles"] == 50
    _assert_all_off(run, tmp_path)
