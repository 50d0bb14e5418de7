"""The bus configuration (TOML) and the bus budget: the shipped lab file, named errors."""

import tomllib

import pytest

import rppm_opt as ro
from rppm_opt.errors import BusBudgetError, BusConfigError
from rppm_opt.runtime.machines.canopen import (
    LAB_CONFIG,
    BusConfig,
    bus_budget,
    check_budget,
    load_config,
)
from rppm_opt.runtime.machines.canopen.budget import classic_frame_bits
from rppm_opt.runtime.machines.canopen.config import BusSettings, parse_config


def _lab() -> dict:
    return tomllib.loads(LAB_CONFIG.read_text())


def test_lab_file_describes_the_thesis_six_bar():
    """lab.toml drives e1, s2, e2 at 274,432 counts per joint revolution (512 x 4 x 134)."""
    c = load_config(LAB_CONFIG).for_robot(ro.RPPM.preset("6bar"))
    assert [a.joint for a in c.axes] == ["e1", "s2", "e2"]
    assert {a.counts_per_rev for a in c.axes} == {274_432}
    assert c.bus.interface == "socketcan" and c.bus.period == pytest.approx(1e-3)


@pytest.mark.parametrize(
    ("table", "key", "value"),
    [
        ("bus", "interface", "canx"),
        ("bus", "bitrate", 900_000),
        ("bus", "data_bitrate", 500_000),
        ("bus", "period_ms", -1.0),
        ("bus", "heartbeat_ms", "ten"),
        ("bus", "sync_ms", 1),
        ("cells", "node_id", 200),
        ("cells", "subindices", [1, 2, 3, 9]),
        ("io", "estop_bit", 8),
        ("axis0", "joint", "w1"),
        ("axis0", "sign", 2),
        ("axis0", "node_id", 0),
        ("axis0", "gear_ratio", 0),
    ],
)
def test_bad_values_are_refused_by_name(table, key, value):
    """Each malformed entry raises BusConfigError naming the key and quoting the value."""
    data = _lab()
    target = data["axis"][0] if table == "axis0" else data[table]
    target[key] = value
    with pytest.raises(BusConfigError) as info:
        parse_config(data)
    message = str(info.value)
    assert key in message
    assert repr(value) in message or str(value) in message


def test_repeated_node_id_and_missing_axis_are_named():
    """Two nodes on one id, and a layout joint with no drive, are named errors."""
    data = _lab()
    data["axis"][1]["node_id"] = data["axis"][0]["node_id"]
    with pytest.raises(BusConfigError, match=r"node id\(s\) \[1\] used twice"):
        parse_config(data)
    hybrid = ro.RPPM(mechanism="6bar", actuated=("s1", "e1", "s2", "e2"))
    with pytest.raises(BusConfigError, match="'s1'"):
        load_config(LAB_CONFIG).for_robot(hybrid)


def test_unreadable_or_invalid_file(tmp_path):
    """A missing file and a file that is not TOML are named errors quoting the path."""
    with pytest.raises(BusConfigError, match=r"nowhere\.toml"):
        load_config(tmp_path / "nowhere.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[bus\ninterface = ")
    with pytest.raises(BusConfigError, match=r"bad\.toml"):
        load_config(bad)


def test_classic_frame_lengths_match_the_published_worst_case():
    """Worst-case stuffed lengths: 135 bits for 8 data bytes, 55 for none (Davis et al. 2007)."""
    assert classic_frame_bits(8) == 135
    assert classic_frame_bits(0) == 55
    assert classic_frame_bits(4) == 47 + 32 + 16


def test_six_drives_at_one_kilohertz_on_classic_can_are_refused_with_the_numbers():
    """8-bar, six drives, 1 kHz, 1 Mbit/s classic: refused, the bits summed by hand, FD named."""
    settings = BusSettings(fd=False, bitrate=1_000_000, period_ms=1.0, heartbeat_ms=10)
    with pytest.raises(BusBudgetError) as info:
        check_budget(6, 6, settings)
    # per drive TPDO1 8 B + TPDO2 4 B + RPDO1 4 B; SYNC; cells 8 B + 4 B; I/O 1 B; 8 heartbeats
    # of 1 B every 10 periods
    bits = 6 * (135 + 95 + 95) + 55 + 135 + 95 + 65 + 8 * 65 / 10
    b = bus_budget(6, 6, period_ms=1.0, bitrate=1_000_000, heartbeat_ms=10)
    assert b.bits_nominal == pytest.approx(bits)
    assert b.bus_time_us == pytest.approx(bits)  # 1 bit = 1 us at 1 Mbit/s
    message = str(info.value)
    assert f"{bits:.0f} bits" in message and "1000 us period" in message
    assert "CAN FD" in message


def test_thesis_layouts_fit_on_can_fd_and_the_eight_bar_needs_a_longer_period():
    """CAN FD 1/5 Mbit/s: the 6-bar (3 and 4 drives) fits at 1 kHz, six drives need > 1 ms."""
    fd = BusSettings(fd=True, bitrate=1_000_000, data_bitrate=5_000_000, period_ms=1.0)
    assert check_budget(3, 4, fd).fits
    assert check_budget(4, 4, fd).fits
    with pytest.raises(BusBudgetError, match=r"a period of at least 1\.2 ms"):
        check_budget(6, 6, fd)
    slower = BusSettings(fd=True, bitrate=1_000_000, data_bitrate=5_000_000, period_ms=1.25)
    assert check_budget(6, 6, slower).fits


def test_the_machine_refuses_a_layout_that_does_not_fit_before_opening_the_bus():
    """configure() checks the budget first: BusBudgetError, no bus opened."""
    from rppm_opt.runtime.machines.canopen import make_bus_machine

    robot = ro.RPPM.thesis()
    config = BusConfig.virtual(robot, channel="budget-refused", fd=False)
    m = make_bus_machine(robot, config=config)
    with pytest.raises(BusBudgetError, match="6 drives"):
        m.configure()
    assert m.transport is None
