"""Servo mode on the service's side: sessions, the stream of targets, and its plans.

``{ns}/servo/start`` arms a session (:mod:`service.node.servo_session`); each valid
``{ns}/servo`` message then becomes a plan (:func:`planner.servo.follow`) spliced into the
timeline ``react`` after the message arrives, from the commanded state there, so the
command never jumps: the continuation towards the target and, after it, a jerk-limited
stop and rest. Every batch sent carries the ``servo_seq`` of the latest message it
answers. Messages are taken on a thread of their own, in order; when they come faster
than plans are made (``ServiceConfig.servo_period`` on the wall clock) the latest one is
planned and the others are only judged and counted.

A session ends (``servo_ended`` with the reason) on ``servo/stop`` or ``stop`` (after the
stop, at rest), on a fault, when a ptp motion replaces it, when a new session replaces
it, after :data:`~service.node.servo_session.IDLE_END` without a valid message, or when
the zenoh liveliness token its client holds (``{ns}/servo/alive/SESSION``,
:mod:`service.servo_client`) goes away.
``timeout`` without a valid message is ``servo_timeout``: the plan in force brakes by
itself then (it was made so), and the next message resumes from wherever the command is,
without a jump.

On the simulated clock a plan starts right after the setpoints already sent (as a motion
does: the drives may have played them), about ``sim_lookahead`` after its message, and
its pursuit predicts the target that far; a runner delivers messages while time stands
(:mod:`service.stack.servo_stream`), and then every run is the same to the bit.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np

from control.errors import InvalidRequestError
from planner.servo import Following, ServoTarget, follow
from planner.soft_limits import SoftLimits
from service.node.context import NodeContext
from service.node.servo_session import (
    IDLE_END,
    RejectedError,
    ServoSession,
    SessionSettings,
    StreamTarget,
)
from service.node.stream import Stream
from service.node.supervisor import Supervisor
from service.node.timeline import Segment
from service.protocol import FaultActiveError, decode_body

log = logging.getLogger("prrs.service")

#: servo_rejected is told at most this often [s of service time].
REJECTED_EVERY = 1.0


class ServoFollower:
    """Servo sessions of one service (see the module docstring)."""

    def __init__(
        self,
        ctx: NodeContext,
        stream: Stream,
        supervisor: Supervisor,
        soft_limits: Callable[[], SoftLimits | None],
    ) -> None:
        self.ctx, self.stream, self.supervisor = ctx, stream, supervisor
        self._soft = soft_limits
        self.session: ServoSession | None = None
        self.inbox: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        #: Messages taken so far (judged, and planned when valid): a runner on the
        #: simulated clock waits for this before it lets time run on.
        self.handled = 0
        #: The seq of the latest message planned (spliced and sent), or -1.
        self.planned_seq = -1
        self.totals: Counter[str] = Counter()  # received, dropped, stale, all sessions
        self._ending: list[tuple[float, str, str, dict[str, int]]] = []  # (t, id, why, counts)
        self._rejected_told = -math.inf
        self._last_plan = -math.inf  # wall time of the latest plan
        #: Sessions whose client's liveliness token went away (zenoh's thread puts them).
        self.gone: queue.SimpleQueue[str] = queue.SimpleQueue()
        supervisor.tickers.append(self.tick)
        supervisor.servo_state = self.state

    def on_token(self, key: str, alive: bool) -> None:
        """A liveliness token under ``{ns}/servo/alive`` came or went (zenoh's thread:
        only enqueue)."""
        if not alive:
            self.gone.put(key.rsplit("/", 1)[-1])

    def handlers(self) -> dict[str, Callable[[bytes], dict[str, Any]]]:
        return {"servo_start": self.start, "servo_stop": self.stop}

    # ---- requests ----------------------------------------------------------------------

    def react(self) -> float:
        """How long after a message arrives its plan takes over [s]."""
        return self.ctx.clock.servo_react()

    def start(self, body: bytes) -> dict[str, Any]:
        settings = SessionSettings.parse(decode_body(body))
        ctx = self.ctx
        with ctx.lock:
            if self.stream.timeline is None:
                raise FaultActiveError("no feedback from the drives yet: the service cannot move")
            fault = self.supervisor.fault
            if fault is not None:
                raise FaultActiveError(
                    f"fault active ({fault['code']}: {fault['message']}); stop and reset",
                    fault=fault,
                )
            self._end_now("replaced")
            self.planned_seq = -1
            session = ServoSession(settings, ctx.now())
            self.session = session
        react = self.react()
        ctx.emit("servo_started", None, session=session.id, input=settings.input,
                 timeout=settings.timeout, speed=settings.speed, react=react)  # fmt: skip
        return {"ok": True, "session": session.id, "timeout": settings.timeout, "react": react}

    def stop(self, body: bytes) -> dict[str, Any]:
        """``{}``: a jerk-limited stop to rest; the session ends there."""
        d = decode_body(body)
        if d != {}:
            raise InvalidRequestError("servo/stop: expected {}", field="body")
        if self.stream.timeline is None:
            raise FaultActiveError("no feedback from the drives yet: nothing is moving")
        session = self.session
        t_start, duration = self.supervisor.stop("servo_stop")
        self.end_after_stop(t_start + duration)
        return {"ok": True, "session": None if session is None else session.id,
                "starts_at": t_start, "duration": duration}  # fmt: skip

    def end_after_stop(self, at: float) -> None:
        """A stop was spliced (``servo/stop`` or ``stop``): the session takes no more
        messages and ends when the stop is at rest, at ``at``."""
        with self.ctx.lock:
            s = self.session
            if s is not None:
                self.session = None
                self._ending.append((at, s.id, "stopped", s.counters()))

    def end_for_motion(self) -> None:
        """A motion replaces the session (told before its motion_started)."""
        with self.ctx.lock:
            self._end_now("replaced_by_motion")

    def start_over(self) -> None:
        """A new simulated world: no session, nothing pending, counters kept."""
        with self.ctx.lock:
            self.session = None
            self._ending = []
            self.planned_seq = -1

    def _end_now(self, reason: str) -> None:
        s = self.session
        if s is None:
            return
        self.session = None
        self.ctx.emit("servo_ended", None, session=s.id, reason=reason, **s.counters())

    # ---- the stream --------------------------------------------------------------------

    def run(self, stopping: threading.Event) -> None:
        """The servo thread: take the messages in order; plan the latest valid one."""
        while not stopping.is_set():
            try:
                first = self.inbox.get(timeout=0.1)
            except queue.Empty:
                continue
            if first is None:
                return
            payloads = [first]
            wall = self.ctx.cfg.clock == "wall"
            if wall:  # plans at most every servo_period: take what came meanwhile too
                wait = self._last_plan + self.ctx.cfg.servo_period - time.monotonic()
                if wait > 0:
                    stopping.wait(wait)
            while True:
                try:
                    nxt = self.inbox.get_nowait()
                except queue.Empty:
                    break
                if nxt is None:
                    return
                payloads.append(nxt)
            try:
                self.take(payloads)
            except Exception:  # a bug must not end the stream's thread
                log.exception("servo message failed")

    def take(self, payloads: list[bytes]) -> None:
        """Judge ``payloads`` in order and plan the latest valid one."""
        ctx = self.ctx
        latest: StreamTarget | None = None
        try:
            with ctx.lock:
                now = ctx.now()
                s = self.session
                for p in payloads:
                    self.totals["received"] += 1
                    if s is None:
                        self.totals["dropped"] += 1
                        continue
                    try:
                        latest = s.take(p, now)
                    except RejectedError as why:
                        self.totals["dropped"] += 1
                        self.totals["stale"] += why.reason == "stale"
                        log.debug("servo message dropped: %s", why)
            if s is not None and latest is not None:
                self._last_plan = time.monotonic()
                self._plan(s, latest)
        finally:
            with ctx.lock:
                self.handled += len(payloads)

    def _plan(self, s: ServoSession, target: StreamTarget) -> None:
        ctx, cfg, stream = self.ctx, self.ctx.cfg, self.stream
        tl = stream.timeline
        assert tl is not None
        for attempt in range(3):  # a plan late for its start is made again, later
            with ctx.lock:
                now = ctx.now()
                t_s = tl.grid(ctx.clock.servo_start(now, stream.sent_until, attempt))
                state = tl.state_at(t_s)
                soft = self._soft()
            velocity = target.velocity
            if target.position is None:  # twist of the tool origin → of the platform origin
                r = state.rotation @ s.settings.frames.tool_position
                velocity = np.concatenate([velocity[:3] - np.cross(velocity[3:], r), velocity[3:]])
            # The pursuit lasts one stream period after the plan could next be replaced
            # (react after the next message): until then the plan is the one in force.
            hold = target.period if target.period > 0.0 else 0.0
            goal = ServoTarget(target.position, target.rotation, velocity, t_s - target.arrived,
                               hold, s.settings.timeout, target.acceleration)  # fmt: skip
            plan = follow(ctx.robot, state, goal, speed=s.settings.speed, soft=soft,
                          dt=cfg.dt, model=cfg.model)  # fmt: skip
            with ctx.lock:
                if self.session is not s or self.supervisor.fault is not None:
                    return
                if ctx.now() >= t_s - cfg.dt and cfg.clock == "wall":
                    continue
                self._commit(s, target, plan, t_s)
            stream.send(ctx.now(), through=t_s)
            return
        log.warning("servo plan for seq %d missed its start three times", target.seq)

    def _commit(self, s: ServoSession, target: StreamTarget, plan: Following, t_s: float) -> None:
        """Under the lock: splice the plan (None: keep the one in force) and tell of a
        limit that now moves or stops the command, or no longer does."""
        if s.timed_out:
            s.timed_out = False
        if plan.trajectory is not None:
            self.planned_seq = target.seq
            seg = Segment(plan.trajectory, t_s, None, servo_seq=target.seq)
            replaced = self.stream.splice([seg])
            if any(r.motion_id is not None for r in replaced):
                self.supervisor.replaced(replaced, "servo", t_s)
            # the commanded pose of the diagnostics (platform/pose_cmd), against the targets
            self.ctx.observe("plan", {"motion_id": None, "start": t_s,
                                      "trajectory": plan.trajectory})  # fmt: skip
        limited = None
        if plan.limited is not None:
            limited = {"limit": plan.limited.limit, "axis": plan.limited.axis}
        if limited != s.limited:
            s.limited = limited
            if limited is not None:
                self.ctx.emit("servo_limited", None, session=s.id, seq=target.seq, **limited)

    # ---- time ---------------------------------------------------------------------------

    def tick(self, now: float) -> None:
        """On the streaming thread, each step: timeouts, the idle end, a fault's end, the
        ends after stops, and the rejected messages' report."""
        ctx = self.ctx
        with ctx.lock:
            for item in [e for e in self._ending if e[0] <= now]:
                self._ending.remove(item)
                _, sid, why, counts = item
                ctx.emit("servo_ended", None, session=sid, reason=why, **counts)
            s = self.session
            gone = set()
            while not self.gone.empty():
                gone.add(self.gone.get_nowait())
            if s is None:
                return
            if s.id in gone:
                self._end_now("client_gone")
                return
            if self.supervisor.fault is not None:
                self._end_now("fault")
                return
            if (
                not s.timed_out
                and s.latest is not None
                and now >= s.last_valid + s.settings.timeout
            ):
                s.timed_out = True
                ctx.emit("servo_timeout", None, session=s.id, seq=s.last_seq,
                         after=s.settings.timeout)  # fmt: skip
            if now >= max(s.started, s.last_valid) + IDLE_END:
                self._end_now("idle")
                return
            if s.pending and now >= self._rejected_told + REJECTED_EVERY:
                report = s.rejected_report()
                self._rejected_told = now
                ctx.emit("servo_rejected", None, session=s.id, **(report or {}))

    # ---- what the state and the status say ----------------------------------------------

    def state(self) -> dict[str, Any] | None:
        """``state.servo``: the session, the latest seq and target, the limit in force."""
        s = self.session
        if s is None:
            return None
        target = None if s.latest is None else s.latest.raw
        return {"session": s.id, "seq": None if s.last_seq < 0 else s.last_seq,
                "target": target, "limited": s.limited}  # fmt: skip

    def status(self) -> dict[str, int]:
        """The counts of ``status.servo``: messages received, dropped and (of those) stale,
        over every session of this service."""
        return {k: int(self.totals[k]) for k in ("received", "dropped", "stale")}
