"""The CiA 402 layer against the object dictionary, on a process image without a bus."""

import pytest

from rppm_opt.runtime.machines.canopen.cia402 import Cia402Drive, drive_state


class Image:
    """A process image holding the objects in a dict (what an EtherCAT PDO image would be)."""

    def __init__(self, statusword=0x0250, sdo=None):
        self.inputs = {0x6041: statusword}
        self.outputs = {}
        self.sdo = {
            (0x1000, 0): 0x00020192,
            (0x6502, 0): 0x0208,
            (0x608F, 1): 2048,
            (0x608F, 2): 1,
            (0x6091, 1): 134,
            (0x6091, 2): 1,
            (0x6061, 0): 10,
        }
        self.sdo.update(sdo or {})

    def set_output(self, index, value):
        self.outputs[index] = value

    def input(self, index):
        return self.inputs[index]

    def sdo_read(self, index, subindex=0):
        return self.sdo[(index, subindex)]

    def sdo_write(self, index, subindex, value):
        self.sdo[(index, subindex)] = value


@pytest.mark.parametrize(
    ("statusword", "state"),
    [
        (0x0250, "SWITCH ON DISABLED"),
        (0x0231, "READY TO SWITCH ON"),
        (0x0233, "SWITCHED ON"),
        (0x0237, "OPERATION ENABLED"),
        (0x0217, "QUICK STOP ACTIVE"),
        (0x0218, "FAULT"),
        (0x021F, "FAULT REACTION ACTIVE"),
        (0x0200, "NOT READY TO SWITCH ON"),
    ],
)
def test_statusword_patterns_of_the_profile(statusword, state):
    """Statuswords (bits 0-3, 5, 6 per CiA 402, with remote and voltage bits set) decode."""
    assert drive_state(statusword) == state


@pytest.mark.parametrize(
    ("statusword", "controlword"),
    [
        (0x0250, 0x06),  # switch on disabled --shutdown--> ready to switch on
        (0x0231, 0x07),  # ready --switch on--> switched on
        (0x0233, 0x0F),  # switched on --enable operation--> operation enabled
        (0x0217, 0x0F),  # quick stop active --enable operation--> operation enabled
        (0x0218, 0x80),  # fault --fault reset edge-->
    ],
)
def test_next_controlword_toward_operation_enabled(statusword, controlword):
    """The controlword of each transition toward OPERATION ENABLED is the profile's command."""
    drive = Cia402Drive(Image(statusword), "drive 1")
    assert drive.next_controlword("OPERATION ENABLED") == controlword


def test_fault_reset_is_an_edge():
    """Out of FAULT the drive gets 0x80 then 0x00 alternately (a rising edge each time)."""
    drive = Cia402Drive(Image(0x0218), "drive 1")
    words = []
    for _ in range(4):
        drive.step_toward("OPERATION ENABLED")
        words.append(drive.image.outputs[0x6040])
    assert words == [0x80, 0x00, 0x80, 0x00]


def test_stop_commands_from_operation_enabled():
    """From OPERATION ENABLED: disable voltage 0x00 (to SOD), shutdown 0x06, quick stop 0x02."""
    drive = Cia402Drive(Image(0x0237), "drive 1")
    assert drive.next_controlword("SWITCH ON DISABLED") == 0x00
    assert drive.next_controlword("READY TO SWITCH ON") == 0x06
    assert drive.next_controlword("QUICK STOP ACTIVE") == 0x02


def test_parameter_checks_name_each_mismatch():
    """Mode 10 is selected and confirmed; a wrong gear ratio and a missing mode are named."""
    img = Image()
    assert Cia402Drive(img, "d").check_parameters(115, 2048, 134.0) == []
    assert img.sdo[(0x6060, 0)] == 10 and img.sdo[(0x6076, 0)] == 115
    problems = Cia402Drive(Image(sdo={(0x6091, 1): 100}), "d").check_parameters(115, 2048, 134.0)
    assert problems == ["gear ratio 0x6091 is 100, not 134"]
    no_cst = Cia402Drive(Image(sdo={(0x6502, 0): 0x0001}), "d").check_parameters(115, 2048, 134.0)
    assert "CYCLIC SYNCHRONOUS TORQUE" in no_cst[0]
