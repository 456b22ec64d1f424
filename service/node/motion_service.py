"""The motion service: a zenoh node that plans requests, streams slider setpoints to the
drives, supervises what comes back and tells everyone what happens.

This file wires the rooms together: :mod:`service.node.stream` (the timeline and the setpoints),
:mod:`service.node.supervisor` (feedback, faults, how motions end, the state message),
:mod:`service.node.handlers` (the answers to requests), sharing :mod:`service.node.context`.

Threads: zenoh's callback threads only enqueue queries and feedback, and never take the
service's lock: a zenoh thread that waits (for a plan, or for the lock while the
streaming thread publishes setpoints) holds up the network I/O of the setpoints too
(measured: a put blocked 31 ms while the first feedback's callback waited for the lock);
one thread per queryable answers its queries in order; plans are made in two child
processes (:mod:`service.node.planning`: one for motions, one for checks), so the interpreter
lock stays free for the streaming thread, which keeps the drives' setpoint buffer
filled, publishes the state at ~50 Hz (10 Hz at rest), and runs the supervision (feedback
timeout, following error, the last-line guard). The timeline and the mode are shared
under one lock; requests that change the motion are serialized. Events are numbered,
kept and published by a thread of their own (:mod:`service.node.events`); how a motion ended
is told from the feedback (:mod:`service.node.outcomes`).

Two clocks (``ServiceConfig.clock``):

- ``wall``: the service clock is CLOCK_MONOTONIC; the stream wakes for each frame of
  feedback and keeps the drives' setpoint buffer a lookahead ahead of now. The drives run
  in real time.
- ``sim``: the drives own time (:mod:`service.drives.lockstep`). ``now`` is the time of the
  latest feedback processed; the stream is driven by feedback, one thread in feedback
  order, sending setpoints up to the lookahead ahead of it. While a request is planned,
  nothing more is sent, so the simulated world waits for the plan and a motion's start
  time does not depend on how long the plan took in wall time. Only the dead-peer
  timeout (``sim_timeout``) reads the wall clock.
"""

from __future__ import annotations

import json
import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

from control.errors import InvalidRequestError, PrrsError
from control.robot import Robot
from planner.ptp import plan_stop
from planner.request import parse_request
from planner.trajectory import PlatformState
from service.node.context import NodeContext, Observer, ServiceConfig
from service.node.events import EventLog
from service.node.handlers import Commands
from service.node.planning import PlannerProcess
from service.node.stream import Stream
from service.node.supervisor import Supervisor
from service.protocol import (
    encode,
    encode_reply,
    encode_stream,
    error_reply,
    internal_error_reply,
    keys,
)
from service.realtime import realtime_thread

log = logging.getLogger("prrs.service")

__all__ = ["MotionService", "ServiceConfig"]


class MotionService:
    """The service for one robot on an open zenoh session (see the module docstring)."""

    def __init__(
        self,
        robot: Robot,
        session: zenoh.Session,
        robot_id: str,
        config: ServiceConfig | None = None,
        *,
        observers: list[Observer] | None = None,
    ) -> None:
        """``observers`` are called as ``fn(kind, message)`` with kind "cmd", "state",
        "event", "feedback" (the protocol messages) or "plan" (``{"motion_id", "start",
        "trajectory"}``), on the thread that made the message: they must only enqueue."""
        cfg = config or ServiceConfig()
        self.robot, self.session, self.cfg = robot, session, cfg
        self.keys = keys(robot_id)
        self.ctx = NodeContext(robot, cfg, EventLog(session, self.keys["events"]), observers or [])
        # Observers' messages (state) are dropped on a congested link rather than hold up
        # the streaming thread. Setpoints are never dropped (congestion control BLOCK): the
        # drives buffer them, and a batch lost from the middle of the buffer would leave a
        # hole that brakes them (measured with DROP: the first refill's burst of 13
        # messages lost some, and the drives braked 21 ms later). On the sim clock a lost
        # batch would stop time.
        block = zenoh.CongestionControl.BLOCK
        pub_cmd = session.declare_publisher(self.keys["cmd"], congestion_control=block)
        self._pub_state = session.declare_publisher(
            self.keys["state"], congestion_control=zenoh.CongestionControl.DROP
        )
        self._pub_alive = session.declare_publisher(self.keys["alive"])
        self.stream = Stream(self.ctx, pub_cmd)
        self.supervisor = Supervisor(self.ctx, self.stream)
        # Checks are advisory: they plan in a process of their own, below the motions'.
        self._planner = PlannerProcess(robot, dt=cfg.dt, model=cfg.model)
        self._checker = PlannerProcess(robot, dt=cfg.dt, model=cfg.model, nice=5)
        answer = Commands(self.ctx, self.stream, self.supervisor, self._planner, self._checker)
        handlers = answer.handlers()
        self._stop_event = threading.Event()
        self._feedback_inbox: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self._inboxes: dict[str, queue.SimpleQueue[zenoh.Query | None]] = {
            name: queue.SimpleQueue() for name in handlers
        }
        self._entities: list[Any] = [
            session.declare_subscriber(
                self.keys["feedback"], self._sample_bytes(self._feedback_inbox.put)
            ),
            session.declare_subscriber(self.keys["alive"], self._on_alive),
        ] + [session.declare_queryable(self.keys[n], box.put) for n, box in self._inboxes.items()]
        stream = self._stream_sim if self.ctx.sim else self._stream_wall
        self._threads = [threading.Thread(target=stream, name="prrs-stream", daemon=True)]
        self._threads += [
            threading.Thread(target=self._serve, args=(n, fn), name=f"prrs-{n}", daemon=True)
            for n, fn in handlers.items()
        ]
        self._warm_up()

    @property
    def fault(self) -> dict[str, str] | None:
        return self.supervisor.fault

    def now(self) -> float:
        """The service clock [s] (see :meth:`NodeContext.now`)."""
        return self.ctx.now()

    def _warm_up(self) -> None:
        """Plan a stop once before serving (stops are planned here, never behind a motion in
        the planner process): the first plan of a process pays for caches and imports."""
        rest = PlatformState.at_rest(self.robot.home)
        target = {"position": list(np.add(self.robot.home.position, [0.0, 1e-3, 0.0]))}
        move = self._planner.plan(parse_request({"kind": "ptp", "target": target}), rest)
        plan_stop(self.robot, move.state(len(move.t) // 2))

    # ---- lifecycle -------------------------------------------------------------------

    def start(self) -> None:
        for th in self._threads:
            th.start()

    def close(self) -> None:
        self._stop_event.set()
        for e in self._entities:
            e.undeclare()
        self._feedback_inbox.put(None)
        for box in self._inboxes.values():
            box.put(None)
        for th in self._threads:
            if th.is_alive():
                th.join(timeout=2.0)
        self._planner.close()
        self._checker.close()
        self.ctx.events.close()

    # ---- queries ---------------------------------------------------------------------

    def _serve(self, name: str, fn: Callable[[bytes], dict[str, Any]]) -> None:
        """Answer the queries of one queryable in order of arrival, each exactly once."""
        inbox = self._inboxes[name]
        while (query := inbox.get()) is not None:
            with query:  # leaving it finalizes the query: the client's get returns
                try:
                    self._answer(name, fn, query)
                except Exception:  # e.g. the client is gone: nothing to answer
                    log.exception("reply on %s failed", name)

    def _answer(self, name: str, fn: Callable[[bytes], dict[str, Any]], query: zenoh.Query) -> None:
        key = self.keys[name]
        try:
            if name in ("motion", "check", "reset", "config") and str(query.key_expr) != key:
                # A wildcard reaches every queryable at once: it must not start a motion
                # (reset a fault, change a setting) as a side effect. Stop, status,
                # config/read and travel are always safe.
                raise InvalidRequestError(
                    f"{name} is answered only on its exact key {key!r}, not on "
                    f"{str(query.key_expr)!r}",
                    field="key_expr",
                )
            payload = query.payload.to_bytes() if query.payload is not None else b""
            reply = fn(payload)
        except PrrsError as exc:
            reply = error_reply(exc)
        except Exception as exc:  # a bug: reply, log, keep serving
            log.exception("query on %s failed", key)
            reply = internal_error_reply(exc)
        query.reply(key, encode_reply(reply))

    # ---- feedback --------------------------------------------------------------------

    @staticmethod
    def _sample_bytes(fn: Callable[[bytes], None]) -> Callable[[zenoh.Sample], None]:
        return lambda sample: fn(sample.payload.to_bytes())

    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            who = json.loads(sample.payload.to_bytes()).get("who")
        except (ValueError, AttributeError, RecursionError):
            return
        if who == "drives":
            self.supervisor.heard = time.monotonic()

    # ---- the streaming thread --------------------------------------------------------

    def _publish_state(self, now: float) -> None:
        msg = self.supervisor.state_message(now)
        self._pub_state.put(encode_stream(msg))
        self.ctx.observe("state", msg)

    def _stream_wall(self) -> None:
        """The stream on the wall clock: it wakes for each frame of feedback (or after
        ``cfg.tick`` without one), takes what came, keeps the drives' buffer a lookahead
        ahead, supervises and publishes the state. One wake-up per frame, not a timer of
        its own as well: on this 2-core VM a wake-up costs more than the work it does.
        Holding still with nothing planned, once per ``cfg.rest_tick``."""
        realtime_thread()
        ctx, stream, sup, inbox = self.ctx, self.stream, self.supervisor, self._feedback_inbox
        next_state = -math.inf
        tick, idle = self.cfg.tick, False
        while not self._stop_event.is_set():
            try:
                payloads = [inbox.get(timeout=self.cfg.tick)]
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
            stream.freezes.woke(woke, usual=(self.cfg.rest_tick if idle else 0.0) + 1.5 * tick)
            try:
                sup.take_all([p for p in map(sup.parse, filter(None, payloads)) if p is not None])
                now = ctx.now()
                if stream.timeline is not None:
                    stream.send(now)
                    sup.supervise(now)
                    sup.finish(now)
                # At rest nothing changes: the state goes out at 10 Hz, not 50 (a fifth of
                # what the stream thread spent at idle went into it).
                tl = stream.timeline
                resting = sup.fault is None and (tl is None or tl.segment_at(now) is None)
                period = self.cfg.state_period * (5 if resting else 1)
                # Due times on a schedule, not a period after the last one: the stream
                # wakes at the feedback's pace (every 60 ms at rest), and 100 ms after
                # each would make 120 ms, 8 Hz.
                if now >= next_state - 1e-3:
                    self._publish_state(now)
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
                self._stop_event.wait(max(0.0, woke + self.cfg.rest_tick - time.monotonic()))

    def _stream_sim(self) -> None:
        """The stream on the sim clock: one feedback at a time, in order (see the module)."""
        ctx, stream, sup = self.ctx, self.stream, self.supervisor
        next_alive = 0.0
        next_state = -math.inf
        while True:
            try:
                payload = self._feedback_inbox.get(timeout=0.1)
            except queue.Empty:
                payload = b""
            if payload is None:
                return
            wall = time.monotonic()
            try:
                if wall >= next_alive:
                    self._pub_alive.put(encode({"who": "service", "t": ctx.sim_now}))
                    next_alive = wall + 0.5
                parsed = sup.parse(payload) if payload else None
                if payload:
                    sup.heard = wall
                idle = parsed is None or (
                    parsed[0].get("repeat")
                    and stream.timeline is not None
                    and parsed[1][-1] <= ctx.sim_now
                )
                if idle:  # nothing new (a timeout, or the drives wait and say so)
                    if stream.timeline is not None:
                        with ctx.lock:  # whatever should have gone out, goes out now
                            stream.send(ctx.now())
                            sup.supervise(ctx.now())
                    continue
                assert parsed is not None
                msg, t, q, qd = parsed
                with ctx.lock:
                    ctx.sim_now = max(ctx.sim_now, float(t[-1]))
                    sup.take(msg, t, q, qd)
                    now = ctx.sim_now
                    stream.send(now)
                    sup.supervise(now)
                    sup.finish(now)
                    if now >= next_state:
                        self._publish_state(now)
                        next_state = now + self.cfg.state_period - 1e-9
            except Exception:
                log.exception("streaming step failed")
