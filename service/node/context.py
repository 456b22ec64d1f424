"""What every room of the motion service shares: the robot and settings
(:class:`~service.node.config.ServiceConfig`), the one lock, the service clock, and the
way out for events and observed messages."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from control.robot import Robot
from service.node.config import ServiceConfig
from service.node.events import EventLog

if TYPE_CHECKING:
    from service.node.clock import Clock

log = logging.getLogger("prrs.service")

#: ``fn(kind, message)``: "cmd", "state", "event", "feedback" or "plan".
Observer = Callable[[str, dict[str, Any]], None]


class NodeContext:
    """The shared part of one service (see the module docstring). The timeline, the
    stream's and the supervisor's state are guarded by :attr:`lock` (reentrant)."""

    def __init__(
        self,
        robot: Robot,
        cfg: ServiceConfig,
        clock: Clock,
        events: EventLog,
        observers: list[Observer],
    ) -> None:
        self.robot, self.cfg, self.clock = robot, cfg, clock
        self.events, self.observers = events, observers
        self.lock = threading.RLock()

    def now(self) -> float:
        """The service clock [s] (see :mod:`service.node.clock`)."""
        return self.clock.now()

    def emit(self, event: str, motion_id: str | None, **detail: Any) -> None:
        msg = {"t": self.now(), "event": event, "motion_id": motion_id, "detail": detail}
        msg = self.events.emit(msg)
        log.info("event %s %s %s", event, motion_id, detail)
        self.observe("event", msg)

    def observe(self, kind: str, msg: dict[str, Any]) -> None:
        for fn in self.observers:
            try:
                fn(kind, msg)
            except Exception:  # an observer must never break the control loop
                log.exception("observer failed")
