"""What every room of the motion service shares: the robot and settings, the one lock,
the service clock, and the way out for events and observed messages."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from control.robot import Robot
from service.node.events import EventLog
from service.node.outcomes import GoalTolerance

if TYPE_CHECKING:
    from service.node.clock import Clock

log = logging.getLogger("prrs.service")

#: ``fn(kind, message)``: "cmd", "state", "event", "feedback" or "plan".
Observer = Callable[[str, dict[str, Any]], None]


@dataclass(frozen=True)
class ServiceConfig:
    """Timing and supervision settings of the service [SI]."""

    dt: float = 1e-3  # setpoint period
    # Wall clock: the drives' setpoint buffer is kept this far ahead of now, longer than a
    # host freeze (slow-host: 20-120 ms), and refilled in messages of ``refill``; a stop or
    # a retarget still takes effect at once (a batch supersedes from its first timestamp).
    lookahead: float = 0.300
    refill: float = 0.100
    react: float = 0.010  # wall clock: a stop starts this soon after it is planned, a
    # motion from rest this much later than the longest recent freeze (service.node.freezes)
    # (4 ms: with 50 clients' queries, 210 setpoints of 171 motions reached the drives
    # after their time)
    sim_lookahead: float = 0.020  # sim clock: time waits for setpoints; a short lookahead
    tick: float = 0.020  # wall clock: the stream wakes at least this often without feedback
    rest_tick: float = 0.050  # wall clock, holding still with nothing planned: this often
    state_period: float = 0.020  # ~50 Hz state messages
    splice_margin: float = 0.030  # a replacement starts this far after the request
    # Wall clock: a retarget starts this far after the request, or twice its usual plan
    # time if that is longer (a retarget's ptp plan takes ~5 ms here): within a tick.
    retarget_margin: float = 0.015
    feedback_timeout: float = 0.250  # feedback older than this while enabled: fault (a shared
    # 2-core machine stalls Python processes for 100 ms now and then; a real drive bus
    # would allow far less)
    following_error_limit: float = 0.005  # [m] on any slider: fault
    model: str = "complete"
    clock: str = "wall"  # "wall" or "sim" (see service.node.clock)
    sim_timeout: float = 5.0  # sim clock: wall seconds without a sign of the drives: fault
    goal: GoalTolerance = field(default_factory=GoalTolerance)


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
