"""The shipped EDS files: the objects the host maps, with the CiA 402 / CiA 401 data types;
a truncated or foreign file is refused by name."""

import canopen
import pytest
from canopen.objectdictionary import datatypes as dt

from rppm_opt.errors import BusConfigError, RPPMError
from rppm_opt.runtime.machines.canopen.config import DRIVE_OBJECTS, IO_OBJECTS, read_eds
from rppm_opt.runtime.machines.canopen.transport import DRIVE_EDS, IO_EDS

# CiA 402 (IEC 61800-7-201) object data types
PROFILE_TYPES = {
    0x6040: dt.UNSIGNED16,  # controlword
    0x6041: dt.UNSIGNED16,  # statusword
    0x6060: dt.INTEGER8,  # modes of operation
    0x6061: dt.INTEGER8,  # modes of operation display
    0x6064: dt.INTEGER32,  # position actual value
    0x606C: dt.INTEGER32,  # velocity actual value
    0x6071: dt.INTEGER16,  # target torque
    0x6077: dt.INTEGER16,  # torque actual value
}


@pytest.mark.parametrize(("index", "kind"), PROFILE_TYPES.items())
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


@pytest.mark.parametrize(("path", "objects"), [(DRIVE_EDS, DRIVE_OBJECTS), (IO_EDS, IO_OBJECTS)])
def test_the_shipped_files_hold_every_entry_the_host_uses(path, objects):
    """read_eds accepts the shipped files and returns their object dictionary."""
    od = read_eds(path, 7, objects)
    assert od[0x1000].default == canopen.import_od(str(path), 7)[0x1000].default
    for index, subs in objects.items():
        assert all(s in od[index].subindices for s in subs)


@pytest.mark.filterwarnings("ignore:The 'warn' method is deprecated:DeprecationWarning")
@pytest.mark.parametrize(("path", "objects"), [(DRIVE_EDS, DRIVE_OBJECTS), (IO_EDS, IO_OBJECTS)])
def test_a_truncated_file_is_refused_by_name_at_every_length(path, objects, tmp_path):
    """Cut at every 211th byte and at each of its last 160, the file is refused with
    BusConfigError naming it, or (cut after its last object's last line) reads to the whole
    file's entries. A truncated file raised ParsingError, ValueError or NoOptionError, or
    parsed to a dictionary without the PDO or profile objects or their defaults."""
    data = path.read_bytes()
    full = canopen.import_od(str(path), 7)
    cut = tmp_path / path.name
    accepted = 0
    for n in [*range(0, len(data) - 160, 211), *range(len(data) - 160, len(data))]:
        cut.write_bytes(data[:n])
        try:
            od = read_eds(cut, 7, objects)
        except BusConfigError as exc:
            assert isinstance(exc, RPPMError)
            assert repr(str(cut)) in str(exc)
            continue
        accepted += 1
        for index in objects:  # what it accepted is the whole file's content
            for a, b in zip(_entries(od[index]), _entries(full[index]), strict=True):
                assert _attributes(a) == _attributes(b)
    assert 0 < accepted < 160


def test_a_missing_or_foreign_file_is_named(tmp_path):
    """No file, and the I/O module's file in place of the drive's: named, the objects listed."""
    with pytest.raises(BusConfigError, match=r"cannot read the EDS file .*nowhere\.eds"):
        read_eds(tmp_path / "nowhere.eds", 1, DRIVE_OBJECTS)
    with pytest.raises(BusConfigError, match=r"lacks the object\(s\) 0x6040"):
        read_eds(IO_EDS, 1, DRIVE_OBJECTS)


def _attributes(entry):
    return entry.data_type, entry.default, entry.pdo_mappable, entry.access_type


def _entries(obj):
    return [obj] if not hasattr(obj, "subindices") else [obj[s] for s in sorted(obj.subindices)]
