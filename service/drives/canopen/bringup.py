"""The master's bring-up of six CiA 402 drives, and ``--check`` (the reading alone).

In order: NMT reset and pre-operational; per drive, the identity (0x1018, a wrong
device at a node id is an error), the device type and CSP support (0x1000, 0x6502),
the rated torque (0x6076) and the fault state; then the PDOs, SYNC, interpolation
period, heartbeats, option codes and drive-side limits; CSP (0x6060 = 8 until 0x6061
reads 8); all six to switched on; each target (0x607A) set to its actual position
(0x6064) so nothing jumps; NMT start. Enabling is the cycle's: all six in the same
SYNC (:mod:`.master`). A drive that is missing, aborts an SDO or reports a fault is a
:class:`~service.drives.canopen.errors.BringUpError` naming the node and the object,
and no drive is enabled.
"""

from __future__ import annotations

import logging
import struct
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import canopen

from control.robot import Robot
from service.drives.canopen.config import DrivesConfig
from service.drives.canopen.errors import BringUpError
from service.drives.canopen.master_bus import Inbox, MasterBus
from service.drives.cia402 import objects as ob
from service.drives.cia402.objects import PDO_OBJECTS, interpolation_period_record
from service.drives.cia402.statemachine import (
    SHUTDOWN,
    SW_FAULT,
    SWITCH_ON,
    State,
    state_of,
)

log = logging.getLogger("prrs.canopen")

NMT_START, NMT_PRE_OPERATIONAL, NMT_RESET_NODE = 0x01, 0x80, 0x81

#: Wall time for the drives' boot-up after an NMT reset, and for 0x6061 and state polls [s].
BOOT_TIMEOUT = 2.0
POLL_TIMEOUT = 1.0


@dataclass(frozen=True)
class DriveReport:
    """What bring-up (or ``--check``) read from one drive."""

    slider: int
    node_id: int
    vendor_id: int
    product_code: int
    revision: int
    serial: int
    state: str
    position: int  # [counts], 0x6064
    error_code: int  # 0x603F

    def to_dict(self) -> dict[str, object]:
        return dict(self.__dict__)


def switched_on(statusword: int) -> bool:
    return state_of(statusword) is State.SWITCHED_ON


class BringUp:
    def __init__(self, bus: MasterBus, config: DrivesConfig, robot: Robot) -> None:
        self.bus, self.cfg, self.robot = bus, config, robot

    # ---- SDO with errors that name the node and the object ------------------------------

    @contextmanager
    def _sdo(self, node_id: int, index: int, sub: int, refused: str, unanswered: str,
             hint: str = "") -> Iterator[None]:  # fmt: skip
        """An SDO transfer's errors as BringUpError naming the node and the object:
        ``refused`` and ``unanswered`` say what was being done, for an abort and for
        silence (``hint``: what to check then)."""
        obj = f"0x{index:04X}:{sub}"
        try:
            yield
        except canopen.SdoAbortedError as exc:
            raise BringUpError(
                f"node {node_id}: {refused} was refused with SDO abort 0x{exc.code:08X} ({exc})",
                node=node_id,
                object=obj,
                abort=exc.code,
            ) from None
        except canopen.SdoCommunicationError as exc:
            raise BringUpError(
                f"node {node_id}: no answer {unanswered} ({exc}){hint}",
                node=node_id,
                object=obj,
            ) from None

    def read(self, node_id: int, index: int, sub: int, fmt: str) -> int:
        obj = f"0x{index:04X}:{sub}"
        hint = "; is the drive powered and on the bus, with this node id and bit rate?"
        with self._sdo(node_id, index, sub, f"reading {obj}", f"reading {obj}", hint):
            raw = self.bus.nodes[node_id].sdo.upload(index, sub)
        size = struct.calcsize("<" + fmt)
        if len(raw) < size:
            raise BringUpError(
                f"node {node_id}: {obj} has {len(raw)} bytes, expected {size}",
                node=node_id,
                object=obj,
            )
        return int(struct.unpack_from("<" + fmt, raw)[0])

    def write(self, node_id: int, index: int, sub: int, fmt: str, value: int) -> None:
        obj = f"0x{index:04X}:{sub}"
        with self._sdo(node_id, index, sub, f"writing {value} to {obj}", f"writing {obj}"):
            self.bus.nodes[node_id].sdo.download(index, sub, struct.pack("<" + fmt, value))

    # ---- the sequence -------------------------------------------------------------------

    def check(self) -> list[DriveReport]:
        """``--check``: pre-operational and every reading; nothing is written or enabled."""
        self.bus.nmt(NMT_PRE_OPERATIONAL)
        return [self.identify(e.slider, e.node_id) for e in self.cfg.drives]

    def run(self) -> list[DriveReport]:
        """The whole bring-up up to NMT start; the drives end switched on, targets at
        their actual positions. Returns what was read."""
        self.reset()
        reports = [self.identify(e.slider, e.node_id) for e in self.cfg.drives]
        for e in self.cfg.drives:
            self.configure(e.slider, e.node_id)
        for e in self.cfg.drives:  # all six switched on before any is enabled
            self.switch_on(e.node_id)
        for e in self.cfg.drives:
            pos = self.read(e.node_id, ob.POSITION_ACTUAL, 0, "i")
            self.write(e.node_id, ob.TARGET_POSITION, 0, "i", pos)
        self.bus.nmt(NMT_START)
        for e in self.cfg.drives:  # still switched on, and the SDO answer follows the start
            self._poll(e.node_id, ob.STATUSWORD, "H", switched_on, "0x6041 in switched_on")
        return reports

    def reset(self) -> None:
        """NMT reset node to all; wait for every boot-up; then pre-operational."""
        self.bus.take()
        self.bus.nmt(NMT_RESET_NODE)
        ids = {e.node_id for e in self.cfg.drives}
        booted: set[int] = set()

        def all_booted(inbox: Inbox) -> bool:
            booted.update(n for n, s in inbox.heartbeat.items() if s == 0)
            return ids <= booted

        self.bus.wait_for(all_booted, BOOT_TIMEOUT)
        self.bus.take()
        missing = sorted(ids - booted)
        if missing:
            raise BringUpError(
                f"node {missing[0]}: no boot-up within {BOOT_TIMEOUT:g} s of the NMT reset "
                f"(missing: {missing}); is the drive powered and on the bus?",
                node=missing[0],
                object="NMT boot-up",
                missing=missing,
            )
        self.bus.nmt(NMT_PRE_OPERATIONAL)

    def identify(self, slider: int, node_id: int) -> DriveReport:
        device_type = self.read(node_id, ob.DEVICE_TYPE, 0, "I")
        vendor = self.read(node_id, ob.IDENTITY, 1, "I")
        product = self.read(node_id, ob.IDENTITY, 2, "I")
        if device_type & 0xFFFF != ob.PROFILE_402:
            raise BringUpError(
                f"node {node_id}: 0x1000 is 0x{device_type:08X}, not a CiA 402 drive",
                node=node_id,
                object="0x1000:0",
            )
        if (vendor, product) != (self.cfg.vendor_id, self.cfg.product_code):
            raise BringUpError(
                f"node {node_id}: the wrong device: 0x1018 reads vendor 0x{vendor:08X} product "
                f"0x{product:08X}, the configuration expects vendor 0x{self.cfg.vendor_id:08X} "
                f"product 0x{self.cfg.product_code:08X}",
                node=node_id,
                object="0x1018",
                vendor_id=vendor,
                product_code=product,
            )
        revision = self.read(node_id, ob.IDENTITY, 3, "I")
        serial = self.read(node_id, ob.IDENTITY, 4, "I")
        modes = self.read(node_id, ob.SUPPORTED_MODES, 0, "I")
        if not modes & ob.SUPPORTS_CSP:
            raise BringUpError(
                f"node {node_id}: 0x6502 is 0x{modes:08X}: the drive has no cyclic synchronous "
                "position mode",
                node=node_id,
                object="0x6502:0",
            )
        rated = self.read(node_id, ob.RATED_TORQUE, 0, "I") * 1e-3
        if abs(rated - self.cfg.rated_torque) > 1e-3:
            raise BringUpError(
                f"node {node_id}: 0x6076 reads a rated torque of {rated:g} N m, the "
                f"configuration says {self.cfg.rated_torque:g} N m",
                node=node_id,
                object="0x6076:0",
            )
        sw = self.read(node_id, ob.STATUSWORD, 0, "H")
        error = self.read(node_id, ob.ERROR_CODE, 0, "H")
        if sw & SW_FAULT:
            raise BringUpError(
                f"node {node_id}: the drive reports a fault, error code 0x{error:04X} (0x603F)",
                node=node_id,
                object="0x6041:0",
                error_code=error,
            )
        position = self.read(node_id, ob.POSITION_ACTUAL, 0, "i")
        state = state_of(sw)
        return DriveReport(slider, node_id, vendor, product, revision, serial,
                           state.value if state else f"0x{sw:04X}", position, error)  # fmt: skip

    def configure(self, slider: int, node_id: int) -> None:
        cfg, w = self.cfg, self.write
        e = cfg.drives[slider]
        for n in range(2):
            cob = 0x200 + 0x100 * n + node_id
            self._pdo(node_id, ob.RPDO_COMM + n, ob.RPDO_MAP + n, cob,
                      cfg.rpdos[n] if n < len(cfg.rpdos) else None)  # fmt: skip
            cob = 0x180 + 0x100 * n + node_id
            self._pdo(node_id, ob.TPDO_COMM + n, ob.TPDO_MAP + n, cob,
                      cfg.tpdos[n] if n < len(cfg.tpdos) else None)  # fmt: skip
        period_us = round(cfg.timing.period * 1e6)
        w(node_id, ob.SYNC_COB_ID, 0, "I", 0x80)  # a SYNC consumer
        w(node_id, ob.SYNC_PERIOD, 0, "I", period_us)
        w(node_id, ob.SYNC_WINDOW, 0, "I", round(cfg.sync_window * 1e6))
        w(node_id, ob.SYNC_COUNTER_OVERFLOW, 0, "B", 0)  # SYNC without a counter
        value, index = interpolation_period_record(cfg.timing.period)
        w(node_id, ob.INTERPOLATION_PERIOD, 1, "B", value)
        w(node_id, ob.INTERPOLATION_PERIOD, 2, "b", index)
        w(node_id, ob.PRODUCER_HEARTBEAT, 0, "H", round(cfg.heartbeat_period * 1e3))
        consumer = (cfg.master_node_id << 16) | round(cfg.heartbeat_timeout * 1e3)
        w(node_id, ob.CONSUMER_HEARTBEAT, 1, "I", consumer)
        w(node_id, ob.ABORT_CONNECTION, 0, "h", 1)  # the master's heartbeat lost: a fault
        w(node_id, ob.QUICK_STOP_OPTION, 0, "h", 2)  # quick stop ramp, then switch on disabled
        w(node_id, ob.DISABLE_OPERATION_OPTION, 0, "h", 1)  # slow down, then disable
        lo, hi = e.scaling.limits_counts(*self.robot.stroke[slider])
        w(node_id, ob.SOFTWARE_POSITION_LIMIT, 1, "i", lo)
        w(node_id, ob.SOFTWARE_POSITION_LIMIT, 2, "i", hi)
        max_torque = abs(e.scaling.per_mille(self.robot.limits.slider.force))
        w(node_id, ob.MAX_TORQUE, 0, "H", max_torque)
        window = round(cfg.following_error_window * e.scaling.counts_per_metre)
        w(node_id, ob.FOLLOWING_ERROR_WINDOW, 0, "I", window)
        w(node_id, ob.FOLLOWING_ERROR_TIMEOUT, 0, "H", round(cfg.following_error_timeout * 1e3))
        w(node_id, ob.MODES, 0, "b", ob.MODE_CSP)
        self._poll(node_id, ob.MODES_DISPLAY, "b", lambda v: v == ob.MODE_CSP, "0x6061 = 8 (CSP)")

    def _pdo(
        self, node_id: int, comm: int, mapping: int, cob: int, objects: list[int] | None
    ) -> None:
        """One PDO: invalid while it is mapped, then synchronous (transmission type 1)."""
        w = self.write
        w(node_id, comm, 1, "I", 0x80000000 | cob)
        if objects is None:
            return  # stays invalid
        w(node_id, mapping, 0, "B", 0)
        for s, index in enumerate(objects, start=1):
            bits = PDO_OBJECTS[index][1]
            w(node_id, mapping, s, "I", (index << 16) | bits)
        w(node_id, mapping, 0, "B", len(objects))
        w(node_id, comm, 2, "B", 1)
        w(node_id, comm, 1, "I", cob)

    def switch_on(self, node_id: int) -> None:
        """Shutdown, then switch on, each confirmed by 0x6041."""
        for cw, state in ((SHUTDOWN, State.READY_TO_SWITCH_ON), (SWITCH_ON, State.SWITCHED_ON)):
            self.write(node_id, ob.CONTROLWORD, 0, "H", cw)

            def reached(v: int, s: State = state) -> bool:
                return state_of(v) is s

            self._poll(node_id, ob.STATUSWORD, "H", reached, f"0x6041 in {state.value}")

    def _poll(
        self, node_id: int, index: int, fmt: str, ok: Callable[[int], bool], what: str
    ) -> None:
        """Read until ``ok`` (a fault on the way is an error with its code)."""
        deadline = time.monotonic() + POLL_TIMEOUT
        while True:
            v = self.read(node_id, index, 0, fmt)
            if ok(v):
                return
            if index == ob.STATUSWORD and v & SW_FAULT:
                code = self.read(node_id, ob.ERROR_CODE, 0, "H")
                raise BringUpError(
                    f"node {node_id}: the drive faulted (0x603F = 0x{code:04X}) waiting for {what}",
                    node=node_id,
                    object="0x6041:0",
                    error_code=code,
                )
            if time.monotonic() > deadline:
                raise BringUpError(
                    f"node {node_id}: 0x{index:04X} reads {v}, not {what} after {POLL_TIMEOUT:g} s",
                    node=node_id,
                    object=f"0x{index:04X}:0",
                )
            time.sleep(0.01)
