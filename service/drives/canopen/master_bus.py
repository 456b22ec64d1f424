"""The master's side of the bus: python-can through canopen's Network, its SDO clients
and NMT, and an inbox of what the drives sent in the current cycle.

canopen delivers frames on its notifier thread; the inbox keeps them until the cycle
takes them, and counts every frame received, so that on the simulated clock the master
knows when it has all the devices sent (:mod:`.lockstep_link`).
"""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import can
import canopen

from service.drives.canopen.config import DrivesConfig
from service.drives.canopen.deadline import CYCLE_PRIORITY

log = logging.getLogger("prrs.canopen")


@dataclass
class Inbox:
    """What came from the drives since the inbox was last taken."""

    tpdo: dict[tuple[int, int], bytes] = field(default_factory=dict)  # (node, n) → data
    emcy: list[tuple[int, bytes]] = field(default_factory=list)
    heartbeat: dict[int, int] = field(default_factory=dict)  # node → NMT state
    bus_errors: list[str] = field(default_factory=list)


def from_a_drive(can_id: int) -> bool:
    """Whether a drive sends frames with this COB-ID (EMCY, TPDOs, SDO answers,
    heartbeats), not a master or a tool (NMT, SYNC, RPDOs, SDO requests)."""
    function = can_id & 0x780
    return (
        (function == 0x080 and can_id != 0x080)
        or function in (0x180, 0x280, 0x380, 0x480, 0x580)
        or function == 0x700
    )


class _Counter(can.Listener):
    """Counts frames after canopen's own listener has dispatched them."""

    def __init__(self, bus: MasterBus) -> None:
        self.bus = bus

    def on_message_received(self, msg: can.Message) -> None:
        self.bus.received(msg)


class MasterBus:
    def __init__(self, config: DrivesConfig) -> None:
        self.cfg = config
        self.network = canopen.Network()
        self.network.listeners.append(_Counter(self))  # type: ignore[arg-type]
        self._cond = threading.Condition()
        self._inbox = Inbox()
        self.count = 0  # frames received from the drives in all
        # TPDOs that came after their cycle: a second one of a PDO within one cycle (the
        # one before it was late; without a SYNC counter the frames do not say which)
        self.late_tpdos = 0
        self.tpdo_cob: dict[int, tuple[int, int]] = {}
        kwargs: dict[str, object] = {"interface": config.interface, "channel": config.channel}
        if config.interface == "virtual":
            kwargs["receive_own_messages"] = False
        else:
            kwargs["bitrate"] = config.bitrate
        self.network.connect(**kwargs)
        self.nodes: dict[int, canopen.RemoteNode] = {}
        for e in config.drives:
            node = self.network.add_node(e.node_id, canopen.ObjectDictionary())
            node.sdo.RESPONSE_TIMEOUT = config.sdo_timeout
            self.nodes[e.node_id] = node
            for n in range(len(config.tpdos)):
                cob = 0x180 + 0x100 * n + e.node_id
                self.tpdo_cob[cob] = (e.node_id, n)

    def close(self) -> None:
        self.network.disconnect()

    def realtime_receiver(self) -> None:
        """The wall clock: python-can's receiving thread (the notifier that hands every
        frame to canopen and to the inbox) at the cycle thread's SCHED_FIFO priority, as
        far as the host allows; at a normal priority a TPDO waited behind every other
        process for a core."""
        for thread in threading.enumerate():
            if thread.name.startswith("Notifier for bus") and thread.native_id is not None:
                param = os.sched_param(CYCLE_PRIORITY)
                try:
                    os.sched_setscheduler(thread.native_id, os.SCHED_FIFO, param)
                except (AttributeError, OSError):
                    pass

    def received(self, msg: can.Message) -> None:
        with self._cond:
            if msg.is_error_frame:
                self._inbox.bus_errors.append(f"error frame 0x{msg.arbitration_id:08X}")
            else:
                self._frame(msg.arbitration_id, bytes(msg.data))
            if not msg.is_error_frame and from_a_drive(msg.arbitration_id):
                self.count += 1
            self._cond.notify_all()

    def _frame(self, can_id: int, data: bytes) -> None:
        if can_id in self.tpdo_cob:
            key = self.tpdo_cob[can_id]
            if key in self._inbox.tpdo:
                self.late_tpdos += 1
            self._inbox.tpdo[key] = data
        elif 0x081 <= can_id <= 0x0FF and (can_id - 0x80) in self.nodes:
            self._inbox.emcy.append((can_id - 0x80, data))
        elif 0x701 <= can_id <= 0x77F and (can_id - 0x700) in self.nodes and len(data) == 1:
            self._inbox.heartbeat[can_id - 0x700] = data[0]

    def take(self) -> Inbox:
        with self._cond:
            inbox, self._inbox = self._inbox, Inbox()
            return inbox

    def wait_count(self, count: int, timeout: float) -> bool:
        """Wait until ``count`` frames have been received in all."""
        with self._cond:
            return self._cond.wait_for(lambda: self.count >= count, timeout)

    def wait_for(self, done: Callable[[Inbox], bool], timeout: float) -> bool:
        """Wait until ``done(inbox)`` holds for the inbox being filled."""
        with self._cond:
            return self._cond.wait_for(lambda: done(self._inbox), timeout)

    def send(self, can_id: int, data: bytes) -> None:
        self.network.send_message(can_id, data)

    def nmt(self, command: int, node_id: int = 0) -> None:
        """An NMT command to one node or (0) to all."""
        self.send(0x000, bytes([command, node_id]))

    def state(self) -> str | None:
        """The bus state python-can reports (None where the interface does not say)."""
        bus = self.network.bus
        try:
            state = bus.state if bus is not None else None
        except NotImplementedError:
            return None
        return None if state is None else str(state.name).lower()
