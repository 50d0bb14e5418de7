r"""The machine over CANopen: CiA 402 torque drives, an analog-input node, a digital I/O node.

:class:`CanOpenMachine` implements :class:`rppm_opt.runtime.machines.base.Machine`, so the
control loop runs on it unchanged. Its lifecycle on the bus:

- ``configure()``: the bus budget (:func:`~rppm_opt.runtime.machines.canopen.budget.check_budget`),
  open the bus, NMT pre-operational, the drives' parameters checked against the
  configuration (device type 402, torque mode supported and selected, 0x6060 = 10 confirmed
  by 0x6061, rated torque, encoder resolution, gear ratio), heartbeat producer times, PDO
  maps (RPDO1 = controlword 0x6040 + target torque 0x6071, synchronous; TPDO1 = statusword
  0x6041 + position actual 0x6064 + torque actual 0x6077 on every SYNC; analog inputs
  0x6401 four to a TPDO; digital inputs 0x6000:1 in, outputs 0x6200:1 out), NMT operational;
- ``activate()``: limit-reset pulse, safety inputs checked, amplifier-enable output on, then
  every drive walked through shutdown -> switch on -> enable operation (fault reset first if
  it is in FAULT), one transition per SYNC, each confirmed by its statusword; a drive not in
  OPERATION ENABLED after ``enable_cycles`` SYNCs is a named trip (``enable_refused``);
- ``read()``: SYNC, every node's TPDOs, supervision (EMCY, heartbeats, error frames,
  failed receives), the statuswords (a drive that leaves OPERATION ENABLED is an amplifier
  fault; in cyclic synchronous torque mode a drive whose statusword bit 12 says it did not
  follow the command lost that cycle's RPDO: counted, and :data:`RPDO_WATCHDOG_CYCLES` in a
  row is ``rpdo_timeout``, as the drive's own deadline monitoring would be). Every SYNC
  carries the drives' RPDOs: a read with no ``write()`` since the last SYNC (the first one
  after activation) sends the commands as they stand;
- ``write(volts)``: target torques in the RPDOs (applied by the drives at the next SYNC);
- ``deactivate()``: shutdown then disable voltage, each drive's answer checked; the
  amplifier-enable output off and read back from the I/O node (SDO 0x6200:1);
- ``stop()`` (cannot raise): quick stop (0x02) to every drive and the amplifier enable
  off, then disable voltage (0x00) until every drive's statusword (a TPDO of a later SYNC)
  shows it disabled and the enable output reads back off, resent for up to
  ``stop_timeout_s`` (a controller that went bus-off recovers in that time); whatever is
  not confirmed then is named in :attr:`stop_errors`, and the bus is closed.

What the stop confirmed is in the run summary (:meth:`CanOpenMachine.summary`):
``drives_at_end`` (each drive's state from its last statusword after the disable command,
or ``"unconfirmed"``), ``enable_output_at_end`` (``"off"`` read back, ``"on"``, or
``"unconfirmed"``) and ``rpdo_misses`` (cycles each drive did not follow its command). The
loop's ``amplifiers_enabled_at_end`` is False only once the enable output was read back
off (or was never switched on).

Volts to torque. The loop's controllers command voltages through the thesis's motor law
(:class:`rppm_opt.models.drives.MotorLaw`), written for a voltage amplifier. A torque-mode
drive closes the current loop itself, which cancels the back-EMF. So that the loop sees the
same machine, the host converts each voltage into the motor torque that voltage would drive
through the armature at the joint's measured rate:

.. math::

    \tau_m = K_T \frac{V - N K_\text{emf} \dot q}{R_A}, \qquad
    \text{target torque} = \operatorname{round}\left(1000 \frac{\tau_m}{\tau_\text{rated}}\right)
    \ \text{per mille},

with :math:`\dot q` the drive's velocity actual value 0x606C (increments/s), mapped with
the other inputs. (A finite difference of position actual over one period would do without
it, but one count per period is 0.023 rad/s, 0.075 N m at the joint through the back-EMF
term: on the thesis trajectory that jitter raised the peak wrist force by a third.)
``V`` is first clipped to the amplifier range (+-12 V), as on the direct machine. The rated
torque is the motor's torque at 12 V stall (115 mN m for the 3557 regular), so +-1000 per
mille span the voltage range at rest, and one per mille is 0.115 mN m at the motor,
0.0123 N m at the joint (134:1, 80 % efficiency).

Timing: the drives apply a target at the SYNC after the one whose sample it was computed
from, so the bus adds one period of latency between reading and actuation (the direct
simulated machine applies its voltage at once).
"""

from __future__ import annotations

import math
import time

import numpy as np

from rppm_opt.errors import HardwareError, MissingExtraError, SafetyTripError
from rppm_opt.models.drives import DCMotor
from rppm_opt.runtime.machines.base import Calibrations, Lifecycle, Machine, Reading, SafetyInputs
from rppm_opt.runtime.machines.canopen.budget import BusBudget, check_budget
from rppm_opt.runtime.machines.canopen.cia402 import FOLLOWS_COMMAND, MODE_CST, Cia402Drive
from rppm_opt.runtime.machines.canopen.config import BusConfig
from rppm_opt.runtime.machines.canopen.transport import RPDO_WATCHDOG_CYCLES, CanOpenTransport
from rppm_opt.runtime.machines.scaling import EncoderCalibration

try:
    from canopen.profiles.p402 import State402
except ImportError as exc:
    raise MissingExtraError.of(exc, "bus", "the CANopen machine") from exc

__all__ = ["RPDO_WATCHDOG_CYCLES", "CanOpenMachine"]

#: states in which a drive's power stage is off
_DISABLED = ("SWITCH ON DISABLED", "FAULT")


class CanOpenMachine(Machine):
    """The RPPM on a CANopen bus (real with ``interface = "socketcan"``, or virtual).

    Args:
        robot: the :class:`rppm_opt.RPPM` (its ``actuated`` joints pick the configured axes).
        config: the bus layout (:func:`~rppm_opt.runtime.machines.canopen.config.load_config`).
        calibrations: encoder (and load-cell) calibrations; default from the configuration
            (``home_offset_counts``, ``encoder_counts * gear_ratio``, ``sign``).
        motor: motor constants of the volts -> torque conversion (default: ``config.motor``).
        bench: the simulated nodes when the bus is virtual (:class:`~.virtual_nodes.VirtualBench`);
            the machine starts it at ``configure()`` and closes it at every stop.
        mode: CiA 402 mode of operation (10 cyclic synchronous torque, 4 profile torque).
        enable_cycles: SYNCs allowed for the drives to reach OPERATION ENABLED.
        stop_timeout_s: how long the stop path resends disable voltage and the enable
            output off until both are confirmed (in SYNC periods on the virtual bus).
    """

    def __init__(
        self,
        robot,
        config: BusConfig,
        *,
        calibrations: Calibrations | None = None,
        motor: DCMotor | None = None,
        bench=None,
        mode: int = MODE_CST,
        enable_cycles: int = 20,
        stop_timeout_s: float = 0.5,
    ) -> None:
        self.robot = robot
        self.config = config.for_robot(robot)
        axes = self.config.axes
        cprs = {a.counts_per_rev for a in axes}
        if len(cprs) != 1:
            raise HardwareError(
                f"axes have different counts per joint revolution {sorted(cprs)}; "
                "one encoder resolution per machine is supported"
            )
        if calibrations is None:
            enc = EncoderCalibration(
                np.array([a.home_offset_counts for a in axes]),
                cprs.pop(),
                np.array([float(a.sign) for a in axes]),
            )
            calibrations = Calibrations(encoders=enc)
        self.motor = motor or DCMotor.named(self.config.motor)
        self.bench = bench
        self.mode = mode
        self.enable_cycles = enable_cycles
        self.budget: BusBudget | None = None
        self.transport: CanOpenTransport | None = None
        self.drives: list[Cia402Drive] = []
        super().__init__(
            tuple(robot.actuated),
            calibrations,
            realtime=self.config.bus.interface != "virtual",
        )
        n = len(axes)
        self.period = self.config.bus.period
        self._gear = np.array([a.gear_ratio for a in axes])
        self._rated_nm = np.array([a.rated_torque_mnm * 1e-3 for a in axes])
        self._counts = np.zeros(n)
        self._last_volts = np.zeros(n)
        self._velocity = np.zeros(n)
        self._qdot = np.zeros(n)
        self._permille = np.zeros(n, dtype=int)
        self._io_out = 0
        self._enabled = False
        self.enable_cycles_used = 0
        self.stop_timeout_s = stop_timeout_s
        self._enable_sent = False  # the enable output was switched on and not read back off
        self.drives_at_end: dict[str, str] | None = None
        self.enable_output_at_end: str | None = None
        self.rpdo_misses: dict[str, int] = {}
        self._misses_in_row: list[int] = []
        self._follows_seen: list[bool] = []

    # -- lifecycle ---------------------------------------------------------------------------
    def configure(self) -> None:
        """Budget check, open the bus, check and map every node, NMT operational."""
        c = self.config
        self.budget = check_budget(len(c.axes), len(c.cells.subindices), c.bus)
        if self.bench is not None:
            self.bench.start()
        host_bus = self.bench.host_bus() if self.bench is not None else None
        self.transport = CanOpenTransport(c, self.time, bus=host_bus)
        self.transport.connect()
        self.transport.configure_nodes()
        self.drives = []
        for a, img in zip(c.axes, self.transport.drives, strict=True):
            drive = Cia402Drive(img, img.label, self.mode)
            problems = drive.check_parameters(a.rated_torque_mnm, a.encoder_counts, a.gear_ratio)
            if problems:
                raise HardwareError(f"{img.label}: " + "; ".join(problems))
            self.drives.append(drive)
        self.rpdo_misses = {d.name: 0 for d in self.drives}
        self._misses_in_row = [0] * len(self.drives)
        self._follows_seen = [False] * len(self.drives)
        self.transport.start_nodes()
        if self.bench is not None:
            self.bench.synchronous()
            self.transport.synchronous(self.bench)
        self.state = Lifecycle.INACTIVE

    def _set_io(self, **bits: bool) -> None:
        io = self.config.io
        for name, on in bits.items():
            bit = 1 << getattr(io, f"{name}_bit")
            self._io_out = (self._io_out | bit) if on else (self._io_out & ~bit)
        self.transport.io.set_output(0x6200, self._io_out)
        self.transport.send_io()

    def activate(self) -> None:
        """Reset pulse, safety inputs, amplifier enable, each drive to OPERATION ENABLED."""
        if self.state is not Lifecycle.INACTIVE:
            raise HardwareError(f"activate() needs a configured machine, state is {self.state}")
        tr = self.transport
        self._set_io(reset=True)
        self._set_io(reset=False)
        for d in self.drives:
            d.command(State402.CW_DISABLE_VOLTAGE, 0)
        tr.send_outputs()
        tr.exchange()
        fault = self._safety().first_fault()
        if fault is not None:
            raise SafetyTripError(fault, f"cannot enable the amplifiers: {fault} asserted")
        self._enable_sent = True  # from here the stop path must confirm the output off
        self._set_io(enable=True)
        for cycle in range(self.enable_cycles):
            done = [d.step_toward("OPERATION ENABLED") for d in self.drives]
            if all(done):
                self.enable_cycles_used = cycle
                break
            tr.send_outputs()
            tr.exchange()
            tr.check(emcy=False)  # a drive in FAULT is reset first; its EMCY clears then
        else:
            stuck = [
                f"{d.name} in {d.state} (statusword 0x{d.statusword:04X})"
                for d in self.drives
                if not d.enabled
            ]
            raise SafetyTripError(
                "enable_refused",
                f"{'; '.join(stuck)} after {self.enable_cycles} SYNCs of shutdown / switch on / "
                "enable operation",
            )
        tr.check()  # an EMCY still active now is a fault the reset did not clear
        self._enabled = True
        self._latch()
        self.state = Lifecycle.ACTIVE

    def deactivate(self) -> None:
        """Torque 0, shutdown then disable voltage on every drive (each answer checked), the
        enable output off and read back, bus closed.

        Raises:
            SafetyTripError: ``disable_refused``, a drive did not answer disabled or the
                enable output did not read back off (the loop then takes :meth:`stop`);
                ``bus_error`` and the other trips of the cycle.
        """
        tr = self.transport
        for cw in (State402.CW_SHUTDOWN, State402.CW_DISABLE_VOLTAGE):
            for d in self.drives:
                d.command(cw, 0)
            since = tr.syncs
            tr.send_outputs()
            tr.exchange()
        self._enabled = False
        self._set_io(enable=False)
        bad = self._unconfirmed_drives(since)
        failures: dict[str, list] = {}
        output = self._read_enable_output(failures)
        if output != "off":
            why = "".join(f" ({first})" for first, _ in failures.values())
            bad.append(f"{tr.io.label}: amplifier enable output reads back {output}{why}")
        if bad:
            raise SafetyTripError("disable_refused", "; ".join(bad))
        self._enable_sent = False
        self._close()
        self.state = Lifecycle.INACTIVE

    def stop(self) -> None:
        """Quick stop and enable off, then disable voltage until confirmed. Never raises.

        The steps are resent for up to ``stop_timeout_s`` until every drive's statusword
        (from a SYNC after the command) shows it disabled and the I/O node reads its enable
        output back off (or, that read back off, until every drive that still answers is
        disabled: one that does not is unpowered and stays unconfirmed). :attr:`stop_errors`
        lists each step that failed on the way (its first failure, and how often), then
        what is still not confirmed.
        """
        self._enabled = False
        tr = self.transport
        if tr is None or tr.network is None:  # never opened, or an earlier stop closed it
            self._close()
            self.state = Lifecycle.STOPPED
            return
        failures: dict[str, list] = {}
        self._stop_step("quick stop", State402.CW_QUICK_STOP, failures, enable_off=True)
        attempts = max(1, math.ceil(self.stop_timeout_s / self.period))
        deadline = time.perf_counter() + self.stop_timeout_s
        bad: list[str] = []
        for attempt in range(attempts):
            resend = attempt > 0 and self.enable_output_at_end != "off"
            since = self._stop_step(
                "disable voltage", State402.CW_DISABLE_VOLTAGE, failures, enable_off=resend
            )
            try:
                bad = self._unconfirmed_drives(since)
                output = self._read_enable_output(failures) if self._enable_sent else "off"
            except Exception as exc:  # a node never mapped (configure failed half-way)
                bad, output = [f"statusword check: {exc!r}"], "unconfirmed"
            answering = [b for b in bad if "no statusword" not in b]
            if output != "off":
                bad.append(f"{tr.io.label}: amplifier enable output {output}, not read back off")
            if not bad or not self._enable_sent or (output == "off" and not answering):
                break  # confirmed; never enabled; or the rest silent and unpowered
            if self.realtime:
                if time.perf_counter() >= deadline:
                    break
                time.sleep(self.period)
        if self.enable_output_at_end == "off":
            self._enable_sent = False
        self.stop_errors = [
            f"{label}: {first}" + (f" ({n} times)" if n > 1 else "")
            for label, (first, n) in failures.items()
        ]
        self.stop_errors += [f"not confirmed after {attempt + 1} attempt(s): {b}" for b in bad]
        self._close()
        self.state = Lifecycle.STOPPED

    def _stop_step(self, label: str, cw: int, failures: dict, *, enable_off: bool) -> int:
        """``cw`` to every drive (torque 0), the enable output off if asked, one SYNC.

        Returns the SYNC count before it (the drives' answers come with later SYNCs)."""
        tr = self.transport
        for d in self.drives:
            d.command(cw, 0)
        try:
            tr.send_outputs()
        except Exception as exc:
            self._note(failures, label, exc)
        if enable_off:
            try:
                self._set_io(enable=False)
            except Exception as exc:
                self._note(failures, "amplifier enable off", exc)
        since = tr.syncs
        try:
            tr.exchange()
        except Exception as exc:
            self._note(failures, f"{label} confirmation", exc)
        return since

    @staticmethod
    def _note(failures: dict, label: str, exc: Exception) -> None:
        """Count a failure of step ``label``; its first message is kept."""
        failures.setdefault(label, [str(exc), 0])[1] += 1

    def _unconfirmed_drives(self, since: int) -> list[str]:
        """The drives not confirmed disabled by a statusword after SYNC ``since``; sets
        :attr:`drives_at_end`."""
        bad, end = [], {}
        # self.drives may stop short of the images when configure() failed on a drive
        for d, img in zip(self.drives, self.transport.drives, strict=False):
            if not img.fresh_since(since):
                end[d.name] = "unconfirmed"
                bad.append(f"{d.name}: no statusword after the disable command")
                continue
            end[d.name] = state = d.state
            if state not in _DISABLED:
                bad.append(f"{d.name} still {state} after disable voltage")
        self.drives_at_end = end
        return bad

    def _read_enable_output(self, failures: dict | None = None) -> str:
        """The I/O node's outputs read back by SDO: ``"off"`` / ``"on"`` for the enable
        bit, ``"unconfirmed"`` if the read fails (counted in ``failures``, else raised)."""
        bit = 1 << self.config.io.enable_bit
        try:
            out = self.transport.io.sdo_read(0x6200, 1)
        except Exception as exc:
            self.enable_output_at_end = "unconfirmed"
            if failures is None:
                raise
            self._note(failures, "enable output read-back", exc)
            return "unconfirmed"
        self.enable_output_at_end = "on" if out & bit else "off"
        return self.enable_output_at_end

    def _close(self) -> None:
        if self.transport is not None:
            self.transport.close()
        if self.bench is not None:
            self.bench.close()

    @property
    def amplifiers_enabled(self) -> bool:
        """True from the enable output switched on until it is read back off (so True
        after a stop that could not confirm it)."""
        return self._enabled or self._enable_sent

    # -- cyclic ------------------------------------------------------------------------------
    def _safety(self) -> SafetyInputs:
        io, di = self.config.io, self.transport.io.input(0x6000)
        drive_fault = self.state is Lifecycle.ACTIVE and not all(d.enabled for d in self.drives)
        return SafetyInputs(
            estop=bool(di >> io.estop_bit & 1),
            amplifier_fault=drive_fault,
            limit_latched=bool(di >> io.limit_bit & 1),
        )

    def _latch(self) -> None:
        for k, d in enumerate(self.drives):
            self._counts[k] = d.position
            self._velocity[k] = d.velocity
        enc = self.calibrations.encoders
        np.multiply(self._velocity, enc.sign * enc.resolution, out=self._qdot)

    def read(self) -> Reading:
        """SYNC, the TPDOs, supervision; calibrated joints and wrist forces."""
        tr = self.transport
        if self.state is Lifecycle.ACTIVE and not tr.outputs_sent:
            tr.send_outputs()  # every SYNC carries a command (the drives watch for it)
        tr.exchange()
        tr.check()
        if self.state is Lifecycle.ACTIVE and self.mode == MODE_CST:
            self._watch_commands()
        self._latch()
        cal = self.calibrations
        raw = np.array([tr.cells.input((0x6401, s)) for s in self.config.cells.subindices])
        volts = cal.load_cells.to_volts(raw)
        return Reading(
            t=self.time(),
            q=cal.encoders.to_angle(self._counts),
            cell_volts=volts,
            cell_forces=cal.load_cells.to_newtons(volts).reshape(-1, 2),
            home=np.zeros(len(self.joints), dtype=bool),
            safety=self._safety(),
            truth=self.truth(),
        )

    def _watch_commands(self) -> None:
        """Count the enabled drives that did not follow this cycle's command (statusword
        bit 12 clear, once the drive has shown it set); too many in a row is a trip."""
        for k, d in enumerate(self.drives):
            sw = d.statusword
            if sw & 0x6F != 0x27:  # not OPERATION ENABLED: the amplifier-fault check names it
                self._misses_in_row[k] = 0
            elif sw & FOLLOWS_COMMAND:
                self._follows_seen[k] = True
                self._misses_in_row[k] = 0
            elif self._follows_seen[k]:
                self.rpdo_misses[d.name] += 1
                self._misses_in_row[k] += 1
                if self._misses_in_row[k] >= RPDO_WATCHDOG_CYCLES:
                    raise SafetyTripError(
                        "rpdo_timeout",
                        f"{d.name}: no command followed for {self._misses_in_row[k]} SYNCs "
                        f"(statusword 0x{sw:04X}, bit 12 clear) to SYNC {self.transport.syncs}",
                    )

    def motor_torque(self, volts: np.ndarray) -> np.ndarray:
        """Motor-shaft torque (N m) that ``volts`` would drive at the measured joint rates."""
        m = self.motor
        return m.k_t * (volts - self._gear * m.k_emf * self._qdot) / m.resistance

    def write(self, volts: np.ndarray) -> np.ndarray:
        """Clip the voltages, convert them to target torques (per mille), send the RPDOs."""
        if self.state is not Lifecycle.ACTIVE:
            raise HardwareError(f"write() on a machine that is {self.state.value}")
        sent = self.calibrations.voltage.clip(volts, out=self._last_volts)
        tau = self.motor_torque(sent)
        np.rint(np.clip(1000.0 * tau / self._rated_nm, -32768, 32767), out=tau)
        self._permille[:] = tau
        for d, p in zip(self.drives, self._permille.tolist(), strict=True):
            d.command(State402.CW_OPERATION_ENABLED, p)
        self.transport.send_outputs()
        return sent

    # -- time --------------------------------------------------------------------------------
    def time(self) -> float:
        """Wall clock on a real bus; bus time (SYNCs x period) on the virtual bus."""
        if self.realtime:
            return time.perf_counter()
        tr = self.transport
        return 0.0 if tr is None else tr.syncs * self.period

    def advance(self, period: float) -> None:
        """Virtual bus: the bench's plant runs one period; a real bus: nothing."""
        if self.bench is not None:
            self.bench.step(period)

    def truth(self) -> dict | None:
        if self.bench is None:
            return None
        return self.bench.sim.truth()

    def summary(self) -> dict:
        """The bus budget (:meth:`BusBudget.describe`; None before ``configure()``), what
        the end of the run confirmed (``drives_at_end``, ``enable_output_at_end``; None if
        it never got that far) and the commands each drive did not follow
        (``rpdo_misses``)."""
        return {
            "bus": self.budget.describe() if self.budget is not None else None,
            "drives_at_end": self.drives_at_end,
            "enable_output_at_end": self.enable_output_at_end,
            "rpdo_misses": dict(self.rpdo_misses),
        }
