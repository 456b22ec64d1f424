"""One simulated CiA 402 servo drive: its object dictionary (from ``prrs_drive.eds``),
NMT, expedited SDO, the PDOs the master maps, the power state machine, cyclic
synchronous position with its own 1 ms interpolation, the following-error window,
heartbeat producer and consumer, EMCY.

It follows the profile, not the master: what the master wrote is all it knows. The
rack (:mod:`.rack`) moves its frames and its slider; the drive says what it sends and
what position it demands. Faults can be injected (:meth:`SimulatedDrive.inject_fault`).
"""

from __future__ import annotations

import struct
from importlib import resources
from typing import Any

import canopen
from canopen.objectdictionary import ODArray, ODRecord, ODVariable

from service.drives.canopen.sdo_server import (
    ABORT_LENGTH,
    ABORT_NO_OBJECT,
    ABORT_NO_SUBINDEX,
    ABORT_NOT_MAPPABLE,
    ABORT_PDO_TOO_LONG,
    ABORT_READ_ONLY,
    ABORT_STATE,
    ABORT_VALUE_RANGE,
    SdoAbortError,
)
from service.drives.cia402 import objects as ob
from service.drives.cia402.objects import Scaling
from service.drives.cia402.statemachine import (
    SW_FOLLOWING_ERROR,
    SW_FOLLOWS_TARGET,
    SW_INTERNAL_LIMIT,
    SW_REMOTE,
    DriveStateMachine,
    State,
    statusword,
)

EDS_FILE = "prrs_drive.eds"

# NMT states as a heartbeat reports them
BOOTUP, STOPPED, OPERATIONAL, PRE_OPERATIONAL = 0x00, 0x04, 0x05, 0x7F
#: Modes of operation the simulated drive accepts in 0x6060 (it runs only CSP).
ACCEPTED_MODES = (0, 1, 6, 8, 9, 10)

Frame = tuple[int, bytes]


def load_eds(node_id: int) -> canopen.ObjectDictionary:
    """The simulated drive's object dictionary for ``node_id``."""
    path = resources.files("service.drives.canopen") / EDS_FILE
    with resources.as_file(path) as p:
        return canopen.import_od(str(p), node_id)


class SimulatedDrive:
    """See the module docstring. ``hardware`` is the drive's own encoder and motor (what
    a real installation's counts per metre, sign and offset describe)."""

    def __init__(
        self,
        node_id: int,
        hardware: Scaling,
        *,
        serial: int = 0,
        overrides: dict[tuple[int, int], int] | None = None,
    ) -> None:
        self.node_id = node_id
        self.hardware = hardware
        self.od = load_eds(node_id)
        # What this unit differs in from its EDS: its serial number, and whatever a test
        # makes different (another product code, no CSP in 0x6502).
        self._overrides = {(ob.IDENTITY, 4): serial, **(overrides or {})}
        self.dead = False  # an injected dead node: silent on the bus
        self.lose_tpdos = 0  # TPDOs still to be lost (injected)
        self.lose_heartbeats = 0  # heartbeats still to leave out (injected; -1: all)
        self.persistent_fault: int | None = None  # a fault every reset finds again (its code)
        self._sensed = (hardware.offset, 0.0)
        self.reset()

    # ---- NMT ---------------------------------------------------------------------------

    def reset(self) -> list[Frame]:
        """NMT reset node: the object dictionary back to its defaults, the power state
        machine to switch on disabled, pre-operational; says so with a boot-up frame."""
        self.values: dict[tuple[int, int], int] = {}
        for obj in self.od.values():
            for var in self._variables(obj):
                self.values[(var.index, var.subindex)] = int(var.default or 0)
        self.values.update(self._overrides)
        # What the PDO objects say, until a write: -1 the RPDOs' COB-IDs, a mapping's index
        # its entries, minus that its dictionary entries.
        self._pdo_cache: dict[int, Any] = {}
        self.sense(*self._sensed)  # the encoder does not reset with the communication
        self.sm = DriveStateMachine()
        self.nmt = PRE_OPERATIONAL
        self._rpdo_data: dict[int, bytes] = {}  # RPDO number → data since the last SYNC
        self._sync_count = 0
        self._demand: float | None = None  # [m], the position demand at the last SYNC
        self._target: float | None = None
        self._follow_since: float | None = None  # when the following error left its window
        self._next_heartbeat = 0.0
        self._master_heard: float | None = None
        self.emcy_pending: list[Frame] = []
        if self.persistent_fault is not None:  # the power-up self-test finds it again
            self.inject_fault(self.persistent_fault)
        return [(0x700 + self.node_id, bytes([BOOTUP]))]

    def nmt_command(self, cs: int) -> list[Frame]:
        if cs in (0x81, 0x82):  # reset node, reset communication
            return self.reset()
        if cs == 0x01:
            self.nmt = OPERATIONAL
        elif cs == 0x02:
            self.nmt = STOPPED
        elif cs == 0x80:
            self.nmt = PRE_OPERATIONAL
        if self.nmt != OPERATIONAL:
            self._rpdo_data.clear()
        return []

    # ---- the object dictionary (SDO) ---------------------------------------------------

    @staticmethod
    def _variables(obj: object) -> list[ODVariable]:
        if isinstance(obj, ODVariable):
            return [obj]
        if isinstance(obj, ODRecord | ODArray):
            return [obj[s] for s in obj.subindices]
        return []

    def _var(self, index: int, sub: int) -> ODVariable:
        if index not in self.od:
            raise SdoAbortError(ABORT_NO_OBJECT)
        obj = self.od[index]
        if isinstance(obj, ODVariable):
            return obj
        if sub not in obj:
            raise SdoAbortError(ABORT_NO_SUBINDEX)
        var = obj[sub]
        assert isinstance(var, ODVariable)
        return var

    def value(self, index: int, sub: int = 0) -> int:
        return self.values[(index, sub)]

    def read(self, index: int, sub: int) -> bytes:
        var = self._var(index, sub)
        if (index, sub) == (ob.STATUSWORD, 0):
            return var.encode_raw(self.status())
        return var.encode_raw(self.values[(var.index, var.subindex)])

    def write(self, index: int, sub: int, data: bytes) -> None:
        var = self._var(index, sub)
        if not var.writable:
            raise SdoAbortError(ABORT_READ_ONLY)
        if len(data) * 8 != len(var):
            raise SdoAbortError(ABORT_LENGTH)
        v = int(var.decode_raw(data))
        self._check_write(index, sub, v)
        self.values[(var.index, var.subindex)] = v
        self._pdo_cache.clear()  # cheap: writes come at bring-up (PDOs only change then)
        if index == ob.MODES:
            self.values[(ob.MODES_DISPLAY, 0)] = v
        elif index == ob.CONTROLWORD:
            self._controlword(v)

    def _check_write(self, index: int, sub: int, v: int) -> None:
        pdo_map = index in (ob.RPDO_MAP, ob.RPDO_MAP + 1, ob.TPDO_MAP, ob.TPDO_MAP + 1)
        pdo_comm = index in (ob.RPDO_COMM, ob.RPDO_COMM + 1, ob.TPDO_COMM, ob.TPDO_COMM + 1)
        if (pdo_map or pdo_comm) and self.nmt == OPERATIONAL:
            raise SdoAbortError(ABORT_STATE)
        if pdo_map:
            comm = index - 0x200  # 0x1600 → 0x1400, 0x1A00 → 0x1800
            if not self.values[(comm, 1)] & 0x80000000:
                raise SdoAbortError(ABORT_STATE)  # mapping changes only while the PDO is invalid
            if sub == 0:
                bits = 0
                for s in range(1, v + 1):
                    bits += self.values[(index, s)] & 0xFF
                if v > 8 or bits > 64:
                    raise SdoAbortError(ABORT_PDO_TOO_LONG)
            elif self.values[(index, 0)] != 0:
                raise SdoAbortError(ABORT_STATE)  # entries change only while sub 0 is 0
            elif v:
                obj_index, obj_sub, bits = v >> 16, (v >> 8) & 0xFF, v & 0xFF
                target = self._var(obj_index, obj_sub)
                if not target.pdo_mappable or len(target) != bits:
                    raise SdoAbortError(ABORT_NOT_MAPPABLE)
        if index == ob.MODES and v not in ACCEPTED_MODES:
            raise SdoAbortError(ABORT_VALUE_RANGE)

    # ---- the power state machine -------------------------------------------------------

    def _controlword(self, cw: int) -> None:
        was = self.sm.state
        now = self.sm.controlword(cw, self.values[(ob.QUICK_STOP_OPTION, 0)])
        if now is State.OPERATION_ENABLED and was is not State.OPERATION_ENABLED:
            self._demand = None  # starts from where the slider is
        if was is State.FAULT and now is not State.FAULT:
            self.values[(ob.ERROR_CODE, 0)] = 0
            self.values[(ob.ERROR_REGISTER, 0)] = 0
            self._follow_since = None
            self.emcy_pending.append((0x80 + self.node_id, bytes(8)))  # error reset

    def status(self) -> int:
        extra = SW_REMOTE
        if self.sm.state is State.OPERATION_ENABLED and self.values[(ob.MODES_DISPLAY, 0)] == 8:
            extra |= SW_FOLLOWS_TARGET
        if self._follow_since is not None:
            extra |= SW_FOLLOWING_ERROR
        if self._target_limited():
            extra |= SW_INTERNAL_LIMIT
        return statusword(self.sm.state, extra)

    @property
    def operating(self) -> bool:
        """Operation enabled in CSP: the drive follows its targets."""
        return self.sm.state is State.OPERATION_ENABLED and self.values[(ob.MODES_DISPLAY, 0)] == 8

    def inject_fault(self, code: int, register: int = 0x01) -> None:
        """A fault in the drive with its error code (0x603F) and an EMCY."""
        self.sm.fault()
        self.values[(ob.ERROR_CODE, 0)] = code
        self.values[(ob.ERROR_REGISTER, 0)] = register
        self.emcy_pending.append((0x80 + self.node_id, struct.pack("<HB5x", code, register)))

    # ---- PDOs and SYNC -----------------------------------------------------------------

    def rpdo_number(self, cob_id: int) -> int | None:
        """Which of this drive's RPDOs a frame is (valid, synchronous ones only)."""
        cobs: dict[int, int] | None = self._pdo_cache.get(-1)
        if cobs is None:  # looked up for every frame on the bus: kept until a write
            cobs = {}
            for n in range(2):
                cob = self.values[(ob.RPDO_COMM + n, 1)]
                if not cob & 0x80000000:
                    cobs[cob & 0x7FF] = n
            self._pdo_cache[-1] = cobs
        return cobs.get(cob_id)

    def receive_rpdo(self, n: int, data: bytes) -> None:
        if self.nmt == OPERATIONAL:
            self._rpdo_data[n] = data  # takes effect at the next SYNC (transmission type 1)

    def _mapping(self, map_index: int) -> list[tuple[int, int, int]]:
        cached: list[tuple[int, int, int]] | None = self._pdo_cache.get(map_index)
        if cached is not None:
            return cached
        count = self.values[(map_index, 0)]
        entries = [self.values[(map_index, s)] for s in range(1, count + 1)]
        out = [(m >> 16, (m >> 8) & 0xFF, m & 0xFF) for m in entries]
        self._pdo_cache[map_index] = out
        return out

    def on_sync(self, t: float, q: float, qd: float) -> list[Frame]:
        """SYNC at time ``t`` with the slider at ``q`` [m], ``qd`` [m/s]: latch the RPDOs
        received since the last SYNC, update the actual values and the state, and answer
        with the TPDOs due (their values sampled now)."""
        if self.nmt != OPERATIONAL:
            return []
        self._sync_count += 1
        for n, data in sorted(self._rpdo_data.items()):
            self._unpack(ob.RPDO_MAP + n, data)
        self._rpdo_data.clear()
        self.sense(q, qd)
        self._follow(t, q)
        frames: list[Frame] = []
        for n in range(2):
            cob = self.values[(ob.TPDO_COMM + n, 1)]
            kind = self.values[(ob.TPDO_COMM + n, 2)]
            if cob & 0x80000000 or not 1 <= kind <= 240 or self._sync_count % kind:
                continue
            if self.lose_tpdos > 0:
                self.lose_tpdos -= 1
                continue
            frames.append((cob & 0x7FF, self._pack(ob.TPDO_MAP + n)))
        return frames

    def sense(self, q: float, qd: float) -> None:
        """The encoder: the slider at ``q`` [m] moving at ``qd`` [m/s] (the rack calls it
        every 1 ms step, so 0x6064 is current whenever the master reads it)."""
        self._sensed = (q, qd)
        self.values[(ob.POSITION_ACTUAL, 0)] = self.hardware.counts(q)
        self.values[(ob.VELOCITY_ACTUAL, 0)] = self.hardware.counts_per_second(qd)

    def _mapped(self, map_index: int) -> list[tuple[int, int, int, ODVariable]]:
        """The objects a PDO maps, with their dictionary entries (kept until a write)."""
        cached: list[tuple[int, int, int, ODVariable]] | None = self._pdo_cache.get(-map_index)
        if cached is None:
            cached = [(i, s, b, self._var(i, s)) for i, s, b in self._mapping(map_index)]
            self._pdo_cache[-map_index] = cached
        return cached

    def _unpack(self, map_index: int, data: bytes) -> None:
        offset = 0
        for index, sub, bits, var in self._mapped(map_index):
            raw = data[offset : offset + bits // 8]
            offset += bits // 8
            if len(raw) * 8 == bits:
                v = int(var.decode_raw(raw))
                self.values[(index, sub)] = v
                if index == ob.CONTROLWORD:
                    self._controlword(v)

    def _pack(self, map_index: int) -> bytes:
        out = b""
        for index, sub, _bits, var in self._mapped(map_index):
            if (index, sub) == (ob.STATUSWORD, 0):
                out += var.encode_raw(self.status())
            else:
                out += var.encode_raw(self.values[(var.index, var.subindex)])
        return out

    # ---- cyclic synchronous position ---------------------------------------------------

    def _limits(self) -> tuple[int, int]:
        """0x607D (min, max) [counts]."""
        return (self.values[(ob.SOFTWARE_POSITION_LIMIT, 1)],
                self.values[(ob.SOFTWARE_POSITION_LIMIT, 2)])  # fmt: skip

    def _target_limited(self) -> bool:
        lo, hi = self._limits()
        return not lo <= self.values[(ob.TARGET_POSITION, 0)] <= hi

    def demand(self, q: float, steps: int) -> tuple[list[float], float, float]:
        """The position demand [m] at each of the ``steps`` 1 ms instants of the cycle
        that starts now (the slider at ``q``), its slope [m/s] and the torque offset [N]:
        linear from the last target to the one latched at this SYNC, over 0x60C2."""
        hw = self.hardware
        lo, hi = self._limits()
        target = hw.metres(min(max(self.values[(ob.TARGET_POSITION, 0)], lo), hi))
        start = q if self._demand is None else self._demand
        period = ob.interpolation_period(
            self.values[(ob.INTERPOLATION_PERIOD, 1)], self.values[(ob.INTERPOLATION_PERIOD, 2)]
        )
        h = period / steps
        slope = (target - start) / period
        self._demand, self._target = target, target
        force = hw.newtons(self.values[(ob.TORQUE_OFFSET, 0)])
        return [start + slope * h * i for i in range(steps)], slope, force

    def _follow(self, t: float, q: float) -> None:
        """The following-error window (0x6065 counts for 0x6066 ms) at a SYNC."""
        if not self.operating or self._demand is None:
            self._follow_since = None
            return
        error = abs(self.hardware.counts(q) - self.hardware.counts(self._demand))
        if error <= self.values[(ob.FOLLOWING_ERROR_WINDOW, 0)]:
            self._follow_since = None
            return
        if self._follow_since is None:
            self._follow_since = t
        if t - self._follow_since >= self.values[(ob.FOLLOWING_ERROR_TIMEOUT, 0)] * 1e-3 - 1e-9:
            self.inject_fault(ob.ERR_FOLLOWING)
        self.values[(ob.FOLLOWING_ERROR_ACTUAL, 0)] = error

    # ---- heartbeats ----------------------------------------------------------------------

    def heartbeat_due(self, t: float) -> list[Frame]:
        period = self.values[(ob.PRODUCER_HEARTBEAT, 0)] * 1e-3
        if period <= 0 or t < self._next_heartbeat - 1e-9:
            return []
        self._next_heartbeat = t + period
        if self.lose_heartbeats:
            self.lose_heartbeats -= 1 if self.lose_heartbeats > 0 else 0
            return []
        return [(0x700 + self.node_id, bytes([self.nmt]))]

    def master_heartbeat(self, node_id: int, t: float) -> None:
        if self.values[(ob.CONSUMER_HEARTBEAT, 1)] >> 16 & 0xFF == node_id:
            self._master_heard = t

    def check_master(self, t: float) -> None:
        """The consumer heartbeat (0x1016): the master's heartbeat missing for its time is
        a fault (0x6007 = 1), so the drive stops when the master dies."""
        entry = self.values[(ob.CONSUMER_HEARTBEAT, 1)]
        timeout = (entry & 0xFFFF) * 1e-3
        if not timeout or self._master_heard is None or self.sm.state is State.FAULT:
            return
        if t - self._master_heard > timeout + 1e-9 and self.values[(ob.ABORT_CONNECTION, 0)] == 1:
            self.inject_fault(ob.ERR_HEARTBEAT, register=0x11)
