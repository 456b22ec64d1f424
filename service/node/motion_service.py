"""The motion service: a zenoh node that plans requests, streams slider setpoints to the
drives, supervises what comes back and tells everyone what happens.

This file wires the rooms together on a zenoh session: :mod:`service.node.stream` (the
timeline and the setpoints), :mod:`service.node.supervisor` (feedback, faults, how motions
end, the state message), :mod:`service.node.handlers` (the answers to requests), run by
the streaming loop of the :mod:`service.node.clock`, sharing :mod:`service.node.context`.

Threads: zenoh's callback threads only enqueue queries and feedback, and never take the
service's lock: a zenoh thread that waits (for a plan, or for the lock while the
streaming thread publishes setpoints) holds up the network I/O of the setpoints too
(measured: a put blocked 31 ms while the first feedback's callback waited for the lock);
one thread per queryable answers its queries in order; plans are made in two child
processes (:mod:`service.node.planning`: one for motions, one for checks), so the
interpreter lock stays free for the streaming thread, which keeps the drives' setpoint
buffer filled, publishes the state at ~50 Hz (10 Hz at rest), and runs the supervision
(feedback timeout, following error, the last-line guard). The timeline and the mode are
shared under one lock; requests that change the motion are serialized. Events are
numbered, kept and published by a thread of their own (:mod:`service.node.events`); how a
motion ended is told from the feedback (:mod:`service.node.outcomes`). Which clock it runs
on (``ServiceConfig.clock``, wall or simulated) is :mod:`service.node.clock`'s alone.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from functools import partial
from typing import Any

import zenoh

from control.errors import InvalidRequestError
from control.robot import Robot
from service.node.clock import make_clock
from service.node.config import ServiceConfig
from service.node.context import NodeContext, Observer
from service.node.events import EventLog
from service.node.handlers import Commands
from service.node.planning import PlannerProcess, prepare
from service.node.servo_follower import ServoFollower
from service.node.stream import Stream
from service.node.supervisor import Supervisor
from service.protocol import alive_who, answer, encode, encode_stream, keys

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
        planners: tuple[PlannerProcess, PlannerProcess] | None = None,
    ) -> None:
        """``observers`` are called as ``fn(kind, message)`` with kind "cmd", "state",
        "event", "feedback" (the protocol messages) or "plan" (``{"motion_id", "start",
        "trajectory"}``), on the thread that made the message: they must only enqueue.
        ``planners``: the workers for motions and checks, from
        :func:`~service.node.planning.prepare` in a process
        that had no thread yet (forked, fast); by default they are spawned here."""
        cfg = config or ServiceConfig()
        if planners is None:
            planners = prepare(robot, cfg, fork=False)
        self.robot, self.session, self.cfg = robot, session, cfg
        self.keys = keys(robot_id)
        clock = make_clock(cfg)
        events = EventLog(session, self.keys["events"])
        self.ctx = NodeContext(robot, cfg, clock, events, observers or [])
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
        self._planner, self._checker = planners
        answer = Commands(self.ctx, self.stream, self.supervisor, self._planner, self._checker)
        self._commands = answer
        self.servo = ServoFollower(self.ctx, self.stream, self.supervisor,
                                   lambda: answer.soft_limits)  # fmt: skip
        answer.servo = self.servo
        handlers = answer.handlers() | self.servo.handlers()
        self.stopping = threading.Event()
        self.feedback_inbox: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self._inboxes: dict[str, queue.SimpleQueue[zenoh.Query | None]] = {
            name: queue.SimpleQueue() for name in handlers
        }
        self._entities: list[Any] = [
            session.declare_subscriber(
                self.keys["feedback"], self._sample_bytes(self.feedback_inbox.put)
            ),
            session.declare_subscriber(self.keys["alive"], self._on_alive),
            session.declare_subscriber(
                self.keys["servo"], self._sample_bytes(self.servo.inbox.put)
            ),
            session.liveliness().declare_subscriber(
                f"{self.keys['servo']}/alive/*",
                lambda s: self.servo.on_token(str(s.key_expr), s.kind == zenoh.SampleKind.PUT),
            ),
        ] + [session.declare_queryable(self.keys[n], box.put) for n, box in self._inboxes.items()]
        loop = threading.Thread(target=clock.run, args=(self,), name="prrs-stream", daemon=True)
        servo = threading.Thread(
            target=self.servo.run, args=(self.stopping,), name="prrs-servo", daemon=True
        )
        self._threads = [loop, servo]
        self._threads += [
            threading.Thread(target=self._serve, args=(n, fn), name=f"prrs-{n}", daemon=True)
            for n, fn in handlers.items()
        ]

    @property
    def fault(self) -> dict[str, str] | None:
        return self.supervisor.fault

    def now(self) -> float:
        """The service clock [s] (see :meth:`NodeContext.now`)."""
        return self.ctx.now()

    # ---- lifecycle -------------------------------------------------------------------

    def start(self) -> None:
        for th in self._threads:
            th.start()

    def close(self) -> None:
        self.stopping.set()
        for e in self._entities:
            e.undeclare()
        self.feedback_inbox.put(None)
        self.servo.inbox.put(None)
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
        inbox, key = self._inboxes[name], self.keys[name]
        while (query := inbox.get()) is not None:
            try:
                answer(query, key, partial(self._handle, name, fn, query), log)
            except Exception:  # e.g. the client is gone: nothing to answer
                log.exception("reply on %s failed", name)

    def _handle(
        self, name: str, fn: Callable[[bytes], dict[str, Any]], query: zenoh.Query, raw: bytes
    ) -> dict[str, Any]:
        key = self.keys[name]
        if (
            name in ("motion", "check", "reset", "config", "servo_start")
            and str(query.key_expr) != key
        ):
            # A wildcard reaches every queryable at once: it must not start a motion
            # (reset a fault, change a setting) as a side effect. Stop, status,
            # config/read and travel are always safe.
            raise InvalidRequestError(
                f"{name} is answered only on its exact key {key!r}, not on {str(query.key_expr)!r}",
                field="key_expr",
            )
        return fn(raw)

    # ---- feedback --------------------------------------------------------------------

    @staticmethod
    def _sample_bytes(fn: Callable[[bytes], None]) -> Callable[[zenoh.Sample], None]:
        return lambda sample: fn(sample.payload.to_bytes())

    def _on_alive(self, sample: zenoh.Sample) -> None:
        if alive_who(sample.payload.to_bytes()) == "drives":
            self.ctx.clock.heard_drives()

    # ---- what the streaming loop publishes (see service.node.clock) ------------------

    def publish_state(self, now: float) -> None:
        msg = self.supervisor.state_message(now)
        self._pub_state.put(encode_stream(msg))
        self.ctx.observe("state", msg)

    def new_world(self, msg: dict[str, Any], t: Any, q: Any, qd: Any) -> None:
        """The simulated drives started the world over (``{ns}/sim/reset``; their feedback
        says ``world_reset``): forget every fault, brake, motion, soft limit and hold, as a
        service that just started, and hold where this first feedback of the new world
        says. Only the simulated clock calls this."""
        with self.ctx.lock:
            self.stream.start_over()
            self.supervisor.start_over()
            self._commands.soft_limits = None
            self.servo.start_over()
            self.supervisor.take(msg, t, q, qd)
        self.ctx.emit("world_reset", None, origin=float(t[-1]))

    def say_alive(self, who: str, t: float) -> None:
        """``{ns}/alive``: liveness while simulated time stands still."""
        self._pub_alive.put(encode({"who": who, "t": t}))
