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

Every value is checked where it is read; a bad one raises
:class:`rppm_opt.errors.BusConfigError` naming the key and quoting the value.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

from rppm_opt.errors import BusConfigError
from rppm_opt.models.drives import GEAR_RATIO

__all__ = ["AxisConfig", "BusConfig", "BusSettings", "CellConfig", "IOConfig", "load_config"]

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
        """The layout of ``robot`` on python-can's virtual bus: drives 1..n, cells 40, I/O 41."""
        axes = tuple(AxisConfig(j, k + 1) for k, j in enumerate(robot.actuated))
        nc = 2 * len(robot.branches)
        settings = BusSettings(interface="virtual", channel=channel, pdo_timeout_ms=500.0)
        return cls(
            bus=replace(settings, **bus),
            axes=axes,
            cells=CellConfig(subindices=tuple(range(1, nc + 1))),
        )


def _get(table: dict, key: str, kind, where: str, default=None, *, required=False):
    if key not in table:
        if required:
            raise BusConfigError(f"{where}.{key} is missing")
        return default
    value = table[key]
    ok = isinstance(value, kind) and not (kind is not bool and isinstance(value, bool))
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value, ok = float(value), True
    if not ok:
        raise BusConfigError(f"{where}.{key} = {value!r} is not a {kind.__name__}")
    return value


def _node_id(value: int, where: str) -> int:
    if not 1 <= value <= 127:
        raise BusConfigError(f"{where} = {value!r}: a CANopen node id is 1..127")
    return value


def _positive(value, where: str):
    if not value > 0:
        raise BusConfigError(f"{where} = {value!r} must be positive")
    return value


def _bit(value: int, where: str) -> int:
    if not 0 <= value <= 7:
        raise BusConfigError(f"{where} = {value!r}: an 8-bit port has bits 0..7")
    return value


def parse_config(data: dict, source: str | None = None) -> BusConfig:
    """A :class:`BusConfig` from the parsed TOML tables (checked)."""
    known = {"bus", "motor", "axis", "cells", "io"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise BusConfigError(f"unknown table(s) {unknown}; expected {sorted(known)}")
    b = data.get("bus", {})
    d = BusSettings()
    interface = _get(b, "interface", str, "bus", d.interface)
    if interface not in INTERFACES:
        raise BusConfigError(f"bus.interface = {interface!r}: choose one of {list(INTERFACES)}")
    fd = _get(b, "fd", bool, "bus", False)
    bitrate = _positive(_get(b, "bitrate", int, "bus", d.bitrate), "bus.bitrate")
    if bitrate not in CLASSIC_BITRATES:
        raise BusConfigError(
            f"bus.bitrate = {bitrate!r}: a CANopen nominal bitrate is one of "
            f"{list(CLASSIC_BITRATES)}"
        )
    data_bitrate = _get(b, "data_bitrate", int, "bus", bitrate if not fd else d.data_bitrate)
    if fd and not bitrate <= data_bitrate <= 8_000_000:
        raise BusConfigError(
            f"bus.data_bitrate = {data_bitrate!r}: CAN FD data phase runs at the nominal "
            f"bitrate ({bitrate}) up to 8 Mbit/s"
        )
    settings = BusSettings(
        interface=interface,
        channel=_get(b, "channel", str, "bus", d.channel),
        bitrate=bitrate,
        fd=fd,
        data_bitrate=data_bitrate,
        period_ms=_positive(_get(b, "period_ms", float, "bus", d.period_ms), "bus.period_ms"),
        heartbeat_ms=_positive(
            _get(b, "heartbeat_ms", int, "bus", d.heartbeat_ms), "bus.heartbeat_ms"
        ),
        heartbeat_misses=_positive(
            _get(b, "heartbeat_misses", int, "bus", d.heartbeat_misses), "bus.heartbeat_misses"
        ),
        compute_reserve_us=_get(b, "compute_reserve_us", float, "bus", d.compute_reserve_us),
        pdo_timeout_ms=_positive(
            _get(b, "pdo_timeout_ms", float, "bus", d.pdo_timeout_ms), "bus.pdo_timeout_ms"
        ),
        sdo_timeout_ms=_positive(
            _get(b, "sdo_timeout_ms", float, "bus", d.sdo_timeout_ms), "bus.sdo_timeout_ms"
        ),
    )
    if settings.heartbeat_ms > 65535:
        raise BusConfigError(f"bus.heartbeat_ms = {settings.heartbeat_ms!r} exceeds 65535")
    unknown = {k: v for k, v in b.items() if k not in BusSettings.__dataclass_fields__}
    if unknown:
        raise BusConfigError(f"unknown key(s) {unknown} in [bus]")

    motor = _get(data.get("motor", {}), "name", str, "motor", "regular")
    if motor not in ("regular", "supra"):
        raise BusConfigError(f"motor.name = {motor!r}: choose 'regular' or 'supra'")

    axes = []
    raw_axes = data.get("axis", [])
    if not isinstance(raw_axes, list) or not raw_axes:
        raise BusConfigError("no [[axis]] tables: give one per actuated joint")
    joints = ("s1", "e1", "s2", "e2", "s3", "e3")
    for k, a in enumerate(raw_axes):
        w = f"axis[{k}]"
        joint = _get(a, "joint", str, w, required=True)
        if joint not in joints:
            raise BusConfigError(f"{w}.joint = {joint!r}: choose one of {list(joints)}")
        sign = _get(a, "sign", int, w, 1)
        if sign not in (1, -1):
            raise BusConfigError(f"{w}.sign = {sign!r} must be +1 or -1")
        unknown = {k: v for k, v in a.items() if k not in AxisConfig.__dataclass_fields__}
        if unknown:
            raise BusConfigError(f"unknown key(s) {unknown} in {w}")
        axes.append(
            AxisConfig(
                joint=joint,
                node_id=_node_id(_get(a, "node_id", int, w, required=True), f"{w}.node_id"),
                gear_ratio=_positive(
                    _get(a, "gear_ratio", float, w, GEAR_RATIO), f"{w}.gear_ratio"
                ),
                encoder_counts=_positive(
                    _get(a, "encoder_counts", int, w, 2048), f"{w}.encoder_counts"
                ),
                rated_torque_mnm=_positive(
                    _get(a, "rated_torque_mnm", int, w, 115), f"{w}.rated_torque_mnm"
                ),
                sign=sign,
                home_offset_counts=_get(a, "home_offset_counts", int, w, 0),
            )
        )
    seen: dict[str, int] = {}
    for a in axes:
        if a.joint in seen:
            raise BusConfigError(f"joint {a.joint!r} has two [[axis]] tables")
        seen[a.joint] = a.node_id

    c = data.get("cells", {})
    subs = _get(c, "subindices", list, "cells", [1, 2, 3, 4])
    for s in subs:
        if not isinstance(s, int) or not 1 <= s <= 8:
            raise BusConfigError(
                f"cells.subindices = {subs!r}: entry {s!r} is not a 0x6401 sub-index (1..8)"
            )
    if len(set(subs)) != len(subs):
        raise BusConfigError(f"cells.subindices = {subs!r} repeats a channel")
    cells = CellConfig(_node_id(_get(c, "node_id", int, "cells", 40), "cells.node_id"), tuple(subs))

    i = data.get("io", {})
    io = IOConfig(
        node_id=_node_id(_get(i, "node_id", int, "io", 41), "io.node_id"),
        estop_bit=_bit(_get(i, "estop_bit", int, "io", 0), "io.estop_bit"),
        limit_bit=_bit(_get(i, "limit_bit", int, "io", 1), "io.limit_bit"),
        enable_bit=_bit(_get(i, "enable_bit", int, "io", 0), "io.enable_bit"),
        reset_bit=_bit(_get(i, "reset_bit", int, "io", 1), "io.reset_bit"),
    )
    config = BusConfig(settings, tuple(axes), cells, io, motor, source)
    ids = config.node_ids()
    dup = sorted({n for n in ids if ids.count(n) > 1})
    if dup:
        raise BusConfigError(f"node id(s) {dup} used twice (axes, cells, io: {list(ids)})")
    return config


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
