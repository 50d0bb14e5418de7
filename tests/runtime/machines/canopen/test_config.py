"""The bus configuration (TOML) and the bus budget: the shipped lab file, named errors."""

import math
import tomllib

import pytest

import rppm_opt as ro
from rppm_opt.errors import BusBudgetError, BusConfigError, RPPMError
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
        # numbers that are not finite, out of the object's range, or of the wrong kind
        ("axis0", "gear_ratio", math.inf),
        ("axis0", "gear_ratio", math.nan),
        ("axis0", "gear_ratio", 1e300),
        ("axis0", "gear_ratio", 2**80),
        ("axis0", "gear_ratio", 1e-300),
        ("axis0", "rated_torque_mnm", 2**40),
        ("axis0", "rated_torque_mnm", 115.0),
        ("axis0", "encoder_counts", 2**40),
        ("axis0", "home_offset_counts", 2**40),
        ("axis0", "home_offset_counts", -(2**31) - 1),
        ("axis0", "node_id", 128),
        ("axis0", "node_id", True),
        ("axis0", "sign", 1.0),
        ("axis0", "sign", True),
        ("bus", "compute_reserve_us", math.nan),
        ("bus", "compute_reserve_us", -1.0),
        ("bus", "compute_reserve_us", 1000),
        ("bus", "period_ms", math.inf),
        ("bus", "period_ms", math.nan),
        ("bus", "period_ms", 0),
        ("bus", "period_ms", 1e300),
        ("bus", "period_ms", True),
        ("bus", "pdo_timeout_ms", math.inf),
        ("bus", "sdo_timeout_ms", 1e300),
        ("bus", "bitrate", True),
        ("bus", "bitrate", 1e6),
        ("bus", "fd", 1),
        ("bus", "data_bitrate", 2**70),
        ("bus", "heartbeat_ms", 0),
        ("bus", "heartbeat_ms", 70_000),
        ("bus", "heartbeat_misses", 10**30),
        ("bus", "heartbeat_misses", 0),
        ("bus", "channel", ""),
        ("bus", "channel", 0),
        ("bus", "interface", ["socketcan"]),
        ("cells", "subindices", [True, 2, 3, 4]),
        ("cells", "subindices", []),
        ("cells", "subindices", 5),
        ("cells", "node_id", -1),
        ("io", "enable_bit", -1),
        ("io", "reset_bit", 1.5),
        ("motor", "name", "super"),
        ("motor", "name", 1),
    ],
)
def test_bad_values_are_refused_by_name(table, key, value):
    """Each malformed entry raises BusConfigError naming the key and quoting the value."""
    data = _lab()
    target = data["axis"][0] if table == "axis0" else data[table]
    target[key] = value
    with pytest.raises(BusConfigError) as info:
        parse_config(data)
    assert isinstance(info.value, RPPMError)
    message = str(info.value)
    assert key in message
    assert repr(value) in message or str(value) in message


@pytest.mark.parametrize(
    ("section", "value"),
    [
        ("bus", 5),
        ("bus", [1, 2]),
        ("axis", [1, 2]),
        ("axis", {"joint": "e1", "node_id": 1}),
        ("axis", "e1"),
        ("axis", []),
        ("cells", 7),
        ("io", "x"),
        ("motor", "supra"),
        ("motor", 5),
    ],
)
def test_a_section_of_the_wrong_shape_is_refused_by_name(section, value):
    """A section given as a scalar or a list (or [[axis]] as one table) is named, not a
    TypeError deep in the parser; ``motor = "supra"`` is refused with the table to write."""
    data = _lab()
    data[section] = value
    with pytest.raises(BusConfigError) as info:
        parse_config(data)
    assert isinstance(info.value, RPPMError)
    message = str(info.value)
    assert section in message and repr(value) in message
    if section == "motor" and isinstance(value, str):
        assert "[motor]" in message and "name" in message


def test_an_axis_that_is_not_a_table_is_named_by_position():
    """``axis = [1, 2]`` style entries: the entry's index and value are named."""
    data = _lab()
    data["axis"][1] = 5
    with pytest.raises(BusConfigError, match=r"axis\[1\] = 5 is not a table"):
        parse_config(data)


@pytest.mark.parametrize(
    ("table", "key"),
    [("bus", "bitrat"), ("motor", "nam"), ("cells", "nodeid"), ("io", "enable"), ("axis0", "gear")],
)
def test_a_misspelt_key_is_named_in_every_section(table, key):
    """A typo is an unknown key, named with its section, in every table (not ignored)."""
    data = _lab()
    target = data["axis"][0] if table == "axis0" else data[table]
    target[key] = 12345
    with pytest.raises(BusConfigError) as info:
        parse_config(data)
    message = str(info.value)
    assert repr(key) in message and "12345" in message
    assert ("axis[0]" if table == "axis0" else f"[{table}]") in message


@pytest.mark.parametrize(
    ("table", "key", "value", "other"),
    [
        ("io", "limit_bit", 0, "io.estop_bit"),
        ("io", "reset_bit", 0, "io.enable_bit"),
        ("axis1", "joint", "e1", "axis[0].joint"),
        ("axis1", "node_id", 1, "axis[0].node_id"),
        ("cells", "node_id", 41, "io.node_id"),
        ("bus", "compute_reserve_us", 1000.0, "bus.period_ms"),
        ("bus", "heartbeat_ms", 30_000, "bus.heartbeat_misses"),
        ("bus", "data_bitrate", 500_000, "bus.bitrate"),
    ],
)
def test_values_that_clash_with_another_key_name_both(table, key, value, other):
    """Two inputs on one bit, the enable and the reset on one output bit, a joint or a node id
    used twice, a reserve that leaves no bus time, a heartbeat consumer time beyond 0x1016's
    16 bits: both keys are named and the value quoted."""
    data = _lab()
    target = data["axis"][1] if table == "axis1" else data[table]
    target[key] = value
    with pytest.raises(BusConfigError) as info:
        parse_config(data)
    message = str(info.value)
    assert key in message and other in message and repr(value) in message


def test_a_negative_reserve_or_a_nan_does_not_make_a_layout_fit():
    """The budget checks its inputs: a negative reserve made six classic drives "fit" at
    1010 % bus load, a NaN reserve raised a bare ValueError."""
    for reserve in (-1e4, math.nan, math.inf):
        with pytest.raises(BusConfigError, match=r"compute_reserve_us = -?(10000\.0|nan|inf)"):
            bus_budget(6, 6, period_ms=0.1, bitrate=1_000_000, compute_reserve_us=reserve)
    for key, value in (
        ("period_ms", math.inf),
        ("period_ms", 0.0),
        ("heartbeat_ms", -1.0),
        ("bitrate", 0),
        ("data_bitrate", -5),
        ("n_drives", -1),
    ):
        kw = {"period_ms": 1.0, "bitrate": 1_000_000, "fd": True, key: value}
        n = kw.pop("n_drives", 3)
        with pytest.raises(BusConfigError) as info:
            bus_budget(n, 4, **kw)
        assert f"{key} = {value!r}" in str(info.value)
    settings = BusSettings(fd=False, period_ms=1.0, compute_reserve_us=-1e4)
    with pytest.raises(BusConfigError, match="compute_reserve_us"):
        check_budget(6, 6, settings)


def test_the_virtual_layout_checks_its_settings():
    """``BusConfig.virtual(robot, period_ms=inf)`` is refused like the file's value (it ran
    one cycle and ended normally); an unknown setting is named."""
    robot = ro.RPPM.thesis()
    with pytest.raises(BusConfigError, match=r"bus\.period_ms = inf"):
        BusConfig.virtual(robot, period_ms=math.inf)
    with pytest.raises(BusConfigError, match="'perod_ms'"):
        BusConfig.virtual(robot, perod_ms=2.0)
    assert BusConfig.virtual(robot, period_ms=2.0).bus.period_ms == 2.0


def test_a_configuration_that_is_not_a_table_is_named():
    with pytest.raises(BusConfigError, match=r"\[1, 2\]"):
        parse_config([1, 2])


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


@pytest.mark.parametrize(
    ("line", "replacement", "quoted"),
    [
        ("period_ms = 1.0", "period_ms = inf", "bus.period_ms = inf"),
        ("compute_reserve_us = 300", "compute_reserve_us = nan", "bus.compute_reserve_us = nan"),
        ("bitrate = 1000000", "bitrate = true", "bus.bitrate = True"),
        ("gear_ratio = 134", "gear_ratio = -inf", "axis[0].gear_ratio = -inf"),
        ('[motor]\nname = "regular"', 'motor = "supra"', "motor = 'supra'"),
    ],
)
def test_the_file_values_toml_spells_are_refused_from_the_file(tmp_path, line, replacement, quoted):
    """TOML's own ``inf``, ``nan`` and ``true`` read from a file are refused by name (an
    infinite period ran one cycle and ended normally)."""
    text = LAB_CONFIG.read_text()
    assert line in text
    path = tmp_path / "lab.toml"
    if replacement.startswith("motor"):  # a top-level key, before the first table
        text, replacement = replacement + "\n" + text, ""
    path.write_text(text.replace(line, replacement, 1))
    with pytest.raises(BusConfigError) as info:
        load_config(path)
    assert isinstance(info.value, RPPMError) and quoted in str(info.value)
