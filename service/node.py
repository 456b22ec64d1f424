"""The motion service: a zenoh node that plans requests, streams slider setpoints to the
drives, supervises what comes back and tells everyone what happens.

This file wires the rooms together: :mod:`service.stream` (the timeline and the setpoints),
:mod:`service.supervisor` (feedback, faults, how motions end, the state message),
:mod:`service.handlers` (the answers to requests), sharing :mod:`service.context`.

Threads: zenoh's callback threads only enqueue queries (a zenoh thread that waits, for a
plan or for the interpreter lock, holds up the network I/O of the setpoints too) and
deliver the feedback; one thread per queryable answers its queries in order; plans are
made in two child processes (:mod:`service.planning`: one for motions, one for checks),
so the interpreter lock stays free for the streaming thread, which publishes setpoints
with a short lookahead, the state at ~100 Hz, and runs the supervision (feedback timeout,
following error, the last-line guard). The timeline and the mode are shared under one
lock; requests that change the motion are serialized. Events are numbered, kept and
published by a thread of their own (:mod:`service.events`); how a motion ended is told
from the feedback (:mod:`service.outcomes`).

Two clocks (``ServiceConfig.clock``):

- ``wall``: the service clock is CLOCK_MONOTONIC; the stream wakes every tick and sends
  setpoints a lookahead ahead of now. The drives run in real time.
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
from service.context import NodeContext, Observer, ServiceConfig
from service.events import EventLog
from service.handlers import Commands
from service.planning import PlannerProcess
from service.protocol import encode, error_reply, internal_error_reply, keys
from service.realtime import realtime_thread
from service.stream import Stream
from service.supervisor import Supervisor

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
        # the streaming thread. Setpoints keep zenoh's default on the wall clock: congestion
        # control DROP (a busy subscriber's link lost some: measured gaps of 2-56 ms in
        # what the tests' recorder received, and setpoints the drives missed). On the sim
        # clock nothing may be lost: a lost batch would stop time.
        drop, block = zenoh.CongestionControl.DROP, zenoh.CongestionControl.BLOCK
        pub_cmd = session.declare_publisher(
            self.keys["cmd"], congestion_control=block if self.ctx.sim else drop
        )
        self._pub_state = session.declare_publisher(self.keys["state"], congestion_control=drop)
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
        on_feedback = self._feedback_inbox.put if self.ctx.sim else self._on_feedback
        self._entities: list[Any] = [
            session.declare_subscriber(self.keys["feedback"], self._sample_bytes(on_feedback)),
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
        query.reply(key, encode(reply))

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

    def _on_feedback(self, payload: bytes) -> None:
        """Wall clock: feedback is taken on zenoh's thread as it comes."""
        parsed = self.supervisor.parse(payload)
        if parsed is not None:
            self.supervisor.take(*parsed)

    # ---- the streaming thread --------------------------------------------------------

    def _publish_state(self, now: float) -> None:
        msg = self.supervisor.state_message(now)
        self._pub_state.put(encode(msg))
        self.ctx.observe("state", msg)

    def _stream_wall(self) -> None:
        """The stream on the wall clock: a tick every ``cfg.tick`` seconds."""
        realtime_thread()
        ctx, stream, sup = self.ctx, self.stream, self.supervisor
        next_tick = ctx.now()
        next_state = next_tick
        while not self._stop_event.is_set():
            now = ctx.now()
            try:
                if stream.timeline is not None:
                    stream.send(now)
                    sup.supervise(now)
                    sup.finish(now)
                if now >= next_state:
                    self._publish_state(now)
                    next_state = now + self.cfg.state_period
            except Exception:
                log.exception("streaming tick failed")
            next_tick += self.cfg.tick
            delay = next_tick - ctx.now()
            if delay > 0:
                time.sleep(delay)
            else:
                next_tick = ctx.now()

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
                    and parsed[1] <= ctx.sim_now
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
                    ctx.sim_now = max(ctx.sim_now, t)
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
