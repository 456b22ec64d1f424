"""A simulated CiA 402 drive's object dictionary as an SDO client sees it: the standard
abort codes, PDO mapping rules, CSP interpolation (service/drives/canopen/device.py)."""

from __future__ import annotations

import struct

import pytest

from service.drives.canopen.device import SimulatedDrive
from service.drives.canopen.sdo_server import answer
from service.drives.cia402 import objects as ob
from service.drives.cia402.objects import Scaling

HW = Scaling(counts_per_metre=1e6, sign=1, offset=0.0, rated_force=700.0)


def sdo(d: SimulatedDrive, ccs: int, index: int, sub: int, data: bytes = b"") -> bytes:
    if ccs == 1:  # expedited download with size
        cmd = 0x23 | ((4 - len(data)) << 2)
        return answer(d, bytes([cmd]) + struct.pack("<HB", index, sub) + data.ljust(4, b"\0"))
    return answer(d, bytes([0x40]) + struct.pack("<HB", index, sub) + bytes(4))


def abort_code(reply: bytes) -> int | None:
    return struct.unpack_from("<I", reply, 4)[0] if reply[0] == 0x80 else None


def test_uploads_and_downloads_round_trip() -> None:
    d = SimulatedDrive(3, HW, serial=77)
    assert sdo(d, 2, ob.IDENTITY, 4)[4:8] == struct.pack("<I", 77)
    assert sdo(d, 1, ob.PRODUCER_HEARTBEAT, 0, struct.pack("<H", 100))[0] == 0x60
    assert d.value(ob.PRODUCER_HEARTBEAT) == 100


@pytest.mark.parametrize(
    ("ccs", "index", "sub", "data", "code"),
    [
        (2, 0x2000, 0, b"", 0x06020000),  # no such object
        (2, ob.IDENTITY, 9, b"", 0x06090011),  # no such sub-index
        (1, ob.STATUSWORD, 0, b"\0\0", 0x06010002),  # read only
        (1, ob.PRODUCER_HEARTBEAT, 0, b"\0\0\0\0", 0x06070010),  # wrong length
        (1, ob.MODES, 0, b"\x03", 0x06090030),  # a mode it does not have (profile velocity)
        (1, ob.TPDO_MAP, 1, struct.pack("<I", 0x60640020), 0x08000022),  # the PDO is valid
    ],
)
def test_the_standard_abort_codes(ccs: int, index: int, sub: int, data: bytes, code: int) -> None:
    d = SimulatedDrive(3, HW)
    assert abort_code(sdo(d, ccs, index, sub, data)) == code


def test_mapping_an_object_that_is_not_mappable_is_refused() -> None:
    d = SimulatedDrive(3, HW)
    assert sdo(d, 1, ob.TPDO_COMM, 1, struct.pack("<I", 0x80000183))[0] == 0x60
    assert sdo(d, 1, ob.TPDO_MAP, 0, b"\0")[0] == 0x60
    assert abort_code(sdo(d, 1, ob.TPDO_MAP, 1, struct.pack("<I", 0x60650020))) == 0x06040041


def test_csp_interpolates_from_the_last_target_over_the_cycle() -> None:
    d = SimulatedDrive(1, HW)
    for index, sub, fmt, v in [
        (ob.INTERPOLATION_PERIOD, 1, "<B", 4),
        (ob.INTERPOLATION_PERIOD, 2, "<b", -3),
        (ob.TARGET_POSITION, 0, "<i", 1000),
        (ob.TORQUE_OFFSET, 0, "<h", 100),
    ]:
        assert sdo(d, 1, index, sub, struct.pack(fmt, v))[0] == 0x60
    q, slope, force = d.demand(0.0, 4)  # from 0 (where it stands) to 1 mm over 4 ms
    assert q == pytest.approx([0.0, 0.00025, 0.0005, 0.00075])
    assert slope == pytest.approx(0.25) and force == pytest.approx(70.0)
    d.values[(ob.TARGET_POSITION, 0)] = 3000
    q, slope, _force = d.demand(0.0, 4)  # from the last target, not from the slider
    assert q[0] == pytest.approx(0.001) and slope == pytest.approx(0.5)
