"""The service clock, wall or simulated, behind one interface: what now is, how far ahead
the drives' buffer is kept, when a motion or a stop may start, and the streaming thread's
loop. No other module of the node asks which clock it runs on.

- :class:`WallClock` drives a real robot. Now is CLOCK_MONOTONIC, shared by the processes
  of one host. The drives are buffered (a PVT or interpolated-position drive): the stream
  keeps their buffer ``lookahead`` ahead of now, longer than a host freeze, and a batch
  supersedes what they hold from its first timestamp on, so a stop or a retarget takes
  effect when it arrives. The loop wakes once per frame of feedback. A motion starts after
  a margin that covers its planning (twice the upper quartile of recent ptp plans); one
  from rest, later than the longest recent host freeze (:mod:`service.node.freezes`); a
  plan that is late anyway is retried further ahead.
- :class:`SimClock` is for headless runs and tests, exact on any machine: the drives own
  time (:mod:`service.drives.lockstep`) and advance it only over what the setpoints cover.
  Now is the time of the latest feedback processed; the loop runs on feedback, one frame
  at a time in order, sending setpoints a short lookahead ahead. A frame that says
  ``world_reset`` starts the service over (:meth:`StreamLoopHost.new_world`). While a request is
  planned nothing more is sent (:meth:`SimClock.may_send`), so the simulated world waits
  for the plan and a motion starts right after what was sent, however long the plan took
  in wall time. Only the dead-peer timeout (``sim_timeout``) reads the wall clock.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable
from typing import Any, ClassVar, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

from control.errors import PlanningFailedError
from planner.trajectory import Trajectory
from service.node.config import ServiceConfig
from service.node.freezes import RecentFreezes
from service.node.timeline import Timeline
from service.realtime import realtime_thread

log = logging.getLogger("prrs.service")

T = TypeVar("T")
#: ``plan(t_start) -> trajectory``: a motion or a stop planned to start at ``t_start``.
Plan = Callable[[float], Trajectory]
#: A feedback message as (msg, t (n,), q (n, 6), q̇ (n, 6)), oldest sample first.
Feedback = tuple[dict[str, Any], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
#: (t, q, q̇, service time when it came) of the latest feedback.
Latest = tuple[float, Any, Any, float]

# What a clock uses of the node's rooms, as protocols: the clock knows their shape, not
# the rooms (which know the clock through the context).


class Lockable(Protocol):
    lock: Any  # the node's reentrant lock of the timeline and the stream


class Sender(Protocol):
    """The stream as a clock uses it (:class:`service.node.stream.Stream`)."""

    @property
    def ctx(self) -> Lockable: ...

    sent_until: float
    timeline: Timeline | None

    def send(self, now: float) -> None: ...


class Goals(Protocol):
    @property
    def settling(self) -> list[str]: ...


class Supervision(Protocol):
    """The supervisor as the loops use it (:class:`service.node.supervisor.Supervisor`)."""

    fault: dict[str, str] | None
    goals: Goals

    def parse(self, payload: bytes) -> Feedback | None: ...

    def take(self, msg: dict[str, Any], t: Any, q: Any, qd: Any) -> None: ...

    def take_all(self, frames: list[Feedback]) -> None: ...

    def supervise(self, now: float) -> None: ...

    def finish(self, now: float) -> None: ...


class StreamLoopHost(Protocol):
    """What the streaming loop runs on (the :class:`~service.node.MotionService`)."""

    @property
    def stream(self) -> Sender: ...

    @property
    def supervisor(self) -> Supervision: ...

    feedback_inbox: queue.SimpleQueue[bytes | None]
    stopping: threading.Event

    def publish_state(self, now: float) -> None: ...

    def new_world(self, msg: dict[str, Any], t: Any, q: Any, qd: Any) -> None: ...

    def say_alive(self, who: str, t: float) -> None: ...


class Clock(ABC):
    """The service clock and what depends on it (see the module docstring)."""

    #: The clock's name in the protocol (``"clock"`` of the state and status messages).
    name: ClassVar[str]

    def __init__(self, cfg: ServiceConfig) -> None:
        self.cfg = cfg

    @abstractmethod
    def now(self) -> float:
        """The service clock [s]."""

    @abstractmethod
    def buffer(self, planned: bool) -> tuple[float, float]:
        """(ahead, refill) [s]: setpoints go out up to now + ahead, and once less than
        ahead − refill is left, in one message; ``planned``: anything but holding still."""

    def may_send(self) -> bool:
        """Whether setpoints may go out now."""
        return True

    def servo_react(self) -> float:
        """How long after a servo message arrives its plan takes over [s], as a rule: the
        wall clock's ``react`` (the plan must reach the drives before its first sample is
        due)."""
        return self.cfg.react

    def servo_start(self, now: float, sent_until: float, attempt: int) -> float:
        """When a servo plan made now may start (a grid time is made of it by the caller):
        ``react`` after now, longer on each late attempt; it supersedes what was sent."""
        return now + self.cfg.react * (1 + attempt)

    def supersedes_sent(self) -> bool:
        """Whether a new hold (a reset taking over from braked drives) replaces the
        setpoints already sent from now on (the wall clock: at once), or starts after them
        (the simulated clock: the drives may have played them already, and what they
        played must not depend on when the hold arrived)."""
        return True

    @abstractmethod
    def heard_drives(self) -> None:
        """A sign of life from the drives (a feedback or a liveness message)."""

    @abstractmethod
    def drives_lost(self, feedback: Latest | None, now: float) -> str | None:
        """Why the drives count as lost (no feedback for too long), or None.
        ``feedback``: (t, q, q̇, service time when it came) of the latest feedback."""

    @abstractmethod
    def schedule_motion(
        self,
        stream: Sender,
        tl: Timeline,
        plan: Plan,
        still_wanted: Callable[[], None],
        commit: Callable[[float, Trajectory], T],
        *,
        ptp: bool,
    ) -> tuple[T, float, Trajectory]:
        """Plan a motion and splice it where this clock lets it start: ``plan`` is called
        with a start time, ``still_wanted`` (raises if not) under the timeline lock after
        each plan, and ``commit(t_start, trajectory)`` under the lock once it is in time.
        Returns what ``commit`` returned, the start and the trajectory. ``ptp``: a ptp
        plan (a retarget of a moving robot is one), whose planning time is telling."""

    @abstractmethod
    def schedule_stop(
        self, stream: Sender, tl: Timeline, plan: Plan, commit: Callable[[float, Trajectory], T]
    ) -> T | None:
        """Plan a stop and splice it as soon as it can start (``commit`` under the lock);
        None when no attempt was in time."""

    @abstractmethod
    def run(self, host: StreamLoopHost) -> None:
        """The streaming thread: take feedback, keep the drives' buffer ahead, supervise,
        publish the state, until ``host.stopping`` is set or the inbox says stop (None)."""


class WallClock(Clock):
    """CLOCK_MONOTONIC, buffered drives, a loop on the feedback frames."""

    name = "wall"

    def __init__(self, cfg: ServiceConfig) -> None:
        super().__init__(cfg)
        #: A motion from rest starts later than the longest recent freeze.
        self.freezes = RecentFreezes()
        # Recent ptp planning times [s]: a replacement starts twice their upper quartile
        # after its request, so that it is ready before its first sample is due. Not the
        # slowest: one plan caught in a host freeze (~0.3 s) made every retarget after it
        # start 0.6 s late. Paths start from rest only, as soon as they are planned, and do
        # not count.
        self._plan_times: deque[float] = deque(maxlen=20)

    def now(self) -> float:
        return time.monotonic()

    def buffer(self, planned: bool) -> tuple[float, float]:
        ahead, refill = self.cfg.lookahead, self.cfg.refill
        if not planned:
            # Holding still with nothing planned: the buffer never holds less than the
            # lookahead, refilled in messages twice as long (half the refills: each costs
            # ~0.5 ms here, a tenth of the service's CPU at idle).
            return ahead + refill, 2 * refill
        return ahead, refill

    def heard_drives(self) -> None:
        pass  # real-time drives are judged by their feedback's age alone

    def drives_lost(self, feedback: Latest | None, now: float) -> str | None:
        if feedback is None:
            return "no feedback from the drives yet"
        age = now - feedback[3]
        return f"no feedback for {age:.3f} s" if age > self.cfg.feedback_timeout else None

    def schedule_motion(
        self,
        stream: Sender,
        tl: Timeline,
        plan: Plan,
        still_wanted: Callable[[], None],
        commit: Callable[[float, Trajectory], T],
        *,
        ptp: bool,
    ) -> tuple[T, float, Trajectory]:
        cfg, lock = self.cfg, stream.ctx.lock
        for attempt in range(4):  # a late plan is retried, each time further ahead
            typical = float(np.percentile(self._plan_times, 75)) if self._plan_times else 0.0
            margin = max(cfg.retarget_margin, 2.0 * typical)
            t_start = tl.grid(self.now() + margin * (1 + attempt))
            began = time.perf_counter()
            with lock:  # holding still, with nothing else planned after?
                resting = tl.segment_at(t_start) is None and not [
                    s for s in tl.segments if s.start > t_start
                ]
            idle_from = t_start if resting else None
            traj = plan(t_start)
            if ptp:  # retargets of a moving robot are ptp moves
                self._plan_times.append(time.perf_counter() - began)
            with lock:
                still_wanted()
                if idle_from is not None and tl.segment_at(idle_from) is None:
                    # From rest the plan does not depend on when it starts: start it as
                    # soon as possible after planning, however long that took (the first
                    # samples go out at once, well before they are due). Not before the
                    # timeline comes to rest (a motion may still run now that ends before
                    # idle_from). Later than the longest recent freeze: its first batch
                    # must reach the drives before it is due (see service.node.freezes).
                    lead = min(cfg.react + self.freezes.longest(), cfg.lookahead)
                    soonest = self.now() + lead
                    rest_from = max((g.end + cfg.dt for g in tl.segments), default=soonest)
                    t_start = tl.grid(max(soonest, rest_from))
                if self.now() < t_start - cfg.dt:
                    return commit(t_start, traj), t_start, traj
        raise PlanningFailedError("planning missed its deadline four times")

    def schedule_stop(
        self, stream: Sender, tl: Timeline, plan: Plan, commit: Callable[[float, Trajectory], T]
    ) -> T | None:
        cfg = self.cfg
        for attempt in range(6):  # each retry allows twice the time
            t_start = tl.grid(self.now() + cfg.react * 2**attempt)
            stop = plan(t_start)
            with stream.ctx.lock:
                if self.now() < t_start - cfg.dt:
                    return commit(t_start, stop)
        return None

    def run(self, host: StreamLoopHost) -> None:
        """It wakes for each frame of feedback (or after ``cfg.tick`` without one), takes
        what came, keeps the drives' buffer a lookahead ahead, supervises and publishes the
        state. One wake-up per frame, not a timer of its own as well: on a 2-core VM a
        wake-up costs more than the work it does. Holding still with nothing planned, once
        per ``cfg.rest_tick``."""
        realtime_thread()
        cfg, stream, sup, inbox = self.cfg, host.stream, host.supervisor, host.feedback_inbox
        next_state = -math.inf
        tick, idle = cfg.tick, False
        while not host.stopping.is_set():
            try:
                payloads = [inbox.get(timeout=cfg.tick)]
            except queue.Empty:
                payloads = []
            while True:  # and whatever else came meanwhile
                try:
                    payloads.append(inbox.get_nowait())
                except queue.Empty:
                    break
            if None in payloads:
                return
            woke = time.monotonic()
            self.freezes.woke(woke, usual=(cfg.rest_tick if idle else 0.0) + 1.5 * tick)
            try:
                sup.take_all([p for p in map(sup.parse, filter(None, payloads)) if p is not None])
                now = self.now()
                if stream.timeline is not None:
                    stream.send(now)
                    sup.supervise(now)
                    sup.finish(now)
                # At rest nothing changes: the state goes out at 10 Hz, not 50 (a fifth of
                # what the stream thread spent at idle went into it).
                tl = stream.timeline
                resting = sup.fault is None and (tl is None or tl.segment_at(now) is None)
                period = cfg.state_period * (5 if resting else 1)
                # Due times on a schedule, not a period after the last one: the stream
                # wakes at the feedback's pace (every 60 ms at rest), and 100 ms after
                # each would make 120 ms, 8 Hz.
                if now >= next_state - 1e-3:
                    host.publish_state(now)
                    next_state = max(next_state + period, now + period / 2)
                # Holding still with nothing planned (so nothing runs now either).
                planned = tl is not None and bool(tl.segments)
                idle = sup.fault is None and not sup.goals.settling and not planned
            except Exception:
                log.exception("streaming step failed")
                idle = False
            if idle:
                # Holding still with nothing planned: take the feedback frames two or three
                # at a time (every one is still checked). A wake-up costs more than the
                # work it does here: at one per frame the thread used 3.8 % of a core at
                # idle. A request does not wait for this: its handler sends the new
                # setpoints itself, and a motion from rest starts later than this.
                host.stopping.wait(max(0.0, woke + cfg.rest_tick - time.monotonic()))


class SimClock(Clock):
    """The drives' simulated time, a loop on each feedback in order."""

    name = "sim"

    def __init__(self, cfg: ServiceConfig) -> None:
        super().__init__(cfg)
        self.t = 0.0  # the time of the latest feedback processed [s]
        self.held = 0  # requests being planned: nothing more is sent, time waits
        self._heard = time.monotonic()  # wall time of the drives' latest sign of life

    def now(self) -> float:
        return self.t

    def buffer(self, planned: bool) -> tuple[float, float]:
        # Time waits for setpoints: a short lookahead, refilled a frame at a time.
        return self.cfg.sim_lookahead, self.cfg.sim_refill

    def may_send(self) -> bool:
        return self.held == 0

    def servo_react(self) -> float:
        return self.cfg.sim_lookahead

    def servo_start(self, now: float, sent_until: float, attempt: int) -> float:
        # After what was sent, never inside it: the drives may have had the budget to
        # play it already (the runner's next "run until" can overtake the plan on its way
        # to them), and what they play must not depend on which came first.
        return max(now, sent_until) + self.cfg.dt

    def supersedes_sent(self) -> bool:
        return False

    def heard_drives(self) -> None:
        self._heard = time.monotonic()

    def drives_lost(self, feedback: Latest | None, now: float) -> str | None:
        silent = time.monotonic() - self._heard
        if silent > self.cfg.sim_timeout:
            return f"no feedback or sign of the drives for {silent:.1f} s"
        return None

    def schedule_motion(
        self,
        stream: Sender,
        tl: Timeline,
        plan: Plan,
        still_wanted: Callable[[], None],
        commit: Callable[[float, Trajectory], T],
        *,
        ptp: bool,
    ) -> tuple[T, float, Trajectory]:
        """Plan with the stream held: the drives stop where the setpoints sent so far end,
        so the motion can start right after them, however long the plan takes."""
        cfg, lock = self.cfg, stream.ctx.lock
        with lock:
            self.held += 1
            t_start = tl.grid(max(self.now() + cfg.splice_margin, stream.sent_until + cfg.dt))
        try:
            traj = plan(t_start)
            with lock:
                still_wanted()
                return commit(t_start, traj), t_start, traj
        finally:
            with lock:
                self.held -= 1
                # Whatever came of the plan, the stream goes on: the drives wait for it
                # (a stop spliced meanwhile, e.g. a fault's, could not be sent while held).
                stream.send(self.now())

    def schedule_stop(
        self, stream: Sender, tl: Timeline, plan: Plan, commit: Callable[[float, Trajectory], T]
    ) -> T | None:
        # Time waits for the plan: start right after what was sent.
        with stream.ctx.lock:
            t_start = tl.grid(max(self.now(), stream.sent_until) + self.cfg.dt)
            return commit(t_start, plan(t_start))

    def run(self, host: StreamLoopHost) -> None:
        """One feedback at a time, in order (see the module docstring); while time stands
        still the service says it is alive every 0.5 s of wall time."""
        stream, sup, lock = host.stream, host.supervisor, host.stream.ctx.lock
        next_alive = 0.0
        next_state = -math.inf
        while True:
            try:
                payload = host.feedback_inbox.get(timeout=0.1)
            except queue.Empty:
                payload = b""
            if payload is None:
                return
            wall = time.monotonic()
            try:
                if wall >= next_alive:
                    host.say_alive("service", self.t)
                    next_alive = wall + 0.5
                parsed: Feedback | None = sup.parse(payload) if payload else None
                if payload:
                    self.heard_drives()
                idle = parsed is None or (
                    parsed[0].get("repeat")
                    and stream.timeline is not None
                    and parsed[1][-1] <= self.t
                )
                if idle:  # nothing new (a timeout, or the drives wait and say so)
                    if stream.timeline is not None:
                        with lock:  # whatever should have gone out, goes out now
                            stream.send(self.now())
                            sup.supervise(self.now())
                    continue
                assert parsed is not None
                msg, t, q, qd = parsed
                with lock:
                    self.t = max(self.t, float(t[-1]))
                    if msg.get("world_reset") is True:
                        host.new_world(msg, t, q, qd)
                        next_state = -math.inf
                    else:
                        sup.take(msg, t, q, qd)
                    now = self.t
                    stream.send(now)
                    sup.supervise(now)
                    sup.finish(now)
                    if now >= next_state:
                        host.publish_state(now)
                        next_state = now + self.cfg.state_period - 1e-9
            except Exception:
                log.exception("streaming step failed")


#: The clocks by their names (``ServiceConfig.clock``, ``--clock``).
CLOCKS: dict[str, type[Clock]] = {c.name: c for c in (WallClock, SimClock)}


def make_clock(cfg: ServiceConfig) -> Clock:
    """The clock ``cfg.clock`` names."""
    try:
        return CLOCKS[cfg.clock](cfg)
    except KeyError:
        raise ValueError(f"clock: {cfg.clock!r}, expected one of {sorted(CLOCKS)}") from None
