"""Property tests of the bus configuration: the lab file with its values replaced.

Each example starts from ``lab.toml`` (read with :mod:`tomllib`) and replaces one value (a
section, an ``[[axis]]`` table, a key, a list entry) by a drawn value (integers, floats with
NaN, infinities and huge ones, booleans, strings, lists, tables) or deletes it. It either
parses to a configuration that passes :func:`_independent_check` (every field re-read: the
values given, the documented ranges, distinct ids, and the bus budget's load within the
period when it says "fits"), or raises :class:`~rppm_opt.errors.BusConfigError` (an
RPPMError) whose message names the key and quotes the value. Derandomized: the same
examples each run; ``RPPM_HYPOTHESIS_EXAMPLES`` sets their number.
"""

import copy
import math
import os
import tomllib

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rppm_opt.errors import BusBudgetError, BusConfigError, RPPMError
from rppm_opt.runtime.machines.canopen import LAB_CONFIG, bus_budget, check_budget
from rppm_opt.runtime.machines.canopen.config import parse_config

EXAMPLES = int(os.environ.get("RPPM_HYPOTHESIS_EXAMPLES", "150"))
COMMON = {
    "deadline": None,
    "derandomize": True,
    "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large],
}
LAB = tomllib.loads(LAB_CONFIG.read_text())
DELETE = object()

# The documented ranges, written out here (CiA 301 / 402 / 401 and the module docstring)
NOMINAL_BITRATES = {10_000, 20_000, 50_000, 125_000, 250_000, 500_000, 800_000, 1_000_000}
U32 = 2**32 - 1
I32 = 2**31 - 1
KEYS = {
    "bus": {
        "interface",
        "channel",
        "bitrate",
        "fd",
        "data_bitrate",
        "period_ms",
        "heartbeat_ms",
        "heartbeat_misses",
        "compute_reserve_us",
        "pdo_timeout_ms",
        "sdo_timeout_ms",
    },
    "motor": {"name"},
    "axis": {
        "joint",
        "node_id",
        "gear_ratio",
        "encoder_counts",
        "rated_torque_mnm",
        "sign",
        "home_offset_counts",
    },
    "cells": {"node_id", "subindices"},
    "io": {"node_id", "estop_bit", "limit_bit", "enable_bit", "reset_bit"},
}


def _paths(value, prefix=()):
    """Every place of the lab file a value sits: sections, tables, keys, list entries."""
    out = [prefix] if prefix else []
    if isinstance(value, dict):
        for k, v in value.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for k, v in enumerate(value):
            out += _paths(v, (*prefix, k))
    return out


PATHS = _paths(LAB)
TABLES = [
    ("bus",),
    ("motor",),
    ("cells",),
    ("io",),
    *(("axis", k) for k in range(len(LAB["axis"]))),
]

_special_ints = st.sampled_from(
    [0, 1, -1, 2, 7, 8, 40, 41, 127, 128, 65_535, 65_536, I32, I32 + 1, U32, U32 + 1, 2**63,
     10**30, -(2**31) - 1, 1_000_000, 5_000_000, 8_000_001, 500_000]
)  # fmt: skip
_special_floats = st.sampled_from(
    [math.nan, math.inf, -math.inf, 1e300, -1e300, 5e-324, -0.0, 0.0, 0.25, 0.3, 1.25, 1e6,
     4.3e6, 6e4, 60_000.5, 134.5]
)  # fmt: skip
SCALARS = st.one_of(
    st.integers(),
    st.integers(min_value=-3, max_value=140),
    _special_ints,
    st.floats(),
    st.floats(min_value=0.0, max_value=5000.0),
    _special_floats,
    st.booleans(),
    st.text(max_size=10),
    st.sampled_from(["socketcan", "virtual", "regular", "supra", "s1", "e1", "e3", "w1", ""]),
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(st.sampled_from(["joint", "node_id", "name", "x", ""]), inner, max_size=3)
    ),
    max_leaves=6,
)


def _like(original):
    """Values of the original's kind around it (most of them valid or just outside)."""
    if isinstance(original, bool):
        return st.booleans()
    if isinstance(original, int):
        return st.integers(min_value=-2, max_value=2 * original + 200)
    if isinstance(original, float):
        return st.floats(min_value=0.0, max_value=4 * original + 10.0)
    if isinstance(original, str):
        return st.sampled_from(["socketcan", "virtual", "pcan", "can1", "regular", "supra"])
    if isinstance(original, list) and all(type(v) is int for v in original):
        return st.lists(st.integers(min_value=0, max_value=9), max_size=9)
    return VALUES


def _at(data: dict, path: tuple):
    for k in path:
        data = data[k]
    return data


def _put(data: dict, path: tuple, value) -> None:
    target = data
    for k in path[:-1]:
        target = target[k]
    if value is DELETE:
        del target[path[-1]]
    else:
        target[path[-1]] = value


def _name(path: tuple) -> str:
    """The name a message must carry for ``path``: its key, or ``axis[k]`` for a table."""
    last = [p for p in path if isinstance(p, str)][-1]
    if path[0] == "axis" and len(path) == 2:
        return f"axis[{path[1]}]"
    return last


def _number(x, lo, hi, *, lo_open=True) -> bool:
    return (
        isinstance(x, float) and math.isfinite(x) and (lo < x if lo_open else lo <= x) and x <= hi
    )


def _integer(x, lo, hi) -> bool:
    return type(x) is int and lo <= x <= hi


def _independent_check(data: dict, config) -> None:
    """Re-read every field of a parsed configuration against the documented ranges and the
    values the file gave."""
    b = config.bus
    assert isinstance(b.interface, str) and b.interface
    assert isinstance(b.channel, str) and b.channel
    assert type(b.fd) is bool
    assert b.bitrate in NOMINAL_BITRATES and type(b.bitrate) is int
    assert _integer(b.data_bitrate, 1, 8_000_000)
    assert not b.fd or b.data_bitrate >= b.bitrate
    assert _number(b.period_ms, 0.0, U32 / 1000)
    assert _integer(b.heartbeat_ms, 1, 65_535)
    assert _integer(b.heartbeat_misses, 1, 65_535)
    assert b.heartbeat_ms * b.heartbeat_misses <= 65_535
    assert _number(b.compute_reserve_us, 0.0, b.period_ms * 1e3, lo_open=False)
    assert b.compute_reserve_us < b.period_ms * 1e3
    assert _number(b.pdo_timeout_ms, 0.0, 60_000.0)
    assert _number(b.sdo_timeout_ms, 0.0, 60_000.0)
    assert config.motor in ("regular", "supra")
    joints = [a.joint for a in config.axes]
    assert len(set(joints)) == len(joints) >= 1
    for a in config.axes:
        assert a.joint in ("s1", "e1", "s2", "e2", "s3", "e3")
        assert _number(a.gear_ratio, 0.0, U32)
        assert _integer(a.encoder_counts, 1, U32)
        assert _integer(a.rated_torque_mnm, 1, U32)
        assert type(a.sign) is int and a.sign in (1, -1)
        assert _integer(a.home_offset_counts, -(2**31), I32)
        assert 1 <= round(a.encoder_counts * a.gear_ratio) <= I32
    subs = config.cells.subindices
    assert isinstance(subs, tuple) and 1 <= len(subs) == len(set(subs))
    assert all(_integer(s, 1, 8) for s in subs)
    io = config.io
    for bit in (io.estop_bit, io.limit_bit, io.enable_bit, io.reset_bit):
        assert _integer(bit, 0, 7)
    assert io.estop_bit != io.limit_bit and io.enable_bit != io.reset_bit
    ids = config.node_ids()
    assert all(_integer(n, 1, 127) for n in ids) and len(set(ids)) == len(ids)
    # the values the file gave are the values read
    fields = {"bus": b, "cells": config.cells, "io": io}
    for section, obj in fields.items():
        for key, value in data.get(section, {}).items():
            got = getattr(obj, key)
            assert got == (tuple(value) if isinstance(value, list) else value), (section, key)
    assert config.motor == data.get("motor", {}).get("name", "regular")
    for a, given_ in zip(config.axes, data["axis"], strict=True):
        for key, value in given_.items():
            assert getattr(a, key) == value, key
    # the budget of the layout: fits with the load inside the period, or refused by name
    n, nc = len(config.axes), len(subs)
    kw = {
        "period_ms": b.period_ms,
        "bitrate": b.bitrate,
        "fd": b.fd,
        "data_bitrate": b.data_bitrate,
        "heartbeat_ms": b.heartbeat_ms,
        "compute_reserve_us": b.compute_reserve_us,
    }
    raw = bus_budget(n, nc, **kw)
    assert math.isfinite(raw.bus_time_us) and raw.bus_time_us > 0
    try:
        budget = check_budget(n, nc, b)
    except BusBudgetError as exc:
        assert "do not fit" in str(exc)
        assert raw.bus_time_us + b.compute_reserve_us > b.period_ms * 1e3
    else:
        assert budget.fits
        assert 0.0 < budget.load <= 1.0 - b.compute_reserve_us / (b.period_ms * 1e3) + 1e-12


def _holds_table(value) -> bool:
    """A table, or a list holding one: the message then names the keys inside it."""
    if isinstance(value, dict):
        return True
    return isinstance(value, list) and any(_holds_table(v) for v in value)


def _parse_or_named(data: dict, changed: list[tuple[tuple, object]]) -> None:
    try:
        config = parse_config(data)
    except BusConfigError as exc:
        assert isinstance(exc, RPPMError)
        message = str(exc)
        named = [
            (path, value)
            for path, value in changed
            if _name(path) in message
            and (
                value is DELETE
                or _holds_table(value)
                or len(repr(value)) > 60
                or repr(value) in message
            )
        ]
        assert named, (message, changed)
    else:
        _independent_check(data, config)


@settings(max_examples=3 * EXAMPLES, **COMMON)
@given(path=st.sampled_from(PATHS), draw=st.data())
def test_one_value_replaced_parses_to_a_checked_config_or_is_named(path, draw):
    """One value of lab.toml replaced (by any value, or one of its kind nearby) or deleted:
    a checked configuration, or BusConfigError naming the key (a table by its name,
    ``axis[k]`` for an [[axis]] table) and quoting the value (for a table, or a list holding
    one, the message names the keys inside it instead)."""
    value = draw.draw(VALUES | _like(_at(LAB, path)) | st.just(DELETE), label="value")
    data = copy.deepcopy(LAB)
    _put(data, path, value)
    _parse_or_named(data, [(path, value)])


@settings(max_examples=EXAMPLES, **COMMON)
@given(paths=st.lists(st.sampled_from(PATHS), min_size=2, max_size=3), draw=st.data())
def test_several_values_replaced_name_one_of_them(paths, draw):
    """Two or three values replaced at once (the cross-checks: node ids, joints, bits, the
    reserve against the period, the heartbeat product): checked, or one of them named."""
    data = copy.deepcopy(LAB)
    done = []
    for path in paths:
        value = draw.draw(_like(_at(LAB, path)) | VALUES, label=str(path))
        try:
            _put(data, path, value)
        except (KeyError, IndexError, TypeError):
            continue  # inside a value an earlier change replaced
        done.append((path, value))
    _parse_or_named(data, done)


@settings(max_examples=EXAMPLES, **COMMON)
@given(table=st.sampled_from(TABLES), key=st.text(min_size=1, max_size=12), value=SCALARS)
def test_an_unknown_key_in_any_table_is_named(table, key, value):
    """A key that is not a field of its table (a typo) is refused, the key quoted."""
    section = table[0]
    if key in KEYS[section]:
        return
    data = copy.deepcopy(LAB)
    _put(data, (*table, key), value)
    try:
        parse_config(data)
    except BusConfigError as exc:
        assert repr(key) in str(exc)
    else:
        raise AssertionError(f"{table} {key!r} = {value!r} was accepted")
