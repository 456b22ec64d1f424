"""The master's cycle: a SYNC per cycle, the targets before it, the actual values after,
and the supervision of what the drives send.

Per cycle k: each drive's RPDO (controlword, the target for SYNC k, the torque offset),
the master's heartbeat when due, then SYNC k; the TPDOs answering it are stamped
``t_k``. On the simulated clock the master then waits, through the lockstep link, for
exactly the frames the devices sent; on a real bus it waits until every TPDO is in or
the SYNC window has passed.

Supervision: an EMCY or a statusword fault bit is a drive fault (``drive_fault``); a
TPDO missing from a cycle is a lost frame (``tpdo_lost`` past its limit in a row), one
that came after its cycle a late frame; a drive's heartbeat missing for its timeout is
a lost heartbeat (``heartbeat_lost``), a SYNC sent later than the window 0x1007 a late
SYNC (``sync_late`` past its limit in a row). Each is counted. The wall clock's cycle
adds ``underrun`` (the service's setpoints ran out) and ``sync_late`` for a host that
stood still too long (:mod:`.wall_cycle`); both quick-stop the drives. Bus-off and
error-passive are faults. The master latches the first fault
(:attr:`Cia402Master.fault`) until a fault reset re-enables the drives; every fault is
counted by kind (:attr:`Cia402Master.faults`).
"""

from __future__ import annotations

import logging
import struct
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from service.drives.canopen.config import DrivesConfig
from service.drives.canopen.errors import BusRunError
from service.drives.canopen.lockstep_link import LockstepLink
from service.drives.canopen.master_bus import Inbox, MasterBus
from service.drives.cia402 import objects as ob
from service.drives.cia402.cycle import velocity_from_positions
from service.drives.cia402.objects import PDO_OBJECTS
from service.drives.cia402.statemachine import (
    DISABLE_OPERATION,
    DISABLE_VOLTAGE,
    ENABLE_OPERATION,
    FAULT_RESET,
    QUICK_STOP,
    SHUTDOWN,
    SW_FAULT,
    SWITCH_ON,
    State,
    enabled,
    state_of,
)

Array = NDArray[np.float64]
log = logging.getLogger("prrs.canopen")

#: Wall time the simulated clock's master waits for a cycle's frames [s].
LOCKSTEP_TIMEOUT = 10.0


#: The kinds of fault the master reports.
FAULT_KINDS = (
    "drive_fault", "tpdo_lost", "heartbeat_lost", "sync_late", "underrun", "bus_off",
    "error_passive",
)  # fmt: skip


@dataclass(frozen=True)
class DriveFault:
    """A fault of one drive (or of the bus: ``node`` None), as the feedback carries it."""

    kind: str  # one of FAULT_KINDS
    slider: int | None
    node: int | None
    error_code: int  # 0x603F / EMCY, 0 where there is none
    error_register: int
    emcy: bool  # the drive said so by EMCY
    t: float  # [s] the SYNC it was found at

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    def describe(self) -> str:
        where = f"slider {self.slider} (node {self.node})" if self.node is not None else "the bus"
        if self.kind == "drive_fault":
            return f"drive fault on {where}: error code 0x{self.error_code:04X}"
        if self.kind == "underrun":
            return "underrun: the service's setpoints ran out; the drives quick-stopped"
        return f"{self.kind.replace('_', ' ')} on {where}"


@dataclass
class CycleFeedback:
    k: int
    t: float  # [s], the SYNC instant
    q: Array  # (6,) [m]
    qd: Array  # (6,) [m/s]
    statuswords: list[int]
    enabled: bool  # all six operation enabled and following, as their latest TPDOs say
    fault: DriveFault | None  # new in this cycle
    counters: dict[str, int] = field(default_factory=dict)


class Cia402Master:
    """Six drives after bring-up (NMT started, switched on, targets at actual)."""

    def __init__(
        self,
        bus: MasterBus,
        config: DrivesConfig,
        initial_counts: list[int],
        *,
        link: LockstepLink | None = None,
        first_sync: int = 0,
    ) -> None:
        self.bus, self.cfg, self.link = bus, config, link
        self.timing = config.timing
        self.k = first_sync
        self.wanted = State.SWITCHED_ON
        self.fault: DriveFault | None = None
        self.late_at: set[int] = set()  # injected late SYNCs (simulation)
        self.sync_sent_at = 0.0  # CLOCK_MONOTONIC [s] the latest SYNC went out
        self.lost_frames = 0
        self._sent: tuple[int, float, bool] | None = None  # wall clock: (k, t_k, late)
        self._unreported: DriveFault | None = None  # the master's own stop's fault
        self.late_syncs = 0
        self.heartbeat_lost = 0
        self.faults = {kind: 0 for kind in FAULT_KINDS}  # latched, by kind
        self.quick_stopping = False  # the master's own stop (underrun, sync_late)
        #: Read 0x603F by SDO when a statusword shows a fault without EMCY (False: the
        #: wall clock's cycle, which must not wait for an SDO answer; the code is read
        #: off the cycle, :meth:`error_code`).
        self.read_error_code = link is not None
        n = len(config.drives)
        self._counts = list(initial_counts)  # latest position actual [counts]
        self._q_prev: Array | None = None
        self._status = [0] * n
        self._state: list[State | None] = [State.SWITCHED_ON] * n
        self._missing = [0] * n  # TPDOs lost in a row
        self._late_run = 0
        self._heard: list[float | None] = [None] * n  # [s] latest heartbeat (None: none yet)
        self._hb_out = {e.node_id: False for e in config.drives}  # counted as lost
        self._next_heartbeat = 0.0
        self._resetting = 0  # cycles of the fault reset's pulse left
        self._reenabling = False

    # ---- what the drives are told to be --------------------------------------------------

    def enable(self) -> None:
        """Enable all six together (after a fault: a fault reset first)."""
        if any(s is State.FAULT for s in self._state):
            self._resetting = 1
        self.quick_stopping = False
        self.wanted = State.OPERATION_ENABLED
        self._reenabling = True  # the latched fault clears once all six follow again

    def disable(self) -> None:
        """Disable operation (the service's brake): 0x605C decides how the drive stops."""
        self.wanted = State.SWITCHED_ON

    def quick_stop(self, kind: str, t: float) -> DriveFault | None:
        """The master's own stop: a fault of ``kind`` latched (unless one is already) and
        the quick-stop command to every enabled drive (0x605A decides the ramp and that
        it ends in switch on disabled); :meth:`enable` (the service's reset) recovers."""
        self.quick_stopping = True
        self.wanted = State.SWITCHED_ON
        new = self._fault(kind, None, t)
        if new is not None:
            log.warning("cycle %d: %s", self.k, new.describe())
            self._unreported = new  # the next feedback says it
        return new

    def advance(self, cycles: int) -> None:
        """Skip ``cycles`` SYNC numbers without sending them (the wall clock's cycle
        drops the lag it gathered over host stalls while the drives stand still): the
        supervision's clocks move with them, so that no heartbeat looks lost for it."""
        dt = cycles * self.timing.period
        self.k += cycles
        self._heard = [None if h is None else h + dt for h in self._heard]
        self._next_heartbeat += dt

    @property
    def enabled(self) -> bool:
        """All six following their targets, as their latest TPDOs say (a drive whose TPDO
        is missing does not count)."""
        return all(enabled(s) and not m for s, m in zip(self._status, self._missing, strict=True))

    @property
    def following(self) -> bool:
        """Some drive follows its targets, as its latest TPDO said (a TPDO lost in this
        cycle does not stop it following)."""
        return any(enabled(s) for s in self._status)

    def _controlwords(self) -> list[int]:
        if self._resetting > 0:  # the rising edge of bit 7 (the previous word had it 0)
            self._resetting -= 1
            return [FAULT_RESET if s is State.FAULT else DISABLE_VOLTAGE for s in self._state]
        if self.quick_stopping:  # a drive still enabled gets quick stop; the rest stay off
            return [QUICK_STOP if s is State.OPERATION_ENABLED else DISABLE_VOLTAGE
                    for s in self._state]  # fmt: skip
        if self.wanted is State.OPERATION_ENABLED:
            ready = all(s in (State.SWITCHED_ON, State.OPERATION_ENABLED) for s in self._state)
            out = []
            for s in self._state:
                if ready or s is State.OPERATION_ENABLED:
                    # all six in the same SYNC; and one drive's fault does not disable the
                    # others: they follow the service's stop
                    out.append(ENABLE_OPERATION)
                elif s is State.READY_TO_SWITCH_ON:
                    out.append(SWITCH_ON)
                elif s is State.SWITCHED_ON:
                    out.append(SWITCH_ON)  # waits there for the others
                elif s is State.FAULT:
                    out.append(DISABLE_VOLTAGE)
                else:
                    out.append(SHUTDOWN)
            return out
        out = []
        for s in self._state:
            if s is State.OPERATION_ENABLED:
                out.append(DISABLE_OPERATION)
            elif s in (State.SWITCHED_ON, State.READY_TO_SWITCH_ON, State.SWITCH_ON_DISABLED):
                out.append(SHUTDOWN if s is State.SWITCH_ON_DISABLED else SWITCH_ON)
            else:
                out.append(DISABLE_VOLTAGE)
        return out

    # ---- one cycle ------------------------------------------------------------------------

    def cycle(self, q: Array, tau: Array) -> CycleFeedback:
        """The simulated clock's cycle k: the targets ``q`` [m] for SYNC k and the torque
        offsets ``tau`` [N] held over the cycle after it; SYNC k; the drives' answer.
        Drives not following their targets are sent their actual position, so that
        enabling moves nothing."""
        k = self.k
        t = self.timing.sync_time(k)
        self.bus.take()  # anything before this cycle's SYNC is not its answer
        self._send_targets(q, tau, t)
        late = self._send_sync(k, None)
        fb = self._supervise(k, t, self._answer(k), late)
        self.k += 1
        return fb

    def wall_cycle(self, q: Array, tau: Array, due: float) -> CycleFeedback | None:
        """The wall clock's cycle k, at its instant ``due`` (CLOCK_MONOTONIC [s]): first
        the drives' answer to SYNC k − 1 (what came in the period since: a TPDO has the
        whole period to come, and the cycle never waits for one), then the targets for
        SYNC k and SYNC k. Returns the feedback of SYNC k − 1 (None in the first cycle)."""
        k = self.k
        fb = None
        if self._sent is not None:
            k_sent, t_sent, late = self._sent
            fb = self._supervise(k_sent, t_sent, self.bus.take(), late)
        t = self.timing.sync_time(k)
        self._send_targets(q, tau, t)
        self._sent = (k, t, self._send_sync(k, due))
        self.k += 1
        return fb

    def _send_targets(self, q: Array, tau: Array, t: float) -> None:
        cfg = self.cfg
        cws = self._controlwords()
        for i, e in enumerate(cfg.drives):
            follow = enabled(self._status[i]) and cws[i] == ENABLE_OPERATION
            target = e.scaling.counts(float(q[i])) if follow else self._counts[i]
            values = {
                ob.CONTROLWORD: cws[i],
                ob.TARGET_POSITION: target,
                ob.TORQUE_OFFSET: e.scaling.per_mille(float(tau[i])) if follow else 0,
                ob.VELOCITY_OFFSET: 0,
            }
            for n, objects in enumerate(cfg.rpdos):
                self.bus.send(0x200 + 0x100 * n + e.node_id, _pack(objects, values))
        if t >= self._next_heartbeat - 1e-9:
            self.bus.send(0x700 + cfg.master_node_id, bytes([0x05]))
            self._next_heartbeat = t + cfg.heartbeat_period

    def _send_sync(self, k: int, due: float | None) -> bool:
        """SYNC k; whether it went out late (on the wall clock: past the SYNC window after
        its instant ``due``)."""
        late = k in self.late_at
        if due is not None and time.monotonic() - due > self.cfg.sync_window:
            late = True
        self.bus.send(0x080, b"")
        self.sync_sent_at = time.monotonic()
        return late

    def _answer(self, k: int) -> Inbox:
        assert self.link is not None, "the wall clock's cycle takes its answer a cycle later"
        sent = self.link.wait(k, LOCKSTEP_TIMEOUT)
        if not self.bus.wait_count(sent, LOCKSTEP_TIMEOUT):
            raise BusRunError(
                f"cycle {k}: the devices sent {sent} frames in all, the master received "
                f"{self.bus.count}: a frame was lost on a lossless bus",
                cycle=k,
            )
        return self.bus.take()

    def _supervise(self, k: int, t: float, inbox: Inbox, late: bool) -> CycleFeedback:
        cfg = self.cfg
        new, self._unreported = self._unreported, None
        extra: dict[int, dict[int, int]] = {}
        for i, e in enumerate(cfg.drives):
            data = inbox.tpdo.get((e.node_id, 0))
            if data is None:
                self.lost_frames += 1
                self._missing[i] += 1
                if self._missing[i] >= cfg.lost_frames_limit:
                    new = new or self._fault("tpdo_lost", i, t)
            else:
                self._missing[i] = 0
                values = _unpack(cfg.tpdos[0], data)
                self._status[i] = values[ob.STATUSWORD]
                self._state[i] = state_of(values[ob.STATUSWORD])
                self._counts[i] = values[ob.POSITION_ACTUAL]
            for n in range(1, len(cfg.tpdos)):
                more = inbox.tpdo.get((e.node_id, n))
                if more is not None:
                    extra[i] = _unpack(cfg.tpdos[n], more)
            heard = self._heard[i]
            if e.node_id in inbox.heartbeat or heard is None:  # the first cycle starts it
                self._heard[i] = t
                self._hb_out[e.node_id] = False
            elif t - heard > cfg.heartbeat_timeout + 1e-9 and not self._hb_out[e.node_id]:
                self._hb_out[e.node_id] = True
                self.heartbeat_lost += 1
                new = new or self._fault("heartbeat_lost", i, t)
        slider_of = {e.node_id: e.slider for e in cfg.drives}
        for node, data in inbox.emcy:
            code, register = struct.unpack_from("<HB", data.ljust(3, b"\0"))
            if code:
                new = new or self._fault("drive_fault", slider_of[node], t, code, register, True)
        for i, e in enumerate(cfg.drives):
            if self._status[i] & SW_FAULT and self.fault is None and new is None:
                code = self.error_code(e.node_id) if self.read_error_code else 0
                new = self._fault("drive_fault", i, t, code, 0, False)
        if late:
            self.late_syncs += 1
            self._late_run += 1
            if self._late_run >= cfg.late_syncs_limit:
                new = new or self._fault("sync_late", None, t)
        else:
            self._late_run = 0
        state = self.bus.state()
        if state in ("passive", "error"):
            new = new or self._fault("error_passive" if state == "passive" else "bus_off", None, t)
        if inbox.bus_errors:
            log.warning("cycle %d: %s", k, "; ".join(inbox.bus_errors))
        q = np.array([e.scaling.metres(c) for e, c in zip(cfg.drives, self._counts, strict=True)])
        if extra and len(extra) == len(cfg.drives):
            qd = np.array([e.scaling.metres_per_second(extra[i][ob.VELOCITY_ACTUAL])
                           for i, e in enumerate(cfg.drives)])  # fmt: skip
        elif self._q_prev is None:
            qd = np.zeros(len(q))
        else:
            qd = velocity_from_positions(self._q_prev, q, self.timing.period)
        self._q_prev = q
        if self.enabled and self._reenabling and new is None:
            self._reenabling = False
            if self.fault is not None:
                log.info("cycle %d: re-enabled; fault cleared (%s)", k, self.fault.describe())
                self.fault = None
        if new is not None:
            log.warning("cycle %d: %s", k, new.describe())
        # ``enabled`` in the feedback is what the drives last said: a TPDO or two lost does
        # not make a drive disabled (the simulated plant does not brake for it either)
        said = all(enabled(s) for s in self._status)
        return CycleFeedback(k, t, q, qd, list(self._status), said, new, self.counters())

    def _fault(
        self,
        kind: str,
        slider: int | None,
        t: float,
        code: int = 0,
        register: int = 0,
        emcy: bool = False,
    ) -> DriveFault | None:
        """Latch a fault; None if one is latched already (the first one is the news)."""
        if self.fault is not None:
            return None
        node = None if slider is None else self.cfg.drives[slider].node_id
        self.fault = DriveFault(kind, slider, node, code, register, emcy, t)
        self.faults[kind] += 1
        return self.fault

    def error_code(self, node_id: int) -> int:
        """0x603F of a drive, by SDO (0 if it does not answer)."""
        try:
            raw = self.bus.nodes[node_id].sdo.upload(ob.ERROR_CODE, 0)
            return int(struct.unpack_from("<H", raw)[0])
        except Exception:  # an SDO that fails here must not stop the cycle
            return 0

    def counters(self) -> dict[str, int]:
        return {
            "lost_frames": self.lost_frames,
            "late_frames": self.bus.late_tpdos,
            "late_syncs": self.late_syncs,
            "heartbeat_lost": self.heartbeat_lost,
        }

    def shutdown(self) -> None:
        """Ctrl-C: disable voltage and set the drives pre-operational (the PDOs stop)."""
        for e in self.cfg.drives:
            for n, objects in enumerate(self.cfg.rpdos):
                values = {ob.CONTROLWORD: DISABLE_VOLTAGE, ob.TARGET_POSITION: 0}
                self.bus.send(0x200 + 0x100 * n + e.node_id, _pack(objects, values))
        self.bus.send(0x080, b"")  # the drives latch the disable at this SYNC
        if self.link is not None:
            self.link.wait(self.k, LOCKSTEP_TIMEOUT)
            self.k += 1
        self.bus.nmt(0x80)


def _pack(objects: list[int], values: dict[int, int]) -> bytes:
    out = b""
    for index in objects:
        signed, bits = PDO_OBJECTS[index]
        out += int(values.get(index, 0)).to_bytes(bits // 8, "little", signed=signed)
    return out


def _unpack(objects: list[int], data: bytes) -> dict[int, int]:
    out, offset = {}, 0
    for index in objects:
        signed, bits = PDO_OBJECTS[index]
        out[index] = int.from_bytes(data[offset : offset + bits // 8], "little", signed=signed)
        offset += bits // 8
    return out
