"""The server side of expedited SDO transfers (CiA 301 §7.2.4.3), all a simulated drive
needs: every object the master reads or writes here fits four bytes. A segmented or
block request is answered with an abort, as a drive without them would."""

from __future__ import annotations

import struct
from typing import Protocol

#: SDO abort codes (CiA 301 table 22) the simulated drives answer with.
ABORT_COMMAND = 0x05040001  # client/server command specifier not valid
ABORT_READ_ONLY = 0x06010002
ABORT_NO_OBJECT = 0x06020000
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_TOO_LONG = 0x06040042
ABORT_LENGTH = 0x06070010
ABORT_NO_SUBINDEX = 0x06090011
ABORT_VALUE_RANGE = 0x06090030
ABORT_GENERAL = 0x08000000
ABORT_STATE = 0x08000022  # not in the present device state


class SdoAbortError(Exception):
    """An SDO request the object dictionary refuses; ``code`` is the abort code."""

    def __init__(self, code: int) -> None:
        super().__init__(f"SDO abort 0x{code:08X}")
        self.code = code


class ObjectStore(Protocol):
    def read(self, index: int, sub: int) -> bytes: ...

    def write(self, index: int, sub: int, data: bytes) -> None: ...


def answer(store: ObjectStore, request: bytes) -> bytes:
    """The 8-byte response to an 8-byte SDO request."""
    if len(request) != 8:
        return _abort(0, 0, ABORT_GENERAL)
    ccs = request[0] >> 5
    index, sub = struct.unpack_from("<HB", request, 1)
    try:
        if ccs == 2:  # initiate upload
            data = store.read(index, sub)
            if len(data) > 4:
                raise SdoAbortError(ABORT_COMMAND)  # would need a segmented upload
            n = 4 - len(data)
            return bytes([0x43 | (n << 2)]) + request[1:4] + data + bytes(n)
        if ccs == 1:  # initiate download
            if not (request[0] & 0x02):  # not expedited
                raise SdoAbortError(ABORT_COMMAND)
            n = 4 - ((request[0] >> 2) & 0x3) if request[0] & 0x01 else 4
            store.write(index, sub, bytes(request[4 : 4 + n]))
            return bytes([0x60]) + request[1:4] + bytes(4)
        raise SdoAbortError(ABORT_COMMAND)
    except SdoAbortError as exc:
        return _abort(index, sub, exc.code)


def _abort(index: int, sub: int, code: int) -> bytes:
    return struct.pack("<BHBI", 0x80, index, sub, code)
