"""The test bench: simulated CANopen nodes on python-can's virtual bus, on the MuJoCo plant.

:class:`VirtualBench` puts one :class:`canopen.LocalNode` per CiA 402 drive, one analog-input
node and one digital I/O node on a virtual bus, each with the object dictionary of the EDS
files the project ships (``eds/cia402_drive.eds``, ``eds/cia401_io.eds``). They answer as
real nodes would:

- NMT boot-up, pre-operational / operational; SDO access to every object (the host maps the
  PDOs and sets the heartbeat producer time by SDO; a node re-reads its PDO maps when it is
  started);
- on every SYNC: the RPDOs received since the previous SYNC are applied (synchronous
  transmission type), the inputs are sampled and the TPDOs sent;
- the CiA 402 state machine of each drive, driven by its controlword; in torque mode the
  drive's current loop makes the target torque (per mille of 0x6076); E-stop or a dropped
  amplifier-enable output removes the power stage (the drive falls to SWITCH ON DISABLED);
- heartbeats at the producer time, counted in bus time (SYNCs x period);
- EMCY on a drive fault (and 0x7305 on a corrupt encoder reading);
- each drive's RPDO deadline monitoring (CiA 301, the RPDO1 event timer 0x1400:5 the host
  writes): a SYNC with no command received since the previous one is a miss, counted in
  each drive's ``rpdo_misses``; misses for an event timer's worth of SYNC periods in a row
  are a fault (EMCY 0x8250, RPDO timeout). In cyclic synchronous torque mode the statusword
  bit 12 ("drive follows the command value") is clear in a cycle whose command was missed;
- the I/O node's outputs 0x6200:1 read back by SDO as the node drives them.

The physics is :class:`rppm_opt.runtime.machines.sim.machine.SimulatedMachine` (same plant,
same sensor error model, same seed), whose motors are driven by current instead of voltage:
an ideal current loop is the DC motor without back-EMF and inductance fed ``V = R I``, so the
plant's motor constants give ``tau_out = eta N K_T I`` exactly. The host's conversion of the
loop's volts to torque (:mod:`rppm_opt.runtime.machines.canopen.machine`) puts the back-EMF
back.

Faults for tests (:class:`BusFaults`, times in plant time, s): a drive fault with an EMCY,
an EMCY from the load-cell or I/O node, a node whose heartbeat stops, a node that goes
silent (no PDOs, no heartbeat), a drive that refuses to enable, an error frame on the bus,
lost RPDOs, and on the host's own controller (:meth:`VirtualBench.host_bus`) bus-off on
send and failed receives.
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass, replace

import numpy as np

from rppm_opt.errors import MissingExtraError

try:
    import can
    import canopen
    from can.interfaces.virtual import VirtualBus
    from canopen.nmt import NMT_STATES
except ImportError as exc:
    raise MissingExtraError.of(exc, "bus", "the virtual CANopen bench") from exc

from rppm_opt.runtime.machines.canopen.cia402 import FAULT_RESET, FOLLOWS_COMMAND, MODE_CST, MODE_PT
from rppm_opt.runtime.machines.canopen.config import (
    DRIVE_OBJECTS,
    IO_OBJECTS,
    BusConfig,
    read_eds,
)
from rppm_opt.runtime.machines.canopen.transport import (
    DRIVE_EDS,
    IO_EDS,
    RPDO_TIMEOUT_EMCY,
    _Network,
    close_network,
    decode_mapped,
    encode_mapped,
)
from rppm_opt.runtime.machines.sim.machine import SimulatedMachine

__all__ = ["BusFaults", "VirtualBench"]

_NMT_CODE = {name: code for code, name in NMT_STATES.items()}


# statusword patterns (CiA 402), with bit 9 remote set
_SW = {
    "SWITCH ON DISABLED": 0x0040,
    "READY TO SWITCH ON": 0x0021,
    "SWITCHED ON": 0x0023,
    "OPERATION ENABLED": 0x0027,
    "QUICK STOP ACTIVE": 0x0007,
    "FAULT": 0x0008,
}


@dataclass(frozen=True)
class BusFaults:
    """Bus-side faults injected at set plant times (s); None = never.

    Attributes:
        drive_fault_at: drive ``drive_fault_node`` faults and sends EMCY ``emcy_code``.
        drive_fault_node: its node id.
        emcy_code: CiA 301/402 error code (0x2310: continuous over-current).
        heartbeat_stop_at: node ``heartbeat_node`` stops its heartbeat (PDOs go on).
        heartbeat_node: its node id.
        silent_at: node ``silent_node`` stops answering (no PDO, no heartbeat).
        silent_node: its node id.
        refuse_enable_node: a drive that never leaves SWITCHED ON for OPERATION ENABLED.
        boot_fault_node: a drive that boots in FAULT with a stored (cleared) error: it
            sends its EMCY at start-up and recovers on a fault reset.
        error_frame_at: an error frame appears on the bus.
        node_emcy_at: node ``node_emcy_node`` (the load-cell or I/O node) sends EMCY
            ``node_emcy_code`` (0x5000: device hardware) and keeps it active.
        node_emcy_node: its node id.
        node_emcy_code: the EMCY error code.
        rpdo_lost_at: the RPDOs (commands) to drive ``rpdo_lost_node`` are lost on the way.
        rpdo_lost_node: its node id.
        rpdo_lost_frames: how many are lost (None: every one from then on).
        no_watchdog_node: a drive without RPDO deadline monitoring (it ignores 0x1400:5).
        bus_off_at: the host's CAN controller goes bus-off: its sends fail.
        bus_off_sends: how many sends fail before it recovers (None: never; the bus is dead).
        receive_error_at: the host's receive fails (``can.CanOperationError``).
        receive_errors: how many receives fail (None: every one from then on).
    """

    drive_fault_at: float | None = None
    drive_fault_node: int = 1
    emcy_code: int = 0x2310
    heartbeat_stop_at: float | None = None
    heartbeat_node: int = 1
    silent_at: float | None = None
    silent_node: int = 40
    refuse_enable_node: int | None = None
    boot_fault_node: int | None = None
    error_frame_at: float | None = None
    node_emcy_at: float | None = None
    node_emcy_node: int = 40
    node_emcy_code: int = 0x5000
    rpdo_lost_at: float | None = None
    rpdo_lost_node: int = 1
    rpdo_lost_frames: int | None = None
    no_watchdog_node: int | None = None
    bus_off_at: float | None = None
    bus_off_sends: int | None = None
    receive_error_at: float | None = None
    receive_errors: int | None = 1


class _Budget:
    """How many more times a fault may happen (None: without end)."""

    def __init__(self, n: int | None) -> None:
        self.left = n
        self.used = 0

    def take(self) -> bool:
        if self.left is not None and self.used >= self.left:
            return False
        self.used += 1
        return True


class _HostBus(VirtualBus):
    """The host's controller on the virtual bus, with the bench's host-side faults."""

    def __init__(self, bench: VirtualBench, channel: str) -> None:
        super().__init__(channel=channel)
        self.bench = bench
        f = bench.faults
        self._off = _Budget(f.bus_off_sends)
        self._rx = _Budget(f.receive_errors)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if _due(self.bench.faults.bus_off_at, self.bench.time) and self._off.take():
            raise can.CanOperationError(f"bus-off: frame 0x{msg.arbitration_id:03X} not sent")
        super().send(msg, timeout)

    def _recv_internal(self, timeout):
        if _due(self.bench.faults.receive_error_at, self.bench.time) and self._rx.take():
            raise can.CanOperationError("receive failed: the controller reports an error")
        return super()._recv_internal(timeout)


def _due(at: float | None, t: float) -> bool:
    return at is not None and t >= at - 1e-9


class _Node:
    """What every simulated node shares: its LocalNode, PDO maps, heartbeat in bus time."""

    def __init__(self, bench: VirtualBench, node_id: int, eds, objects) -> None:
        self.bench = bench
        self.node = bench.network.create_node(node_id, read_eds(eds, node_id, objects))
        self.producer_ms = 0
        self.last_beat = -np.inf
        # heartbeats come from the SYNC handler in bus time, not from a wall-clock thread
        self.node.nmt.start_heartbeat = self._set_heartbeat
        self.node.nmt.stop_heartbeat = lambda: self._set_heartbeat(0)
        self.tpdos: list = []
        self.rpdos: list = []

    def _set_heartbeat(self, ms: int) -> None:
        self.producer_ms = int(ms)

    @property
    def operational(self) -> bool:
        return self.node.nmt.state == "OPERATIONAL"

    def boot(self) -> None:
        self.node.nmt.state = "INITIALISING"  # boot-up message
        self.node.nmt.state = "PRE-OPERATIONAL"
        if self.bench.faults.boot_fault_node == self.node.id and isinstance(self, _Drive):
            self.fault(0x5530)  # device hardware: data storage (a stored error at power-up)

    def reload_pdos(self) -> None:
        """Re-read the PDO maps the host wrote by SDO (at NMT start)."""
        self.node.tpdo.read(from_od=False)
        self.node.rpdo.read(from_od=False)
        self.tpdos = [p for p in self.node.tpdo.map.values() if p.enabled]
        self.rpdos = [p for p in self.node.rpdo.map.values() if p.enabled]

    def beat(self, now: float) -> None:
        if self.producer_ms and now - self.last_beat >= self.producer_ms * 1e-3 - 1e-9:
            self.last_beat = now
            code = _NMT_CODE.get(self.node.nmt.state, 0)
            self.bench.network.send_message(0x700 + self.node.id, [code])

    def send_tpdos(self, values: dict) -> None:
        """Set every mapped object from ``values[(index, sub)]`` and transmit."""
        for pdo in self.tpdos:
            for var in pdo:
                encode_mapped(var, values[(var.index, var.subindex)])
            pdo.transmit()

    def rpdo_value(self, index: int, sub: int = 0, default: int = 0) -> int:
        for pdo in self.rpdos:
            for var in pdo:
                if var.index == index and var.subindex == sub:
                    return decode_mapped(var)
        return default


class _Drive(_Node):
    """A CiA 402 servo drive on actuated joint ``k`` of the plant."""

    def __init__(self, bench, node_id: int, k: int) -> None:
        super().__init__(bench, node_id, DRIVE_EDS, DRIVE_OBJECTS)
        self.k = k
        self.state = "SWITCH ON DISABLED"
        self.last_cw = 0
        self.current = 0.0
        self.fault_code = 0
        self._params: tuple | None = None
        self.node.add_write_callback(self._on_write)
        self.rpdo_misses = 0  # SYNCs with no command received since the previous one
        self.misses_in_row = 0
        self.fresh = False  # a command arrived since the last SYNC
        self.armed = False  # deadline monitoring starts with the first command received

    def reload_pdos(self) -> None:
        super().reload_pdos()
        for pdo in self.rpdos:
            pdo.add_callback(self._on_rpdo)

    def _on_rpdo(self, pdo) -> None:
        self.fresh = self.armed = True

    def watch(self, period: float) -> None:
        """At a SYNC: count a missed command; an event timer's worth in a row faults."""
        fresh, self.fresh = self.fresh, False
        if not self.armed:
            return
        if fresh:
            self.misses_in_row = 0
            return
        self.rpdo_misses += 1
        self.misses_in_row += 1
        deadline_ms = (
            self.od(0x1400, 5) if self.bench.faults.no_watchdog_node != self.node.id else 0
        )
        if deadline_ms and self.misses_in_row * period * 1e3 >= deadline_ms - 1e-9:
            self.fault(RPDO_TIMEOUT_EMCY)

    def _on_write(self, index, subindex, od, data) -> None:
        if index == 0x6060:  # the mode is taken at once and shown in 0x6061
            self.node.data_store.setdefault(0x6061, {})[0] = bytes(data)
        self._params = None

    def params(self) -> tuple[int, int, float]:
        """(mode of operation, max torque per mille, rated torque N m), re-read after writes."""
        if self._params is None:
            self._params = (self.od(0x6060), self.od(0x6072), self.od(0x6076) * 1e-3)
        return self._params

    def od(self, index: int, sub: int = 0) -> int:
        obj = self.node.object_dictionary[index]
        var = obj if sub == 0 and not hasattr(obj, "subindices") else obj[sub]
        return var.decode_raw(self.node.get_data(index, sub))

    def fault(self, code: int, register: int = 0x03) -> None:
        if self.state != "FAULT":
            self.state = "FAULT"
            self.fault_code = code
            self.node.emcy.send(code, register)

    def apply(self, powered: bool) -> None:
        """The controlword received since the last SYNC moves the state machine."""
        cw = self.rpdo_value(0x6040)
        edge = cw & FAULT_RESET and not self.last_cw & FAULT_RESET
        self.last_cw = cw
        s = self.state
        if s == "FAULT":
            if edge and not _due(self.bench.faults.drive_fault_at, self.bench.now):
                self.state = "SWITCH ON DISABLED"
                self.node.emcy.reset()
        elif not cw & 0x02:  # disable voltage
            self.state = "SWITCH ON DISABLED"
        elif not cw & 0x04:  # quick stop (option code 2: stop, then switch-on disabled)
            self.state = "QUICK STOP ACTIVE" if s == "OPERATION ENABLED" else "SWITCH ON DISABLED"
        elif cw & 0x0F == 0x06:  # shutdown
            if s in ("SWITCH ON DISABLED", "SWITCHED ON", "OPERATION ENABLED"):
                self.state = "READY TO SWITCH ON"
        elif cw & 0x0F == 0x07:  # switch on
            if s in ("READY TO SWITCH ON", "OPERATION ENABLED"):
                self.state = "SWITCHED ON"
        elif cw & 0x0F == 0x0F:  # enable operation
            refuse = self.bench.faults.refuse_enable_node == self.node.id
            if s in ("SWITCHED ON", "QUICK STOP ACTIVE") and not refuse:
                self.state = "OPERATION ENABLED"
        if s == "QUICK STOP ACTIVE" and self.state == s:
            self.state = "SWITCH ON DISABLED"  # the stop is complete one cycle later
        if not powered and self.state in ("OPERATION ENABLED", "SWITCHED ON", "QUICK STOP ACTIVE"):
            self.state = "SWITCH ON DISABLED"  # power stage off (E-stop / enable dropped)
        mode, limit, rated = self.params()
        running = self.state == "OPERATION ENABLED" and mode in (MODE_CST, MODE_PT)
        if running:
            permille = min(max(self.rpdo_value(0x6071), -limit), limit)
            self.current = permille * 1e-3 * rated / self.bench.motor.k_t
        else:
            self.current = 0.0

    def inputs(self, counts: float, rate: float, powered: bool) -> dict:
        if not np.isfinite(counts):
            self.fault(0x7305)  # incremental sensor 1 fault
            counts = 0
        sw = _SW[self.state] | 0x0200 | (0x0010 if powered else 0)
        cst = self.params()[0] == MODE_CST
        if self.state == "OPERATION ENABLED" and cst and not self.misses_in_row:
            sw |= FOLLOWS_COMMAND  # this cycle's command arrived and is applied
        rated = self.params()[2]
        torque = round(1000 * self.current * self.bench.motor.k_t / rated)
        cpr = self.bench.sim.calibrations.encoders.counts_per_rev
        velocity = round(rate * cpr / (2.0 * np.pi))  # increments per second
        return {
            (0x6041, 0): sw,
            (0x6064, 0): int(counts),
            (0x6077, 0): torque,
            (0x606C, 0): velocity,
        }


class VirtualBench:
    """Simulated drives, load-cell node and I/O node on a virtual bus over ``sim``'s plant.

    Args:
        sim: the simulated machine whose plant, sensors and faults the nodes expose; its
            motors must be current-driven (see :meth:`current_driven`).
        config: the bus layout (axes in the robot's actuated order).
        faults: bus-side faults to inject.
    """

    def __init__(self, sim: SimulatedMachine, config: BusConfig, faults: BusFaults | None = None):
        self.sim = sim
        self.config = config
        self.faults = faults or BusFaults()
        self.motor = sim.plant.params.motor
        self.network: canopen.Network | None = None
        self.drives: list[_Drive] = []
        self.nodes: list[_Node] = []
        self.syncs = 0
        self.bus_time = 0.0
        self._error_sent = False
        self.crash: Exception | None = None
        self.now = 0.0  # plant time at the SYNC being handled
        self.pump_s: list[float] = []
        self.io_outputs = 0  # what the I/O node drives on its outputs 0x6200:1
        self._lost = _Budget(self.faults.rpdo_lost_frames)
        self.rpdos_lost = 0
        self._node_emcy_sent = False

    def host_bus(self) -> can.BusABC:
        """The host's connection to this bench's virtual bus, with the host-side faults
        (``bus_off_at``, ``receive_error_at``) of :class:`BusFaults`."""
        return _HostBus(self, self.config.bus.channel)

    @staticmethod
    def current_driven(plant_params):
        """``plant_params`` with its motors fed by an ideal current loop (no back-EMF, no L)."""
        return replace(plant_params, motor=replace(plant_params.motor, k_emf=0.0, inductance=0.0))

    @staticmethod
    def bus_sensors(sensor_params):
        """``sensor_params`` without the lab boards' read-write latch latency.

        The lab's motor boards latch the encoders and apply the voltages together, one cycle
        late (:class:`rppm_opt.runtime.machines.sim.machine.SensorParams`); a CiA 402 drive in
        cyclic synchronous torque mode has its own delay instead: a target sent after SYNC k is
        applied at SYNC k + 1, which the bus itself gives. Keeping both would delay every
        command by two periods.
        """
        from rppm_opt.runtime.machines.sim.machine import SensorParams

        return replace(sensor_params or SensorParams(), latency_cycles=0)

    @property
    def time(self) -> float:
        """Plant time, s (the fault schedule's clock)."""
        return self.sim.plant.time

    def start(self) -> None:
        """Connect to the virtual bus and boot every node (boot-up, pre-operational)."""
        net = _Network()
        net.fd = self.config.bus.fd
        net.NOTIFIER_CYCLE = 0.01  # stopped after configuration, see synchronous()
        net.bus = can.Bus(interface="virtual", channel=self.config.bus.channel)
        net.connect()
        self.network = net
        self.drives = [_Drive(self, a.node_id, k) for k, a in enumerate(self.config.axes)]
        self.cells = _Node(self, self.config.cells.node_id, IO_EDS, IO_OBJECTS)
        self.io = _Node(self, self.config.io.node_id, IO_EDS, IO_OBJECTS)
        self.nodes = [*self.drives, self.cells, self.io]
        self.io.node.add_read_callback(self._read_io)
        net.subscribe(0x000, self._on_nmt)
        net.subscribe(0x080, self._on_sync)
        for n in self.nodes:
            n.boot()

    def _on_nmt(self, can_id, data, timestamp) -> None:
        _, target = struct.unpack_from("BB", data)
        for n in self.nodes:
            if target in (0, n.node.id) and n.operational:
                n.reload_pdos()
                if n is self.io:
                    for pdo in n.rpdos:
                        pdo.add_callback(self._on_io_outputs)

    def _read_io(self, index, subindex, od):
        if (index, subindex) == (0x6200, 1):
            return self.io_outputs
        return None

    def _on_io_outputs(self, pdo) -> None:
        out = self.io_outputs = self.io.rpdo_value(0x6200, 1)
        c = self.config.io
        if out >> c.reset_bit & 1:
            self.sim.safety_io.reset_pulse()
        self.sim.safety_io.enable_amplifiers(bool(out >> c.enable_bit & 1))

    def _silent(self, node: _Node) -> bool:
        return _due(self.faults.silent_at, self.now) and node.node.id == self.faults.silent_node

    def _on_sync(self, can_id, data, timestamp) -> None:
        try:
            self._sync()
        except Exception as exc:  # a node that crashes goes silent; the host names it
            self.crash = exc

    def _sync(self) -> None:
        f = self.faults
        t = self.now = self.time
        self.syncs += 1
        self.bus_time = self.syncs * self.config.bus.period
        for n in self.nodes:
            hb_off = _due(f.heartbeat_stop_at, t) and n.node.id == f.heartbeat_node
            if not hb_off and not self._silent(n):
                n.beat(self.bus_time)
        if _due(f.node_emcy_at, t) and not self._node_emcy_sent:
            node = next((n for n in self.nodes if n.node.id == f.node_emcy_node), None)
            if node is not None and not isinstance(node, _Drive):
                self._node_emcy_sent = True
                node.node.emcy.send(f.node_emcy_code, 0x01)
        if _due(f.error_frame_at, t) and not self._error_sent:
            self._error_sent = True
            self.network.bus.send(
                can.Message(is_error_frame=True, arbitration_id=0x20000004, is_extended_id=True)
            )
        safety = self.sim.safety_io.inputs()
        powered = self.sim.safety_io.amplifiers_enabled() and safety.first_fault() is None
        counts = np.concatenate([b.latch().copy() for b in self.sim.boards])
        rates = self.sim.plant.actuated_rates
        for d in self.drives:
            if not d.operational:
                continue
            d.watch(self.config.bus.period)
            d.apply(powered)
            if _due(f.drive_fault_at, t) and d.node.id == f.drive_fault_node:
                d.fault(f.emcy_code)
            if d.state == "FAULT":
                d.current = 0.0
            if not self._silent(d):
                k = self._slot(d.k)
                d.send_tpdos(d.inputs(counts[k], rates[k], powered))
        self._set_currents()
        if self.cells.operational and not self._silent(self.cells):
            samples = self.sim.adc.sample()
            subs = self.config.cells.subindices
            self.cells.send_tpdos({(0x6401, s): int(v) for s, v in zip(subs, samples, strict=True)})
        if self.io.operational and not self._silent(self.io):
            c = self.config.io
            di = (safety.estop << c.estop_bit) | (safety.limit_latched << c.limit_bit)
            self.io.send_tpdos({(0x6000, 1): di})

    def _slot(self, k: int) -> int:
        return k  # boards of the simulated machine are sequential in actuated order

    def _set_currents(self) -> None:
        """Each drive's current into the plant (V = R I on the current-driven motors)."""
        for b, board in enumerate(self.sim.boards):
            volts = np.zeros(board.axes)
            for d in self.drives:
                bb, a = divmod(d.k, board.axes)
                if bb == b:
                    volts[a] = d.current * self.motor.resistance
            board.command(volts)

    def synchronous(self) -> None:
        """Stop the notifier thread (after configuration); frames are then handled by pump()."""
        net = self.network
        if net.notifier is not None:
            net.notifier.stop(1.0)
            net.notifier = None

    def pump(self) -> None:
        """Handle every frame waiting for the nodes, in bus order (RPDOs, then the SYNC).

        The time it takes is appended to :attr:`pump_s` (the nodes' share of a cycle on the
        virtual bus, where they run in the host's thread).
        """
        t0 = time.perf_counter()
        net = self.network
        while (msg := net.bus.recv(0.0)) is not None:
            if self._dropped(msg):
                continue
            for listener in net.listeners:
                listener.on_message_received(msg)
        self.pump_s.append(time.perf_counter() - t0)

    def _dropped(self, msg: can.Message) -> bool:
        """A lost RPDO of :attr:`BusFaults.rpdo_lost_node` (it never reaches the drive)."""
        f = self.faults
        lost = (
            msg.arbitration_id == 0x200 + f.rpdo_lost_node
            and _due(f.rpdo_lost_at, self.time)
            and self._lost.take()
        )
        self.rpdos_lost += lost
        return lost

    def step(self, period: float) -> None:
        """Let one period pass on the plant at the torques applied at the last SYNC."""
        self.sim.advance(period)

    def close(self) -> None:
        """Stop the bench's notifier thread and leave the bus (never raises)."""
        net, self.network = self.network, None
        close_network(net)
