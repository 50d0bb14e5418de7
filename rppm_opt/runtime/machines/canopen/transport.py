"""CANopen under the CiA 402 layer: PDOs, SYNC, NMT, heartbeat consumers, EMCY, SDO.

:class:`CanOpenTransport` owns one :class:`canopen.Network` on one python-can bus and gives
each node a :class:`NodeImage` (the
:class:`~rppm_opt.runtime.machines.canopen.cia402.ProcessImage` of a drive, or the cyclic
objects of an I/O node). One cycle is :meth:`CanOpenTransport.exchange`:

1. transmit the SYNC (the host is the SYNC producer, so SYNC runs at the control period);
2. wait until every node's TPDOs of that SYNC have arrived (``pdo_timeout_ms``); the values
   are decoded from the PDO maps (canopen's own decoding of the mapped objects);
3. the caller reads inputs, computes, sets outputs; :meth:`CanOpenTransport.send_outputs`
   transmits the RPDOs, which synchronous drives (transmission type 1) apply at the next
   SYNC.

Supervision, checked by :meth:`CanOpenTransport.check`: heartbeat consumers (a node whose
heartbeat is older than ``heartbeat_misses`` producer periods is lost), EMCY messages
(decoded by :class:`canopen.emcy.EmcyError`; named for the node that sent it: a drive's
``drive_fault``, or ``rpdo_timeout`` for its RPDO deadline monitoring, the load-cell node's
``cell_node_fault``, the I/O node's ``io_node_fault``), error frames, send and receive
failures (``bus_error``).

Lost process data: every drive's RPDO1 event timer (0x1400:5) is set to
:data:`RPDO_WATCHDOG_CYCLES` periods, so a drive that receives no command for that long
faults with EMCY 0x8250 (CiA 301 deadline monitoring). :attr:`CanOpenTransport.outputs_sent`
tells whether the drives' RPDOs went out since the last SYNC.
Heartbeat ages are measured on the caller's clock: wall time on a real bus, bus time
(SYNC count x period) on the in-process virtual bus, which runs free of the wall clock.

No background thread is started beyond python-can's notifier (SYNC, heartbeat and PDO
timers of canopen are not used); :meth:`CanOpenTransport.close` stops it.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from rppm_opt.errors import HardwareError, MissingExtraError, SafetyTripError

try:
    import can
    import canopen
    from canopen.emcy import EmcyError
    from canopen.sdo import SdoAbortedError, SdoCommunicationError
except ImportError as exc:
    raise MissingExtraError.of(exc, "bus", "the CANopen machine") from exc

from rppm_opt.runtime.machines.canopen.config import (
    DRIVE_OBJECTS,
    IO_OBJECTS,
    BusConfig,
    read_eds,
)

__all__ = ["DRIVE_EDS", "IO_EDS", "BusEvent", "CanOpenTransport", "NodeImage"]

EDS_DIR = Path(__file__).parent / "eds"
DRIVE_EDS = EDS_DIR / "cia402_drive.eds"
IO_EDS = EDS_DIR / "cia401_io.eds"

SYNC_COB = 0x080
_PDO_COBS = range(0x180, 0x580)
_SDO_REQUESTS = range(0x600, 0x680)

#: periods without a command after which a drive's RPDO deadline monitoring faults it
RPDO_WATCHDOG_CYCLES = 3
#: EMCY error code of an RPDO timeout (CiA 301, deadline monitoring by the event timer)
RPDO_TIMEOUT_EMCY = 0x8250
#: receive errors kept (a controller that keeps failing would fill the list)
_MAX_BUS_ERRORS = 100


class _FdPdoLength(logging.Filter):
    """canopen warns about PDOs over 8 bytes; a CAN FD PDO carries up to 64 (CiA 1301)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith("Max size of PDO exceeded")


logging.getLogger("canopen.pdo.base").addFilter(_FdPdoLength())


def encode_mapped(var, value: int) -> None:
    """Write ``value`` into its PDO's data with the object dictionary's encoding.

    canopen's ``PdoVariable.raw`` does the same but formats a debug message on every call;
    this is the hot path of a cycle, and every object mapped here is byte-aligned.
    """
    data = var.od.encode_raw(value)
    start = var.offset >> 3
    var.pdo_parent.data[start : start + len(data)] = data


def decode_mapped(var) -> int:
    """The value of a byte-aligned mapped object in its PDO's last data (OD decoding)."""
    start = var.offset >> 3
    return var.od.decode_raw(var.pdo_parent.data[start : start + (var.length >> 3)])


def close_network(net) -> None:
    """Stop ``net``'s notifier thread and shut its bus down; never raises (None: nothing)."""
    if net is None:
        return
    with contextlib.suppress(Exception):
        if net.notifier is not None:
            net.notifier.stop(1.0)
    with contextlib.suppress(Exception):
        if net.bus is not None:
            net.bus.shutdown()


class _Network(canopen.Network):
    """canopen's network, sending the PDOs as CAN FD frames (bit-rate switch) when asked."""

    fd = False
    after_send: Callable[[int], None] | None = None

    def send_message(self, can_id: int, data, remote: bool = False) -> None:
        if not self.bus:
            raise HardwareError(
                f"CAN frame 0x{can_id:03X} not sent: the network is not connected to a bus"
            )
        fd = self.fd and can_id in _PDO_COBS
        msg = can.Message(
            is_extended_id=can_id > 0x7FF,
            arbitration_id=can_id,
            data=data,
            is_remote_frame=remote,
            is_fd=fd,
            bitrate_switch=fd,
        )
        with self.send_lock:
            self.bus.send(msg)
        self.check()
        if self.after_send is not None:
            self.after_send(can_id)


class _ErrorFrames(can.Listener):
    def __init__(self, sink: list) -> None:
        self.sink = sink

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame and len(self.sink) < _MAX_BUS_ERRORS:
            self.sink.append(f"error frame 0x{msg.arbitration_id:X} data {bytes(msg.data).hex()}")

    def on_error(self, exc: Exception) -> None:
        if len(self.sink) < _MAX_BUS_ERRORS:
            self.sink.append(f"receive failed: {exc!r}")


@dataclass
class BusEvent:
    """A supervision event: ``kind`` (``emcy``, ``heartbeat``, ...) of node ``node_id``."""

    kind: str
    node_id: int
    detail: str
    time: float


class NodeImage:
    """The cyclic objects and the SDO channel of one remote node (a ProcessImage).

    Args:
        node: the canopen remote node.
        label: what messages call it (``"drive 1 (e1)"``, ``"load-cell node 40"``).
    """

    def __init__(self, node: canopen.RemoteNode, label: str) -> None:
        self.node = node
        self.label = label
        self.tpdos: list = []  # maps expected on every SYNC
        self.rpdos: list = []
        self._in: dict[int, object] = {}  # index -> PdoVariable (or (index, sub) key)
        self._out: dict[int, object] = {}
        self.received: set[int] = set()
        self.seen: dict[int, int] = {}  # TPDO COB-ID -> the SYNC it last arrived after

    def fresh_since(self, sync: int) -> bool:
        """Every TPDO of this node arrived after SYNC number ``sync``."""
        return bool(self.tpdos) and all(self.seen.get(p.cob_id, -1) > sync for p in self.tpdos)

    def map_cyclic(self, tpdos: dict[int, list], rpdos: dict[int, tuple[list, int]]) -> None:
        """Write the PDO maps by SDO: ``{n: [(index, sub), ...]}`` TPDOs on every SYNC,
        ``{n: ([(index, sub), ...], transmission type)}`` RPDOs; every other PDO disabled."""
        node = self.node
        node.tpdo.read(from_od=True)
        node.rpdo.read(from_od=True)
        for maps, wanted, cob in ((node.tpdo, tpdos, 0x180), (node.rpdo, rpdos, 0x200)):
            for n, pdo in maps.map.items():
                spec = wanted.get(n)
                pdo.clear()
                if spec is None:
                    pdo.enabled = False
                    pdo.cob_id = pdo.predefined_cob_id or (cob + 0x100 * (n - 1) + node.id)
                    pdo.save()
                    continue
                entries, ttype = (spec, 1) if maps is node.tpdo else spec
                for index, sub in entries:
                    var = pdo.add_variable(index, sub)
                    if var.offset % 8 or var.length % 8:
                        raise HardwareError(f"{self.label}: 0x{index:04X} is not byte-aligned")
                    key = (index, sub) if index == 0x6401 else index
                    (self._in if maps is node.tpdo else self._out)[key] = var
                pdo.cob_id = cob + 0x100 * (n - 1) + node.id
                pdo.trans_type = ttype
                pdo.enabled = True
                pdo.save()
                (self.tpdos if maps is node.tpdo else self.rpdos).append(pdo)

    # -- ProcessImage ---------------------------------------------------------------------
    def set_output(self, index, value: int) -> None:
        encode_mapped(self._out[index], value)

    def input(self, index) -> int:
        return decode_mapped(self._in[index])

    def sdo_read(self, index: int, subindex: int = 0) -> int:
        try:
            obj = self.node.sdo[index]
            return (obj[subindex] if subindex or not hasattr(obj, "raw") else obj).raw
        except (SdoAbortedError, SdoCommunicationError, KeyError, can.CanError) as exc:
            raise HardwareError(
                f"{self.label}: SDO read of 0x{index:04X}:{subindex} failed: {exc}"
            ) from exc

    def sdo_write(self, index: int, subindex: int, value: int) -> None:
        try:
            obj = self.node.sdo[index]
            (obj[subindex] if subindex or not hasattr(obj, "raw") else obj).raw = value
        except (SdoAbortedError, SdoCommunicationError, KeyError, can.CanError) as exc:
            raise HardwareError(
                f"{self.label}: SDO write of 0x{index:04X}:{subindex} = {value!r} failed: {exc}"
            ) from exc

    def send(self) -> None:
        for pdo in self.rpdos:
            pdo.transmit()


class CanOpenTransport:
    """The bus of one machine: nodes, cycle exchange and supervision.

    Args:
        config: the machine's configuration (its ``axes`` already in the robot's order).
        clock: the time heartbeats are aged on (seconds).
        bus: an open python-can bus to use instead of opening ``config.bus``.
    """

    def __init__(
        self,
        config: BusConfig,
        clock: Callable[[], float],
        bus: can.BusABC | None = None,
    ) -> None:
        self.config = config
        self.clock = clock
        self._bus = bus
        self.network: _Network | None = None
        self.drives: list[NodeImage] = []
        self.cells: NodeImage | None = None
        self.io: NodeImage | None = None
        self.events: list[BusEvent] = []
        self.bus_errors: list[str] = []
        self.last_heartbeat: dict[int, float] = {}
        self.syncs = 0
        self._cond = threading.Condition()
        self._pending: set[int] = set()
        self._expected: dict[int, NodeImage] = {}
        self._peer = None  # synchronous dispatch on the virtual bus (see synchronous())
        self.outputs_sent = False  # the drives' RPDOs went out since the last SYNC

    @property
    def images(self) -> list[NodeImage]:
        return [*self.drives, self.cells, self.io]

    # -- connection and configuration --------------------------------------------------------
    def connect(self) -> None:
        """Open the bus and add every node with its EDS; nothing is sent yet."""
        b = self.config.bus
        net = _Network()
        net.fd = b.fd
        if b.interface == "virtual":
            net.NOTIFIER_CYCLE = 0.01  # the notifier is stopped after configuration
        net.listeners.append(_ErrorFrames(self.bus_errors))
        try:
            if self._bus is not None:
                net.bus = self._bus
                net.connect()
            elif b.interface == "virtual":
                net.bus = can.Bus(interface="virtual", channel=b.channel)
                net.connect()
            else:
                kw = {"fd": True, "data_bitrate": b.data_bitrate} if b.fd else {}
                net.bus = can.Bus(interface=b.interface, channel=b.channel, bitrate=b.bitrate, **kw)
                net.connect()
        except (can.CanError, OSError, ValueError) as exc:
            raise HardwareError(
                f"cannot open the bus interface = {b.interface!r}, channel = {b.channel!r}: {exc}"
            ) from exc
        self.network = net
        timeout = b.sdo_timeout_ms * 1e-3
        for a in self.config.axes:
            node = canopen.RemoteNode(a.node_id, read_eds(DRIVE_EDS, a.node_id, DRIVE_OBJECTS))
            self.drives.append(NodeImage(node, f"drive {a.node_id} ({a.joint})"))
        c, i = self.config.cells, self.config.io
        self.cells = NodeImage(
            canopen.RemoteNode(c.node_id, read_eds(IO_EDS, c.node_id, IO_OBJECTS)),
            f"load-cell node {c.node_id}",
        )
        self.io = NodeImage(
            canopen.RemoteNode(i.node_id, read_eds(IO_EDS, i.node_id, IO_OBJECTS)),
            f"I/O node {i.node_id}",
        )
        for img in self.images:
            img.node.sdo.RESPONSE_TIMEOUT = timeout
            net.add_node(img.node)
            nid = img.node.id
            img.node.nmt.add_heartbeat_callback(lambda state, nid=nid: self._heartbeat(nid, state))
            img.node.emcy.add_callback(lambda e, nid=nid: self._emcy(nid, e))

    def configure_nodes(self) -> None:
        """NMT pre-operational, heartbeat producer times, PDO maps (by SDO)."""
        net = self.network
        net.nmt.state = "PRE-OPERATIONAL"  # broadcast
        hb = self.config.bus.heartbeat_ms
        for img in self.images:
            img.sdo_write(0x1017, 0, hb)
        status = [(0x6041, 0), (0x6064, 0), (0x6077, 0)]
        velocity = [(0x606C, 0)]
        # CAN FD carries all four inputs in one 12-byte PDO; classic CAN needs two frames
        tpdos = {1: status + velocity} if self.config.bus.fd else {1: status, 2: velocity}
        deadline_ms = max(1, math.ceil(RPDO_WATCHDOG_CYCLES * self.config.bus.period * 1e3))
        for img in self.drives:
            img.map_cyclic(tpdos, {1: ([(0x6040, 0), (0x6071, 0)], 1)})
            img.sdo_write(0x1400, 5, deadline_ms)  # RPDO1 event timer: deadline monitoring
        subs = self.config.cells.subindices
        groups = {
            2 + k // 4: [(0x6401, s) for s in subs[k : k + 4]] for k in range(0, len(subs), 4)
        }
        self.cells.map_cyclic(groups, {})
        self.io.map_cyclic({1: [(0x6000, 1)]}, {1: ([(0x6200, 1)], 255)})
        self._expected = {}
        for img in self.images:
            for pdo in img.tpdos:
                pdo.add_callback(self._tpdo)
                self._expected[pdo.cob_id] = img

    def start_nodes(self) -> None:
        """NMT operational (broadcast): the nodes start their PDOs; heartbeat ages start now."""
        now = self.clock()
        for img in self.images:
            self.last_heartbeat.setdefault(img.node.id, now)
        self.network.nmt.state = "OPERATIONAL"

    # -- cycle ---------------------------------------------------------------------------------
    def _tpdo(self, pdo) -> None:
        img = self._expected.get(pdo.cob_id)
        if img is not None:
            img.seen[pdo.cob_id] = self.syncs
        with self._cond:
            self._pending.discard(pdo.cob_id)
            if not self._pending:
                self._cond.notify_all()

    def _heartbeat(self, node_id: int, state: int) -> None:
        self.last_heartbeat[node_id] = self.clock()

    def _emcy(self, node_id: int, entry: EmcyError) -> None:
        self.events.append(
            BusEvent(
                "emcy",
                node_id,
                f"EMCY {entry} (error register 0x{entry.register:02X})",
                self.clock(),
            )
        )

    def synchronous(self, peer) -> None:
        """Virtual bus: from now on frames are dispatched in the caller's thread.

        The notifier thread is stopped; :meth:`exchange` lets ``peer`` (the simulated nodes,
        with a ``pump()`` that handles every frame waiting for them) answer the SYNC, then
        handles every frame waiting for the host. The order of frames is the bus's, and a
        cycle is deterministic and free of thread hand-offs.
        """
        net = self.network
        if net.notifier is not None:
            net.notifier.stop(1.0)
            net.notifier = None
        self._peer = peer
        net.after_send = self._after_send

    def _after_send(self, can_id: int) -> None:
        """Synchronous mode: an SDO request is answered at once (the peer, then the host)."""
        if can_id in _SDO_REQUESTS and self._peer is not None:
            self._peer.pump()
            self.pump()

    def pump(self) -> int:
        """Handle every frame waiting on the host's bus (synchronous mode); returns how many.

        Raises:
            SafetyTripError: ``bus_error``, the receive failed.
        """
        net, k = self.network, 0
        while True:
            try:
                msg = net.bus.recv(0.0)
            except (can.CanError, OSError) as exc:
                raise SafetyTripError("bus_error", f"receive failed: {exc!r}") from exc
            if msg is None:
                return k
            k += 1
            for listener in net.listeners:
                listener.on_message_received(msg)

    def exchange(self) -> None:
        """SYNC, then wait for every node's TPDOs of it; a silent node is a named trip."""
        with self._cond:
            self._pending = set(self._expected)
        self.outputs_sent = False
        self._send(self.network.sync.transmit)
        self.syncs += 1
        if self._peer is not None:
            self._peer.pump()
            self.pump()
            missing = sorted(self._pending)
        else:
            timeout = self.config.bus.pdo_timeout_ms * 1e-3
            with self._cond:
                self._cond.wait_for(lambda: not self._pending, timeout)
                missing = sorted(self._pending)
        receive = [e for e in self.bus_errors if e.startswith("receive failed")]
        if receive:
            raise SafetyTripError("bus_error", receive[0])
        if missing:
            silent = sorted({self._expected[c].label for c in missing})
            drives = [img for img in self.drives if img.label in silent]
            reason = (
                "drive_silent"
                if drives
                else "cell_node_silent"
                if self.cells.label in silent
                else "io_node_silent"
            )
            raise SafetyTripError(
                reason,
                f"no TPDO {[hex(c) for c in missing]} from {', '.join(silent)} within "
                f"{self.config.bus.pdo_timeout_ms:g} ms of SYNC {self.syncs}",
            )

    def send_outputs(self) -> None:
        for img in self.drives:
            self._send(img.send)
        self.outputs_sent = True

    def send_io(self) -> None:
        self._send(self.io.send)

    def _send(self, fn) -> None:
        try:
            fn()
        except (can.CanError, OSError, RuntimeError) as exc:
            raise SafetyTripError("bus_error", f"send failed: {exc!r}") from exc

    def check(self, emcy: bool = True) -> None:
        """Named trip on a bus error, an active EMCY (``emcy``), or a lost heartbeat.

        An EMCY stays active until the node sends the error-reset EMCY (code 0x0000), as
        after a fault reset; canopen's consumer keeps that list.
        """
        if self.bus_errors:
            raise SafetyTripError("bus_error", self.bus_errors[0])
        for img in self.images if emcy else ():
            if img.node.emcy.active:
                e = img.node.emcy.active[0]
                raise SafetyTripError(
                    self._emcy_reason(img, e.code),
                    f"{img.label}: EMCY {e} (error register 0x{e.register:02X})",
                )
        b = self.config.bus
        limit = b.heartbeat_misses * b.heartbeat_ms * 1e-3
        now = self.clock()
        for img in self.images:
            age = now - self.last_heartbeat.get(img.node.id, now)
            if age > limit + 1e-9:
                raise SafetyTripError(
                    "heartbeat_lost",
                    f"{img.label}: no heartbeat for {age * 1e3:.1f} ms (consumer time "
                    f"{limit * 1e3:g} ms = {b.heartbeat_misses} x {b.heartbeat_ms} ms)",
                )

    def _emcy_reason(self, img: NodeImage, code: int) -> str:
        if img in self.drives:
            return "rpdo_timeout" if code == RPDO_TIMEOUT_EMCY else "drive_fault"
        return "cell_node_fault" if img is self.cells else "io_node_fault"

    def close(self) -> None:
        """Stop the notifier thread and release the bus (never raises)."""
        net, self.network = self.network, None
        close_network(net)
