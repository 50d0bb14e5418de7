"""The CiA 402 drive profile against the object dictionary, independent of the transport.

A :class:`Cia402Drive` sees its drive through a :class:`ProcessImage`: the cyclic objects
(written: controlword 0x6040, target torque 0x6071; read: statusword 0x6041, position
actual 0x6064, torque actual 0x6077, velocity actual 0x606C) and acyclic parameter access
(SDO on CANopen, the CoE mailbox on EtherCAT). Nothing here knows about CAN frames, so an
EtherCAT transport can sit under it.

The state machine (CiA 402 / IEC 61800-7-201, with the codes of canopen's ``State402``):
the statusword's bits 0-3, 5, 6 name the state; the controlword commands the transitions::

    SWITCH ON DISABLED --shutdown 0x06--> READY TO SWITCH ON --switch on 0x07-->
    SWITCHED ON --enable operation 0x0F--> OPERATION ENABLED

with fault reset (bit 7 rising edge, 0x80) out of FAULT, quick stop 0x02 and disable
voltage 0x00 back to SWITCH ON DISABLED. :meth:`Cia402Drive.next_controlword` gives the
controlword that moves one step toward a target state; the machine sends it every cycle
until the statusword confirms the target (or gives up and names the state it is stuck in).

Torque: target and actual torque (INTEGER16) are per mille of the motor rated torque 0x6076
(UNSIGNED32, mN m at the motor shaft).
"""

from __future__ import annotations

from typing import Protocol

from rppm_opt.errors import MissingExtraError

try:
    from canopen.profiles.p402 import OperationMode, State402
except ImportError as exc:
    raise MissingExtraError.of(exc, "bus", "the CANopen machine") from exc

__all__ = [
    "CONTROLWORD",
    "FOLLOWS_COMMAND",
    "MODE_CST",
    "MODE_PT",
    "STATUSWORD",
    "Cia402Drive",
    "ProcessImage",
    "drive_state",
]

CONTROLWORD = 0x6040
STATUSWORD = 0x6041
MODES_OF_OPERATION = 0x6060
MODES_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
VELOCITY_ACTUAL = 0x606C
TARGET_TORQUE = 0x6071
MAX_TORQUE = 0x6072
RATED_TORQUE = 0x6076
TORQUE_ACTUAL = 0x6077
ENCODER_RESOLUTION = 0x608F
GEAR_RATIO = 0x6091
SUPPORTED_MODES = 0x6502
DEVICE_TYPE = 0x1000

MODE_CST = OperationMode.CYCLIC_SYNCHRONOUS_TORQUE  # 10
MODE_PT = OperationMode.PROFILED_TORQUE  # 4
_SUPPORTED_BIT = {MODE_CST: 1 << 9, MODE_PT: 1 << 3}

FAULT_RESET = 0x0080
VOLTAGE_ENABLED = 1 << 4
#: statusword bit 12 in the cyclic synchronous modes: the drive follows the command value
#: (clear: the target was ignored, as in a cycle whose command did not arrive)
FOLLOWS_COMMAND = 1 << 12


def drive_state(statusword: int) -> str:
    """The CiA 402 state named by a statusword (``'UNKNOWN'`` if no pattern matches)."""
    for state, (mask, bits) in State402.SW_MASK.items():
        if statusword & mask == bits:
            return state
    return "UNKNOWN"


class ProcessImage(Protocol):
    """What the CiA 402 layer needs from a transport for one drive."""

    def set_output(self, index: int, value: int) -> None:
        """Set a cyclic output object (sent with the next cycle's process data)."""

    def input(self, index: int) -> int:
        """A cyclic input object as of the last cycle."""

    def sdo_read(self, index: int, subindex: int = 0) -> int:
        """Read a parameter (acyclic)."""

    def sdo_write(self, index: int, subindex: int, value: int) -> None:
        """Write a parameter (acyclic)."""


class Cia402Drive:
    """One CiA 402 drive in a torque mode.

    Args:
        image: its process image.
        name: label used in messages (``"drive 1 (e1)"``).
        mode: :data:`MODE_CST` (cyclic synchronous torque, 10) or :data:`MODE_PT` (4).
    """

    def __init__(self, image: ProcessImage, name: str, mode: int = MODE_CST) -> None:
        self.image = image
        self.name = name
        self.mode = mode
        self.last_controlword = 0

    # -- parameters (acyclic) --------------------------------------------------------------
    def check_parameters(
        self, rated_torque_mnm: int, encoder_counts: int, gear_ratio: float
    ) -> list[str]:
        """Select the torque mode and compare the drive's parameters with the configuration.

        Returns the mismatches as sentences (empty if the drive agrees).
        """
        from fractions import Fraction

        img, problems = self.image, []
        device = img.sdo_read(DEVICE_TYPE)
        if device & 0xFFFF != 402:
            problems.append(f"device type 0x{device:08X} is not a CiA 402 drive")
            return problems
        supported = img.sdo_read(SUPPORTED_MODES)
        if not supported & _SUPPORTED_BIT[self.mode]:
            problems.append(
                f"supported drive modes 0x{supported:08X} lack {OperationMode.CODE2NAME[self.mode]}"
            )
            return problems
        img.sdo_write(MODES_OF_OPERATION, 0, self.mode)
        shown = img.sdo_read(MODES_DISPLAY)
        if shown != self.mode:
            problems.append(f"modes of operation display is {shown}, not {self.mode}")
        img.sdo_write(RATED_TORQUE, 0, rated_torque_mnm)
        rated = img.sdo_read(RATED_TORQUE)
        if rated != rated_torque_mnm:
            problems.append(f"motor rated torque 0x6076 reads {rated} mN m, not {rated_torque_mnm}")
        inc = img.sdo_read(ENCODER_RESOLUTION, 1) / max(img.sdo_read(ENCODER_RESOLUTION, 2), 1)
        if inc != encoder_counts:
            problems.append(
                f"encoder resolution 0x608F is {inc:g} increments/rev, not {encoder_counts}"
            )
        ratio = Fraction(img.sdo_read(GEAR_RATIO, 1), max(img.sdo_read(GEAR_RATIO, 2), 1))
        if abs(float(ratio) - gear_ratio) > 1e-9 * gear_ratio:
            problems.append(f"gear ratio 0x6091 is {float(ratio):g}, not {gear_ratio:g}")
        return problems

    # -- cyclic ------------------------------------------------------------------------------
    @property
    def statusword(self) -> int:
        return self.image.input(STATUSWORD)

    @property
    def state(self) -> str:
        return drive_state(self.statusword)

    @property
    def enabled(self) -> bool:
        return self.state == "OPERATION ENABLED"

    @property
    def follows_command(self) -> bool:
        """Statusword bit 12: in the cyclic synchronous modes, the drive applied this
        cycle's command value (clear: it ignored the target, or never received it)."""
        return bool(self.statusword & FOLLOWS_COMMAND)

    @property
    def faulted(self) -> bool:
        return self.state in ("FAULT", "FAULT REACTION ACTIVE")

    def next_controlword(self, target: str) -> int:
        """The controlword that takes the drive one transition toward ``target``.

        Out of FAULT this is the fault-reset edge (0x00, then 0x80); otherwise the direct
        transition of the CiA 402 table where there is one, else the next step of the path
        through SWITCH ON DISABLED.
        """
        state = self.state
        if state == target:
            return self.last_controlword
        if state in ("FAULT", "FAULT REACTION ACTIVE"):
            return 0x0000 if self.last_controlword & FAULT_RESET else FAULT_RESET
        step = target if (state, target) in State402.TRANSITIONTABLE else None
        if step is None:
            step = State402.next_state_indirect(state)
        if step is None or (state, step) not in State402.TRANSITIONTABLE:
            return State402.CW_DISABLE_VOLTAGE
        return State402.TRANSITIONTABLE[(state, step)]

    def command(self, controlword: int, torque_permille: int = 0) -> None:
        """Set the controlword and target torque for the next cycle."""
        self.last_controlword = controlword
        self.image.set_output(CONTROLWORD, controlword)
        self.image.set_output(TARGET_TORQUE, torque_permille)

    def step_toward(self, target: str) -> bool:
        """Send the next controlword toward ``target`` (torque 0); True if already there."""
        if self.state == target:
            self.command(State402.CW_OPERATION_ENABLED if target == "OPERATION ENABLED" else 0, 0)
            return True
        self.command(self.next_controlword(target), 0)
        return False

    @property
    def position(self) -> int:
        return self.image.input(POSITION_ACTUAL)

    @property
    def velocity(self) -> int:
        return self.image.input(VELOCITY_ACTUAL)

    @property
    def torque_actual(self) -> int:
        return self.image.input(TORQUE_ACTUAL)
