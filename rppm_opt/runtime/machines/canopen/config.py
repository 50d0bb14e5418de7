"""The bus back-end's configuration: a TOML file read with :mod:`tomllib`, checked on load.

One file describes one machine on one bus (``rppm_opt/runtime/machines/canopen/lab.toml``
is the example shipped)::

    [bus]        interface, channel, bitrate, fd, data_bitrate, period_ms, heartbeat_ms, ...
    [motor]      the motor the loop's motor law is written for (volts -> torque, below)
    [[axis]]     one per actuated joint: joint, node_id, gear_ratio, encoder_counts,
                 rated_torque_mnm, sign, home_offset_counts
    [cells]      node_id of the analog-input node and, per load-cell channel, its 0x6401
                 sub-index (channels in the loop's order: wrist k platform x, then y)
    [io]         node_id of the digital I/O node and its bits (E-stop, limit latch in;
                 amplifier enable, limit reset out)

Every section is a table (``[[axis]]`` an array of tables; ``motor = "supra"`` is refused
with the table to write: one spelling per value), every key one of its section's (a typo is
named), every value of its type (a TOML ``true`` is not an integer, numbers are finite) and in
its range:

==========================  ==================================================================
bitrate                     a CiA 301 nominal bitrate (10 kbit/s ... 1 Mbit/s)
data_bitrate                1 .. 8 Mbit/s, at least ``bitrate`` with ``fd = true``
period_ms                   (0, 4294967.295] (the cycle period 0x1006 is UNSIGNED32 us)
heartbeat_ms                1 .. 65535 (0x1017, UNSIGNED16 ms); times ``heartbeat_misses``
                            at most 65535 (the consumer time 0x1016)
compute_reserve_us          0 <= reserve < the period
``pdo_timeout_ms``,         (0, 60000]
``sdo_timeout_ms``
node_id                     1 .. 127, every node's distinct
gear_ratio                  (0, 2**32 - 1] (0x6091); ``encoder_counts * gear_ratio`` counts
                            per joint turn 1 .. 2**31 - 1 (0x6064 is INTEGER32)
``encoder_counts``,         1 .. 2**32 - 1 (0x608F:1, 0x6076, UNSIGNED32)
``rated_torque_mnm``
home_offset_counts          INTEGER32; ``sign`` +1 or -1; joints distinct
subindices                  1 .. 8, distinct, at least one
bits                        0 .. 7; E-stop and limit inputs, enable and reset outputs distinct
==========================  ==================================================================

A bad value raises :class:`rppm_opt.errors.BusConfigError` naming the key and quoting the
value. :func:`read_eds` reads an EDS file the same way: a truncated or foreign file is named.
"""

from __future__ import annotations

import configparser
import math
import tomllib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from rppm_opt.errors import BusConfigError, MissingExtraError
from rppm_opt.models.drives import GEAR_RATIO

__all__ = [
    "DRIVE_OBJECTS",
    "IO_OBJECTS",
    "PDO_MAPPED",
    "AxisConfig",
    "BusConfig",
    "BusSettings",
    "CellConfig",
    "IOConfig",
    "load_config",
    "parse_config",
    "read_eds",
]

#: python-can interfaces accepted (a real bus is ``socketcan``; ``virtual`` is in-process).
INTERFACES = ("socketcan", "virtual", "pcan", "kvaser", "vector", "ixxat", "slcan", "gs_usb")
#: Classic CAN bitrates (CiA 301 bit timing table), bit/s.
CLASSIC_BITRATES = (10_000, 20_000, 50_000, 125_000, 250_000, 500_000, 800_000, 1_000_000)


@dataclass(frozen=True)
class BusSettings:
    """The bus and its timing.

    Attributes:
        interface: python-can interface name (``socketcan`` on a Linux lab PC).
        channel: interface channel (``can0``; any name on the virtual bus).
        bitrate: nominal (arbitration) bitrate, bit/s.
        fd: CAN FD frames (bit-rate switch in the data phase).
        data_bitrate: CAN FD data-phase bitrate, bit/s (ignored for classic CAN).
        period_ms: control period = SYNC period, ms.
        heartbeat_ms: producer heartbeat time written to every node (0x1017), ms.
        heartbeat_misses: heartbeat consumer time, in producer periods (a node silent this
            long is lost).
        compute_reserve_us: part of each period kept free of bus traffic for the host's
            cycle (read -> compute -> write), us.
        pdo_timeout_ms: how long a read waits for a node's TPDOs after the SYNC, ms.
        sdo_timeout_ms: SDO response timeout at configuration, ms.
    """

    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = 1_000_000
    fd: bool = True
    data_bitrate: int = 5_000_000
    period_ms: float = 1.0
    heartbeat_ms: int = 10
    heartbeat_misses: int = 3
    compute_reserve_us: float = 300.0
    pdo_timeout_ms: float = 1.0
    sdo_timeout_ms: float = 300.0

    @property
    def period(self) -> float:
        return self.period_ms * 1e-3


@dataclass(frozen=True)
class AxisConfig:
    """One CiA 402 drive on one actuated joint.

    Attributes:
        joint: the robot joint it drives (``s1`` ... ``e3``).
        node_id: CANopen node id, 1..127.
        gear_ratio: gearhead ratio N (motor revolutions per joint revolution).
        encoder_counts: encoder increments per motor revolution (0x608F:1).
        rated_torque_mnm: motor rated torque (0x6076), mN m at the motor shaft; target and
            actual torque are per mille of it.
        sign: +1 or -1, direction of the drive's position relative to the joint angle.
        home_offset_counts: position actual value (increments) at joint angle zero.
    """

    joint: str
    node_id: int
    gear_ratio: float = GEAR_RATIO
    encoder_counts: int = 2048
    rated_torque_mnm: int = 115
    sign: int = 1
    home_offset_counts: int = 0

    @property
    def counts_per_rev(self) -> int:
        """Increments per joint revolution, encoder_counts * N."""
        return round(self.encoder_counts * self.gear_ratio)


@dataclass(frozen=True)
class CellConfig:
    """The analog-input node of the load cells.

    Attributes:
        node_id: CANopen node id.
        subindices: 0x6401 sub-index of each load-cell channel, in the loop's channel order
            (wrist k: 2k = platform x, 2k+1 = platform y).
    """

    node_id: int = 40
    subindices: tuple[int, ...] = (1, 2, 3, 4)


@dataclass(frozen=True)
class IOConfig:
    """The digital I/O node (CiA 401): safety inputs and the amplifier-enable output.

    Attributes:
        node_id: CANopen node id.
        estop_bit: input bit (0x6000:1) that is set while the E-stop is pressed.
        limit_bit: input bit set while a limit switch is latched.
        enable_bit: output bit (0x6200:1) that enables the amplifiers' power stage.
        reset_bit: output bit pulsed to clear a latched limit.
    """

    node_id: int = 41
    estop_bit: int = 0
    limit_bit: int = 1
    enable_bit: int = 0
    reset_bit: int = 1


@dataclass(frozen=True)
class BusConfig:
    """A whole machine on one bus.

    Attributes:
        bus: bus and timing.
        axes: one drive per actuated joint (any order; the robot's joints pick them).
        cells: the load-cell node.
        io: the digital I/O node.
        motor: name of the motor the loop's motor law uses (``regular`` or ``supra``).
        source: file the configuration came from (None if built in code).
    """

    bus: BusSettings = field(default_factory=BusSettings)
    axes: tuple[AxisConfig, ...] = ()
    cells: CellConfig = field(default_factory=CellConfig)
    io: IOConfig = field(default_factory=IOConfig)
    motor: str = "regular"
    source: str | None = None

    def axis(self, joint: str) -> AxisConfig:
        for a in self.axes:
            if a.joint == joint:
                return a
        raise BusConfigError(
            f"no [[axis]] drives joint {joint!r} (configured: {[a.joint for a in self.axes]})"
        )

    def node_ids(self) -> tuple[int, ...]:
        return (*(a.node_id for a in self.axes), self.cells.node_id, self.io.node_id)

    def for_robot(self, robot) -> BusConfig:
        """The axes of ``robot.actuated``, in that order; refuses a mismatch by name."""
        joints = tuple(robot.actuated)
        extra = sorted({a.joint for a in self.axes} - set(joints))
        if extra:
            raise BusConfigError(
                f"[[axis]] joints {extra} are not actuated in {robot.mechanism} {joints}"
            )
        nc = 2 * len(robot.branches)
        if len(self.cells.subindices) != nc:
            raise BusConfigError(
                f"cells.subindices = {list(self.cells.subindices)} has "
                f"{len(self.cells.subindices)} channels; the {robot.mechanism} has {nc} "
                f"(two per wrist)"
            )
        return replace(self, axes=tuple(self.axis(j) for j in joints))

    @classmethod
    def virtual(cls, robot, channel: str = "rppm-virtual", **bus) -> BusConfig:
        """The layout of ``robot`` on python-can's virtual bus: drives 1..n, cells 40, I/O 41.

        ``bus`` overrides :class:`BusSettings` fields, checked as the file's [bus] table is."""
        axes = tuple(AxisConfig(j, k + 1) for k, j in enumerate(robot.actuated))
        nc = 2 * len(robot.branches)
        settings = BusSettings(interface="virtual", channel=channel, pdo_timeout_ms=500.0)
        return cls(
            bus=_read_bus({**asdict(settings), **bus}),
            axes=axes,
            cells=CellConfig(subindices=tuple(range(1, nc + 1))),
        )


# -- ranges ------------------------------------------------------------------------------------
#: CiA 301 UNSIGNED32: 0x6076 rated torque, 0x608F:1 encoder increments, 0x6091:1 gear ratio.
UNSIGNED32 = 2**32 - 1
#: CiA 301 INTEGER32: 0x6064 position actual value (the home offset, the counts of a turn).
INTEGER32 = (-(2**31), 2**31 - 1)
#: Longest control (SYNC) period: the communication cycle period 0x1006 is UNSIGNED32 us.
MAX_PERIOD_MS = UNSIGNED32 / 1000
#: Longest PDO / SDO timeout: a wait of more than a minute is no longer a timeout.
MAX_TIMEOUT_MS = 60_000.0
#: Heartbeat producer (0x1017) and consumer (0x1016) times are UNSIGNED16 ms.
MAX_HEARTBEAT_MS = 65_535
#: Fastest CAN FD data phase, bit/s.
MAX_DATA_BITRATE = 8_000_000
JOINTS = ("s1", "e1", "s2", "e2", "s3", "e3")
MOTORS = ("regular", "supra")
_MISSING = object()


def _quote(value) -> str:
    """``repr(value)``, cut to 100 characters (a whole table pasted in the wrong place)."""
    text = repr(value)
    return text if len(text) <= 100 else text[:97] + "..."


def _table(value, where: str, write: str | None = None) -> dict:
    if not isinstance(value, dict):
        raise BusConfigError(
            f"{where} = {_quote(value)} is not a table: write {write or f'[{where}]'} and its keys"
        )
    return value


def _known(table: dict, fields, where: str) -> None:
    """Refuse a key that is not one of ``fields`` (a typo is named, not ignored)."""
    unknown = {k: v for k, v in table.items() if k not in fields}
    if unknown:
        listed = ", ".join(f"{k!r}: {_quote(v)}" for k, v in unknown.items())
        raise BusConfigError(
            f"unknown key(s) {{{listed}}} in {where}; the keys are {sorted(fields)}"
        )


def _value(table: dict, key: str, where: str, default):
    value = table.get(key, default)
    if value is _MISSING:
        raise BusConfigError(f"{where}.{key} is missing")
    return value


def _int(table: dict, key: str, where: str, default, lo: int, hi: int, why: str = "") -> int:
    """An integer (a TOML ``true`` is not 1) in ``lo..hi``."""
    value = _value(table, key, where, default)
    if isinstance(value, bool) or not isinstance(value, int):
        raise BusConfigError(f"{where}.{key} = {_quote(value)} is not an integer")
    if not lo <= value <= hi:
        raise BusConfigError(f"{where}.{key} = {_quote(value)} is outside {lo}..{hi}{why}")
    return value


def _float(
    table: dict, key: str, where: str, default, lo: float, hi: float, unit: str, *, zero=False
) -> float:
    """A finite number (an integer is read as a float) in ``(lo, hi]`` (``[lo, hi]`` with
    ``zero``)."""
    value = _value(table, key, where, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise BusConfigError(f"{where}.{key} = {_quote(value)} is not a number")
    try:
        x = float(value)
    except OverflowError:
        x = math.inf
    inside = lo <= x <= hi if zero else lo < x <= hi
    if not (math.isfinite(x) and inside):
        interval = ("[" if zero else "(") + f"{lo:g}, " + (f"{hi:g}]" if hi < math.inf else "inf)")
        raise BusConfigError(
            f"{where}.{key} = {_quote(value)} is not a finite number in {interval} {unit}"
        )
    return x


def _str(table: dict, key: str, where: str, default, choices=None) -> str:
    value = _value(table, key, where, default)
    if not isinstance(value, str) or not value:
        raise BusConfigError(f"{where}.{key} = {_quote(value)} is not a non-empty string")
    if choices is not None and value not in choices:
        raise BusConfigError(f"{where}.{key} = {value!r}: choose one of {list(choices)}")
    return value


def _read_bus(b: dict) -> BusSettings:
    """The [bus] table, every value checked (missing keys take the documented defaults)."""
    _known(b, BusSettings.__dataclass_fields__, "[bus]")
    d = BusSettings()
    interface = _str(b, "interface", "bus", d.interface, INTERFACES)
    channel = _str(b, "channel", "bus", d.channel)
    fd = _value(b, "fd", "bus", False)
    if not isinstance(fd, bool):
        raise BusConfigError(f"bus.fd = {_quote(fd)} is not a boolean (true or false)")
    bitrate = _int(b, "bitrate", "bus", d.bitrate, 1, MAX_DATA_BITRATE)
    if bitrate not in CLASSIC_BITRATES:
        raise BusConfigError(
            f"bus.bitrate = {bitrate!r}: a CANopen nominal bitrate is one of "
            f"{list(CLASSIC_BITRATES)}"
        )
    data_bitrate = _int(
        b,
        "data_bitrate",
        "bus",
        bitrate if not fd else d.data_bitrate,
        1,
        MAX_DATA_BITRATE,
        " bit/s",
    )
    if fd and not bitrate <= data_bitrate:
        raise BusConfigError(
            f"bus.data_bitrate = {data_bitrate!r}: CAN FD data phase runs at the nominal "
            f"bitrate (bus.bitrate = {bitrate}) up to {MAX_DATA_BITRATE} bit/s"
        )
    period_ms = _float(b, "period_ms", "bus", d.period_ms, 0.0, MAX_PERIOD_MS, "ms")
    heartbeat_ms = _int(
        b, "heartbeat_ms", "bus", d.heartbeat_ms, 1, MAX_HEARTBEAT_MS, " ms (0x1017, UNSIGNED16)"
    )
    misses = _int(b, "heartbeat_misses", "bus", d.heartbeat_misses, 1, MAX_HEARTBEAT_MS)
    if misses * heartbeat_ms > MAX_HEARTBEAT_MS:
        raise BusConfigError(
            f"bus.heartbeat_misses x bus.heartbeat_ms = {misses!r} x {heartbeat_ms!r} = "
            f"{misses * heartbeat_ms} ms exceeds the {MAX_HEARTBEAT_MS} ms a heartbeat "
            f"consumer time (0x1016, UNSIGNED16) holds"
        )
    reserve = _float(
        b, "compute_reserve_us", "bus", d.compute_reserve_us, 0.0, math.inf, "us", zero=True
    )
    if not reserve < period_ms * 1e3:
        raise BusConfigError(
            f"bus.compute_reserve_us = {_quote(b.get('compute_reserve_us', reserve))} leaves "
            f"no bus time in a period of bus.period_ms = {_quote(b.get('period_ms', period_ms))}"
        )
    return BusSettings(
        interface=interface,
        channel=channel,
        bitrate=bitrate,
        fd=fd,
        data_bitrate=data_bitrate,
        period_ms=period_ms,
        heartbeat_ms=heartbeat_ms,
        heartbeat_misses=misses,
        compute_reserve_us=reserve,
        pdo_timeout_ms=_float(
            b, "pdo_timeout_ms", "bus", d.pdo_timeout_ms, 0.0, MAX_TIMEOUT_MS, "ms"
        ),
        sdo_timeout_ms=_float(
            b, "sdo_timeout_ms", "bus", d.sdo_timeout_ms, 0.0, MAX_TIMEOUT_MS, "ms"
        ),
    )


def _read_axis(a, w: str) -> AxisConfig:
    a = _table(a, w, "[[axis]]")
    _known(a, AxisConfig.__dataclass_fields__, w)
    joint = _str(a, "joint", w, _MISSING, JOINTS)
    sign = _int(a, "sign", w, 1, -1, 1, ": +1 or -1")
    if sign == 0:
        raise BusConfigError(f"{w}.sign = {sign!r} must be +1 or -1")
    axis = AxisConfig(
        joint=joint,
        node_id=_int(a, "node_id", w, _MISSING, 1, 127, ": a CANopen node id is 1..127"),
        gear_ratio=_float(a, "gear_ratio", w, GEAR_RATIO, 0.0, UNSIGNED32, "(0x6091)"),
        encoder_counts=_int(a, "encoder_counts", w, 2048, 1, UNSIGNED32, " (0x608F:1, UNSIGNED32)"),
        rated_torque_mnm=_int(
            a, "rated_torque_mnm", w, 115, 1, UNSIGNED32, " mN m (0x6076, UNSIGNED32)"
        ),
        sign=sign,
        home_offset_counts=_int(a, "home_offset_counts", w, 0, *INTEGER32, " (INTEGER32)"),
    )
    if not 1 <= axis.counts_per_rev <= INTEGER32[1]:
        raise BusConfigError(
            f"{w}.encoder_counts x {w}.gear_ratio = {axis.encoder_counts!r} x "
            f"{_quote(a.get('gear_ratio', axis.gear_ratio))} = {axis.counts_per_rev} counts per "
            f"joint revolution; a turn is 1..{INTEGER32[1]} counts (0x6064 is INTEGER32)"
        )
    return axis


def _read_cells(c) -> CellConfig:
    c = _table(c, "cells")
    _known(c, CellConfig.__dataclass_fields__, "[cells]")
    subs = _value(c, "subindices", "cells", [1, 2, 3, 4])
    if not isinstance(subs, list) or not subs:
        raise BusConfigError(
            f"cells.subindices = {_quote(subs)} is not a list of 0x6401 sub-indices (1..8)"
        )
    for s in subs:
        if isinstance(s, bool) or not isinstance(s, int) or not 1 <= s <= 8:
            raise BusConfigError(
                f"cells.subindices = {_quote(subs)}: entry {_quote(s)} is not a 0x6401 "
                f"sub-index (1..8)"
            )
    if len(set(subs)) != len(subs):
        raise BusConfigError(f"cells.subindices = {subs!r} repeats a channel")
    node_id = _int(c, "node_id", "cells", 40, 1, 127, ": a CANopen node id is 1..127")
    return CellConfig(node_id, tuple(subs))


def _read_io(i) -> IOConfig:
    i = _table(i, "io")
    _known(i, IOConfig.__dataclass_fields__, "[io]")
    bits = ": an 8-bit port has bits 0..7"
    io = IOConfig(
        node_id=_int(i, "node_id", "io", 41, 1, 127, ": a CANopen node id is 1..127"),
        estop_bit=_int(i, "estop_bit", "io", 0, 0, 7, bits),
        limit_bit=_int(i, "limit_bit", "io", 1, 0, 7, bits),
        enable_bit=_int(i, "enable_bit", "io", 0, 0, 7, bits),
        reset_bit=_int(i, "reset_bit", "io", 1, 0, 7, bits),
    )
    for a, b in (("estop_bit", "limit_bit"), ("enable_bit", "reset_bit")):
        if getattr(io, a) == getattr(io, b):
            raise BusConfigError(
                f"io.{b} = {getattr(io, b)!r} is also io.{a}: each signal has its own bit"
            )
    return io


def parse_config(data: dict, source: str | None = None) -> BusConfig:
    """A :class:`BusConfig` from the parsed TOML tables, every value checked.

    Each section is a table (``[[axis]]`` an array of tables), every key is one of the
    section's fields (a typo is named), every value has its type (a TOML ``true`` is not an
    integer) and lies in its range: numbers finite, node ids 1..127 and distinct, joints
    distinct, the drive objects' ranges (0x6076, 0x608F, 0x6091 UNSIGNED32, the home offset
    and the counts of a joint turn INTEGER32), heartbeat times UNSIGNED16 ms, a compute
    reserve that leaves bus time in the period. ``[motor]`` is a table with ``name``:
    ``motor = "supra"`` is refused with the table to write, as every section of the wrong
    shape is. A bad value raises :class:`~rppm_opt.errors.BusConfigError` naming the key
    and quoting the value.
    """
    known = {"bus", "motor", "axis", "cells", "io"}
    data = _table(data, "the configuration", "its tables")
    unknown = sorted(set(data) - known)
    if unknown:
        raise BusConfigError(f"unknown table(s) {unknown}; expected {sorted(known)}")
    settings = _read_bus(_table(data.get("bus", {}), "bus"))

    m = _table(data.get("motor", {}), "motor", "[motor] with name = 'regular' or 'supra',")
    _known(m, ("name",), "[motor]")
    motor = _str(m, "name", "motor", "regular", MOTORS)

    raw_axes = data.get("axis", [])
    if not isinstance(raw_axes, list) or not raw_axes:
        raise BusConfigError(
            f"axis = {_quote(raw_axes)} is not an array of [[axis]] tables: give one per "
            f"actuated joint"
        )
    for k, a in enumerate(raw_axes):
        if not isinstance(a, dict):
            raise BusConfigError(
                f"axis = {_quote(raw_axes)}: axis[{k}] = {_quote(a)} is not a table: write "
                f"one [[axis]] table per actuated joint"
            )
    axes = tuple(_read_axis(a, f"axis[{k}]") for k, a in enumerate(raw_axes))
    for k, a in enumerate(axes):
        for j in range(k):
            if axes[j].joint == a.joint:
                raise BusConfigError(
                    f"axis[{k}].joint = {a.joint!r} is also axis[{j}].joint: one [[axis]] per joint"
                )
    cells = _read_cells(data.get("cells", {}))
    io = _read_io(data.get("io", {}))
    config = BusConfig(settings, axes, cells, io, motor, source)
    keys = [*(f"axis[{k}].node_id" for k in range(len(axes))), "cells.node_id", "io.node_id"]
    ids = config.node_ids()
    dup = sorted({n for n in ids if ids.count(n) > 1})
    if dup:
        users = ", ".join(f"{k} = {n}" for k, n in zip(keys, ids, strict=True) if n in dup)
        raise BusConfigError(f"node id(s) {dup} used twice: {users}")
    return config


#: Entries the host reads, writes or maps on a CiA 402 drive, index -> sub-indices (none: a
#: variable): device type, heartbeat, the PDO communication and mapping records it uses and
#: the profile objects.
DRIVE_OBJECTS: dict[int, tuple[int, ...]] = {
    0x1000: (),
    0x1017: (),
    0x1400: (1, 2),
    0x1600: tuple(range(9)),
    0x1800: (1, 2),
    0x1801: (1, 2),
    0x1A00: tuple(range(9)),
    0x1A01: tuple(range(9)),
    **dict.fromkeys((0x6040, 0x6041, 0x6060, 0x6061, 0x6064, 0x606C, 0x6071), ()),
    **dict.fromkeys((0x6072, 0x6076, 0x6077, 0x6502), ()),
    0x608F: (1, 2),
    0x6091: (1, 2),
}
#: The same for a CiA 401 I/O module (load-cell inputs 0x6401:1..8 in TPDO2, TPDO3).
IO_OBJECTS: dict[int, tuple[int, ...]] = {
    0x1000: (),
    0x1017: (),
    0x1400: (1, 2),
    0x1600: tuple(range(9)),
    **dict.fromkeys((0x1800, 0x1801, 0x1802), (1, 2)),
    **dict.fromkeys((0x1A00, 0x1A01, 0x1A02), tuple(range(9))),
    0x6000: (1,),
    0x6200: (1,),
    0x6401: tuple(range(1, 9)),
}


#: Entries the host maps into its PDOs: the file must mark them PDO-mappable.
PDO_MAPPED = frozenset(
    {(i, 0) for i in (0x6040, 0x6041, 0x6064, 0x606C, 0x6071, 0x6077)}
    | {(0x6000, 1), (0x6200, 1)}
    | {(0x6401, s) for s in range(1, 9)}
)


def _listed_objects(text: str) -> list[int]:
    """The indices an EDS lists in [MandatoryObjects], [OptionalObjects] and
    [ManufacturerObjects] (``SupportedObjects=n``, then ``1=0x1000`` ... ``n=...``)."""
    parser = configparser.RawConfigParser(inline_comment_prefixes=(";",), strict=False)
    parser.optionxform = str
    parser.read_string(text)
    indices = []
    for section in ("MandatoryObjects", "OptionalObjects", "ManufacturerObjects"):
        if parser.has_section(section):
            table = parser[section]
            for k in range(1, int(table.get("SupportedObjects", "0"), 0) + 1):
                indices.append(int(table[str(k)], 0))
    return indices


def read_eds(path: Path | str, node_id: int, objects: dict[int, tuple[int, ...]]):
    """The object dictionary of an EDS file, checked: it parses, ends with a complete line,
    holds every object it lists itself and every entry of ``objects`` (:data:`DRIVE_OBJECTS`,
    :data:`IO_OBJECTS`) with a data type and a default value (those of :data:`PDO_MAPPED`
    PDO-mappable).

    A file that cannot be read, does not parse (a truncated one) or lacks an entry raises
    :class:`~rppm_opt.errors.BusConfigError` naming the file and the entry; the result is
    what ``canopen.RemoteNode(node_id, od)`` takes.
    """
    try:
        import canopen
    except ImportError as exc:
        raise MissingExtraError.of(exc, "bus", "reading an EDS file") from exc
    p = Path(path)
    try:
        text = p.read_bytes()
        od = canopen.import_od(str(p), node_id)
        listed = _listed_objects(text.decode("latin-1"))
    except OSError as exc:
        raise BusConfigError(f"cannot read the EDS file {str(p)!r}: {exc}") from exc
    except (configparser.Error, ValueError, KeyError, IndexError, TypeError) as exc:
        raise BusConfigError(
            f"the EDS file {str(p)!r} does not parse (truncated or corrupt?): "
            f"{type(exc).__name__}: {exc}"
        ) from exc
    if text and not text.endswith(b"\n"):
        raise BusConfigError(
            f"the EDS file {str(p)!r} ends in the middle of a line ({text[-40:]!r}): truncated?"
        )
    missing = [f"0x{index:04X}" for index in listed if index not in od]
    for index, subs in objects.items():
        if index not in od:
            missing.append(f"0x{index:04X}")
            continue
        obj = od[index]
        entries = [obj] if not subs else [obj.subindices.get(s) for s in subs]
        for s, entry in zip(subs or (0,), entries, strict=True):
            name = f"0x{index:04X}:{s}" if subs else f"0x{index:04X}"
            if entry is None or getattr(entry, "data_type", None) is None:
                missing.append(name)
            elif entry.default is None:
                missing.append(f"{name} (DefaultValue)")
            elif (index, s) in PDO_MAPPED and not entry.pdo_mappable:
                missing.append(f"{name} (PDO-mappable)")
    if missing:
        raise BusConfigError(
            f"the EDS file {str(p)!r} lacks the object(s) {', '.join(dict.fromkeys(missing))} "
            f"it lists or the host uses (truncated or not the expected device?)"
        )
    return od


def load_config(path: Path | str) -> BusConfig:
    """Read and check a TOML configuration file."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise BusConfigError(f"cannot read bus configuration {str(p)!r}: {exc}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise BusConfigError(f"{str(p)!r} is not valid TOML: {exc}") from exc
    return parse_config(data, str(p))
