"""The shipped EDS files: the objects the host maps, with the CiA 402 / CiA 401 data types."""

import canopen
import pytest
from canopen.objectdictionary import datatypes as dt

from rppm_opt.runtime.machines.canopen.transport import DRIVE_EDS, IO_EDS

# CiA 402 (IEC 61800-7-201) object data types
DRIVE_OBJECTS = {
    0x6040: dt.UNSIGNED16,  # controlword
    0x6041: dt.UNSIGNED16,  # statusword
    0x6060: dt.INTEGER8,  # modes of operation
    0x6061: dt.INTEGER8,  # modes of operation display
    0x6064: dt.INTEGER32,  # position actual value
    0x606C: dt.INTEGER32,  # velocity actual value
    0x6071: dt.INTEGER16,  # target torque
    0x6077: dt.INTEGER16,  # torque actual value
}


@pytest.mark.parametrize(("index", "kind"), DRIVE_OBJECTS.items())
def test_drive_objects_have_the_profile_types_and_are_pdo_mappable(index, kind):
    """Every cyclic object of the drive EDS has its CiA 402 type and may be PDO-mapped."""
    od = canopen.import_od(str(DRIVE_EDS), 5)
    assert od[index].data_type == kind
    assert od[index].pdo_mappable


def test_drive_identity_and_torque_modes():
    """Device type 0x00020192 (profile 402, servo), PT and CST in 0x6502, COB-IDs per node."""
    od = canopen.import_od(str(DRIVE_EDS), 5)
    assert od[0x1000].default & 0xFFFF == 402
    assert od[0x6502].default & (1 << 3) and od[0x6502].default & (1 << 9)
    assert od[0x1400][1].default == 0x205 and od[0x1800][1].default == 0x185


def test_io_module_analog_inputs():
    """The CiA 401 module: eight 16-bit analog inputs 0x6401 (signed), digital in/out bytes."""
    od = canopen.import_od(str(IO_EDS), 40)
    assert od[0x1000].default & 0xFFFF == 401
    assert [od[0x6401][k].data_type for k in range(1, 9)] == [dt.INTEGER16] * 8
    assert od[0x6000][1].data_type == od[0x6200][1].data_type == dt.UNSIGNED8
