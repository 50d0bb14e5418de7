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
- ``read()``: SYNC, every node's TPDOs, supervision (EMCY, heartbeats, error frames), the
  statuswords (a drive that leaves OPERATION ENABLED is an amplifier fault);
- ``write(volts)``: target torques in the RPDOs (applied by the drives at the next SYNC);
- ``stop()`` (cannot raise): quick stop (0x02) to every drive, amplifier enable off, disable
  voltage (0x00), each confirmed on the bus where it still answers; the bus is closed.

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

import time

import numpy as np

from rppm_opt.errors import HardwareError, MissingExtraError, SafetyTripError
from rppm_opt.models.drives import DCMotor
from rppm_opt.runtime.machines.base import Calibrations, Lifecycle, Machine, Reading, SafetyInputs
from rppm_opt.runtime.machines.canopen.budget import BusBudget, check_budget
from rppm_opt.runtime.machines.canopen.cia402 import MODE_CST, Cia402Drive
from rppm_opt.runtime.machines.canopen.config import BusConfig
from rppm_opt.runtime.machines.canopen.transport import CanOpenTransport
from rppm_opt.runtime.machines.scaling import EncoderCalibration

try:
    from canopen.profiles.p402 import State402
except ImportError as exc:
    raise MissingExtraError.of(exc, "bus", "the CANopen machine") from exc

__all__ = ["CanOpenMachine"]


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

    # -- lifecycle ---------------------------------------------------------------------------
    def configure(self) -> None:
        """Budget check, open the bus, check and map every node, NMT operational."""
        c = self.config
        self.budget = check_budget(len(c.axes), len(c.cells.subindices), c.bus)
        if self.bench is not None:
            self.bench.start()
        self.transport = CanOpenTransport(c, self.time)
        self.transport.connect()
        self.transport.configure_nodes()
        self.drives = []
        for a, img in zip(c.axes, self.transport.drives, strict=True):
            drive = Cia402Drive(img, img.label, self.mode)
            problems = drive.check_parameters(a.rated_torque_mnm, a.encoder_counts, a.gear_ratio)
            if problems:
                raise HardwareError(f"{img.label}: " + "; ".join(problems))
            self.drives.append(drive)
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
        """Torque 0, shutdown then disable voltage on every drive, enable off, bus closed."""
        tr = self.transport
        for cw in (State402.CW_SHUTDOWN, State402.CW_DISABLE_VOLTAGE):
            for d in self.drives:
                d.command(cw, 0)
            tr.send_outputs()
            tr.exchange()
        self._set_io(enable=False)
        self._enabled = False
        bad = [f"{d.name} in {d.state}" for d in self.drives if d.state != "SWITCH ON DISABLED"]
        self._close()
        if bad:
            raise HardwareError(f"drives did not disable: {', '.join(bad)}")
        self.state = Lifecycle.INACTIVE

    def stop(self) -> None:
        """Quick stop, enable off, disable voltage, confirmed where possible. Never raises."""
        self.stop_errors = []
        self._enabled = False
        tr = self.transport
        if tr is None or tr.network is None:
            self._close()
            self.state = Lifecycle.STOPPED
            return
        steps = (
            ("quick stop", State402.CW_QUICK_STOP),
            ("disable voltage", State402.CW_DISABLE_VOLTAGE),
        )
        for label, cw in steps:
            for d in self.drives:
                d.command(cw, 0)
            try:
                tr.send_outputs()
            except Exception as exc:
                self.stop_errors.append(f"{label}: {exc!r}")
            if label == "quick stop":
                try:
                    self._set_io(enable=False)
                except Exception as exc:
                    self.stop_errors.append(f"amplifier enable off: {exc!r}")
            try:
                tr.exchange()
            except Exception as exc:
                self.stop_errors.append(f"{label} confirmation: {exc}")
        try:
            for d in self.drives:
                if d.state not in ("SWITCH ON DISABLED", "FAULT"):
                    self.stop_errors.append(f"{d.name} still {d.state} after disable voltage")
        except Exception as exc:
            self.stop_errors.append(f"statusword check: {exc!r}")
        self._close()
        self.state = Lifecycle.STOPPED

    def _close(self) -> None:
        if self.transport is not None:
            self.transport.close()
        if self.bench is not None:
            self.bench.close()

    @property
    def amplifiers_enabled(self) -> bool:
        return self._enabled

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
        tr.exchange()
        tr.check()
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
        """The bus budget (:meth:`BusBudget.describe`; None before ``configure()``)."""
        return {"bus": self.budget.describe() if self.budget is not None else None}
