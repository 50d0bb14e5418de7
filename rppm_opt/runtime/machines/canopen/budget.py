r"""The bus budget: do one control cycle's frames fit the period at the bitrate?

Each cycle carries, in order: the SYNC (no data), every node's TPDOs (drive: statusword,
position actual, torque actual and velocity actual, 12 bytes: one CAN FD frame, or 8 + 4
bytes in two classic frames; analog node: 2 bytes per load-cell channel, four
channels a frame; I/O node: 1 byte of inputs), then, after the host's computation, every
drive's RPDO (controlword and target torque, 4 bytes). Heartbeats add one 1-byte frame per
node every ``heartbeat_ms``, counted pro rata. The cycle fits when

.. math::

    t_\text{bus} + t_\text{reserve} \le T, \qquad
    t_\text{bus} = \sum_\text{frames} \left(\frac{b_\text{nominal}}{f_\text{nominal}}
    + \frac{b_\text{data}}{f_\text{data}}\right),

with :math:`t_\text{reserve}` the part of the period kept for the host's read -> compute ->
write (``compute_reserve_us``).

Worst-case frame lengths with bit stuffing (11-bit identifiers):

- classic CAN, :math:`n` data bytes (Davis, Burns, Bril and Lukkien 2007, eq. 1):
  :math:`b = 47 + 8n + \lfloor (33 + 8n) / 4 \rfloor` bits (135 for 8 bytes, 55 for a SYNC);
- CAN FD with bit-rate switch (ISO 11898-1:2015 frame layout): at the nominal rate the
  arbitration field (17 bits, up to 4 stuff bits) and ACK, EOF and intermission (12 bits); at
  the data rate ESI and DLC, the data padded to the next FD length, dynamic stuff bits
  :math:`\lfloor (5 + 8n) / 4 \rfloor`, the stuff count (4 bits and its fixed stuff bit),
  the CRC (17 bits up to 16 bytes, else 21) with one fixed stuff bit per 4 bits, and the
  CRC delimiter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rppm_opt.errors import BusBudgetError, BusConfigError, InvalidInputError

__all__ = ["BusBudget", "Frame", "bus_budget", "classic_frame_bits", "fd_frame_bits"]

_FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def classic_frame_bits(n: int) -> int:
    """Worst-case bits of a classic CAN frame with ``n`` data bytes, 11-bit id, stuffing."""
    if not 0 <= n <= 8:
        raise InvalidInputError(f"a classic CAN frame carries 0..8 bytes, not {n!r}")
    return 47 + 8 * n + (33 + 8 * n) // 4


def fd_frame_bits(n: int) -> tuple[int, int]:
    """Worst-case (nominal-rate, data-rate) bits of a CAN FD frame with ``n`` data bytes."""
    if not 0 <= n <= 64:
        raise InvalidInputError(f"a CAN FD frame carries 0..64 bytes, not {n!r}")
    padded = next(k for k in _FD_LENGTHS if k >= n)
    nominal = 17 + 4 + 12
    crc = 17 if padded <= 16 else 21
    data = 5 + 8 * padded + (5 + 8 * padded) // 4 + 5 + crc + math.ceil(crc / 4) + 1
    return nominal, data


@dataclass(frozen=True)
class Frame:
    """One cyclic frame: what it is, its data bytes and how often per cycle."""

    name: str
    nbytes: int
    per_cycle: float = 1.0


@dataclass(frozen=True)
class BusBudget:
    """One cycle's traffic against the period.

    Attributes:
        frames: the cyclic frames.
        bits_nominal, bits_data: worst-case bits per cycle at each rate.
        bus_time_us: their transmission time per cycle.
        reserve_us: time kept for the host's cycle.
        period_us: the control period.
        kind: ``"classic CAN 1000 kbit/s"`` or ``"CAN FD 1000/5000 kbit/s"``.
    """

    frames: tuple[Frame, ...]
    bits_nominal: float
    bits_data: float
    bus_time_us: float
    reserve_us: float
    period_us: float
    kind: str

    @property
    def frames_per_cycle(self) -> float:
        return sum(f.per_cycle for f in self.frames)

    @property
    def load(self) -> float:
        """Bus load: bus time over the period."""
        return self.bus_time_us / self.period_us

    @property
    def fits(self) -> bool:
        return self.bus_time_us + self.reserve_us <= self.period_us

    def describe(self) -> str:
        return (
            f"{self.frames_per_cycle:.2f} frames, {self.bits_nominal + self.bits_data:.0f} bits "
            f"worst case per cycle on {self.kind}: {self.bus_time_us:.0f} us of bus time + "
            f"{self.reserve_us:.0f} us compute reserve against a {self.period_us:.0f} us period "
            f"(bus load {100 * self.load:.0f} %)"
        )


def cycle_frames(
    n_drives: int, n_cells: int, period_ms: float, heartbeat_ms: float, fd: bool = False
):
    """The cyclic frames of a layout (see the module docstring)."""
    frames = [Frame("SYNC", 0)]
    for k in range(n_drives):
        if fd:
            frames.append(Frame(f"drive {k} TPDO1", 12))
        else:
            frames += [Frame(f"drive {k} TPDO1", 8), Frame(f"drive {k} TPDO2", 4)]
    for k in range(0, n_cells, 4):
        frames.append(Frame(f"cells TPDO{2 + k // 4}", 2 * min(4, n_cells - k)))
    frames.append(Frame("I/O TPDO1", 1))
    frames += [Frame(f"drive {k} RPDO1", 4) for k in range(n_drives)]
    frames.append(Frame("heartbeats", 1, (n_drives + 2) * period_ms / heartbeat_ms))
    return tuple(frames)


def _count(name: str, value, *, positive: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < (1 if positive else 0):
        kind = "a positive integer" if positive else "a whole number >= 0"
        raise BusConfigError(f"{name} = {value!r} is not {kind}")


def _time(name: str, value, *, zero: bool = False) -> None:
    ok = not isinstance(value, bool) and isinstance(value, (int, float))
    try:
        ok = ok and math.isfinite(value) and (value >= 0 if zero else value > 0)
    except OverflowError:
        ok = False
    if not ok:
        kind = "finite and >= 0" if zero else "finite and positive"
        raise BusConfigError(f"{name} = {value!r} is not {kind}")


def bus_budget(
    n_drives: int,
    n_cells: int,
    *,
    period_ms: float,
    bitrate: int,
    fd: bool = False,
    data_bitrate: int | None = None,
    heartbeat_ms: float = 10.0,
    compute_reserve_us: float = 300.0,
) -> BusBudget:
    """The worst-case traffic of ``n_drives`` drives and ``n_cells`` load-cell channels.

    Every argument is checked (counts whole and not negative, rates and times finite and
    positive, the reserve finite and not negative): a bad one raises
    :class:`~rppm_opt.errors.BusConfigError` naming it and quoting the value.
    """
    _count("n_drives", n_drives)
    _count("n_cells", n_cells)
    _count("bitrate", bitrate, positive=True)
    if data_bitrate is not None:
        _count("data_bitrate", data_bitrate, positive=True)
    _time("period_ms", period_ms)
    _time("heartbeat_ms", heartbeat_ms)
    _time("compute_reserve_us", compute_reserve_us, zero=True)
    frames = cycle_frames(n_drives, n_cells, period_ms, heartbeat_ms, fd)
    nom = dat = 0.0
    if fd:
        data_bitrate = data_bitrate or bitrate
        for f in frames:
            a, b = fd_frame_bits(f.nbytes)
            nom += a * f.per_cycle
            dat += b * f.per_cycle
        kind = f"CAN FD {bitrate // 1000}/{data_bitrate // 1000} kbit/s"
        t = nom / bitrate + dat / data_bitrate
    else:
        nom = sum(classic_frame_bits(f.nbytes) * f.per_cycle for f in frames)
        kind = f"classic CAN {bitrate // 1000} kbit/s"
        t = nom / bitrate
    return BusBudget(frames, nom, dat, t * 1e6, compute_reserve_us, period_ms * 1e3, kind)


def check_budget(n_drives: int, n_cells: int, settings) -> BusBudget:
    """:func:`bus_budget` for a
    :class:`~rppm_opt.runtime.machines.canopen.config.BusSettings`; refuses a layout that
    does not fit with :class:`~rppm_opt.errors.BusBudgetError` (the numbers, and what CAN FD
    or a longer period would give)."""
    s = settings
    b = bus_budget(
        n_drives,
        n_cells,
        period_ms=s.period_ms,
        bitrate=s.bitrate,
        fd=s.fd,
        data_bitrate=s.data_bitrate,
        heartbeat_ms=s.heartbeat_ms,
        compute_reserve_us=s.compute_reserve_us,
    )
    if b.fits:
        return b
    hints = []
    if not s.fd:
        fd = bus_budget(
            n_drives,
            n_cells,
            period_ms=s.period_ms,
            bitrate=s.bitrate,
            fd=True,
            data_bitrate=5_000_000,
            heartbeat_ms=s.heartbeat_ms,
            compute_reserve_us=s.compute_reserve_us,
        )
        verdict = "fits" if fd.fits else "does not fit either"
        hints.append(
            f"CAN FD with a 5 Mbit/s data phase (fd = true, data_bitrate = 5000000) needs "
            f"{fd.bus_time_us:.0f} us and {verdict}"
        )
    free = b.bus_time_us + b.reserve_us
    hints.append(f"a period of at least {math.ceil(free / 100) / 10:g} ms would fit")
    raise BusBudgetError(
        f"{n_drives} drives and {n_cells} load-cell channels do not fit: {b.describe()}; "
        + "; ".join(hints)
    )
