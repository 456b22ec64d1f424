"""The motion service: a zenoh node that plans requests, streams slider setpoints to the
drives, supervises what comes back and tells everyone what happens.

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
import uuid
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zenoh

from control.errors import InvalidRequestError, PlanningFailedError, PrrsError
from control.kinematics import forward_kinematics
from control.robot import Robot
from planner.ptp import plan_stop
from planner.request import MotionRequest, decode_json, parse_request
from planner.trajectory import PlatformState, Trajectory
from service.events import EventLog
from service.guard import Guard
from service.outcomes import GoalMonitor, GoalTolerance
from service.planning import PlannerProcess
from service.protocol import (
    FaultActiveError,
    encode,
    error_reply,
    internal_error_reply,
    keys,
    pose_dict,
)
from service.realtime import realtime_thread
from service.sent import SentHistory
from service.timeline import Segment, Timeline

log = logging.getLogger("prrs.service")


@dataclass(frozen=True)
class ServiceConfig:
    """Timing and supervision settings of the service [SI]."""

    dt: float = 1e-3  # setpoint period
    lookahead: float = 0.020  # how far ahead of now setpoints are sent (≤ 20 ms)
    tick: float = 0.004  # streaming period
    state_period: float = 0.010  # ~100 Hz state messages
    splice_margin: float = 0.030  # a replacement starts this far after the request
    feedback_timeout: float = 0.250  # feedback older than this while enabled: fault (a shared
    # 2-core machine stalls Python processes for 100 ms now and then; a real drive bus
    # would allow far less)
    following_error_limit: float = 0.005  # [m] on any slider: fault
    model: str = "complete"
    clock: str = "wall"  # "wall" or "sim" (see the module docstring)
    sim_timeout: float = 5.0  # sim clock: wall seconds without a sign of the drives: fault
    goal: GoalTolerance = field(default_factory=GoalTolerance)


class MotionService:
    """The service for one robot on an open zenoh session (see the module docstring)."""

    def __init__(
        self,
        robot: Robot,
        session: zenoh.Session,
        robot_id: str,
        config: ServiceConfig | None = None,
        *,
        observers: list[Callable[[str, dict[str, Any]], None]] | None = None,
    ) -> None:
        """``observers`` are called as ``fn(kind, message)`` with kind "cmd", "state",
        "event", "feedback" (the protocol messages) or "plan" (``{"motion_id", "start",
        "trajectory"}``), on the thread that made the message: they must only enqueue."""
        self.robot, self.session, self.cfg = robot, session, config or ServiceConfig()
        self.keys = keys(robot_id)
        self.observers = observers or []
        self._lock = threading.RLock()
        self._command_lock = threading.Lock()
        # Checks are advisory: they plan in a process of their own, below the motions'.
        self._planner = PlannerProcess(robot, dt=self.cfg.dt, model=self.cfg.model)
        self._checker = PlannerProcess(robot, dt=self.cfg.dt, model=self.cfg.model, nice=5)
        self._stop_event = threading.Event()
        self.sim = self.cfg.clock == "sim"
        self._sim_now = 0.0  # sim clock: the time of the latest feedback processed
        self._heard = time.monotonic()  # sim clock: wall time of the drives' latest message
        self._held = 0  # sim clock: requests being planned; the stream sends nothing more
        self._feedback_inbox: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self.goals = GoalMonitor(robot, self.cfg.goal)
        self._failed: dict[str, dict[str, str]] = {}  # motion id → why, for a fault's
        self.timeline: Timeline | None = None  # until the first feedback arrives
        self.guard = Guard(robot, self.cfg.dt)
        self.fault: dict[str, str] | None = None
        self._feedback: tuple[float, np.ndarray, np.ndarray, float] | None = None
        self._pose_estimate: tuple[np.ndarray, np.ndarray] | None = None
        self._sent_until = 0.0
        self._seq = 0
        self._sent = SentHistory(self.cfg.dt)  # for following error and rewinds
        self._stops_pending: list[tuple[float, str]] = []  # (end time, reason) of stops
        # A fault found off the streaming thread, tripped (stop planned) on it:
        self._pending_fault: tuple[str, str, dict[str, Any]] | None = None
        self._drives_braked = False  # as the drives last reported (trip on the edge only)
        self._epoch = 0  # counts stops: a motion planned across a stop is not started
        # Recent ptp planning times [s]: a replacement starts twice their upper quartile
        # after its request, so that it is ready before its first sample is due; a plan that
        # is late anyway is retried further ahead. Not the slowest: one plan caught in a
        # host freeze (~0.3 s) made every retarget after it start 0.6 s late. Paths start
        # from rest only, as soon as they are planned, and do not count.
        self._plan_times: deque[float] = deque(maxlen=20)
        # Observers' messages (state, events) are dropped on a congested link rather than
        # hold up the streaming thread. Setpoints keep zenoh's defaults: sent express with
        # congestion control DROP, a busy subscriber's link lost some (measured: gaps of
        # 2-56 ms in what the tests' recorder received, and setpoints the drives missed).
        # On the sim clock nothing may be lost: a lost batch would stop time.
        drop, block = zenoh.CongestionControl.DROP, zenoh.CongestionControl.BLOCK
        self._pub_cmd = session.declare_publisher(  # DROP is zenoh's default for puts
            self.keys["cmd"], congestion_control=block if self.sim else drop
        )
        self._pub_state = session.declare_publisher(self.keys["state"], congestion_control=drop)
        self._pub_alive = session.declare_publisher(self.keys["alive"])
        self.events = EventLog(session, self.keys["events"])
        answer = {
            "motion": self._motion,
            "check": self._check,
            "stop": self._stop,
            "reset": self._reset,
            "status": self._status,
            "recent": self._recent,
        }
        self._inboxes: dict[str, queue.SimpleQueue[zenoh.Query | None]] = {
            name: queue.SimpleQueue() for name in answer
        }
        on_feedback = self._feedback_inbox.put if self.sim else self._on_feedback
        self._entities: list[Any] = [
            session.declare_subscriber(self.keys["feedback"], self._sample_bytes(on_feedback)),
            session.declare_subscriber(self.keys["alive"], self._on_alive),
        ] + [session.declare_queryable(self.keys[n], box.put) for n, box in self._inboxes.items()]
        stream = self._stream_sim if self.sim else self._stream
        self._threads = [threading.Thread(target=stream, name="prrs-stream", daemon=True)]
        self._threads += [
            threading.Thread(target=self._serve, args=(n, fn), name=f"prrs-{n}", daemon=True)
            for n, fn in answer.items()
        ]
        self._warm_up()

    def _warm_up(self) -> None:
        """Plan a stop once before serving (stops are planned here, never behind a motion in
        the planner process): the first plan of a process pays for caches and imports."""
        rest = PlatformState.at_rest(self.robot.home)
        target = {"position": list(np.add(self.robot.home.position, [0.0, 1e-3, 0.0]))}
        move = self._planner.plan(parse_request({"kind": "ptp", "target": target}), rest)
        plan_stop(self.robot, move.state(len(move.t) // 2))

    # ---- lifecycle -------------------------------------------------------------------

    def now(self) -> float:
        """The service clock [s]: CLOCK_MONOTONIC, shared by the processes of one host, or
        on the sim clock the time of the latest feedback processed."""
        return self._sim_now if self.sim else time.monotonic()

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
        self.events.close()

    # ---- publishing ------------------------------------------------------------------

    def _emit(self, event: str, motion_id: str | None, **detail: Any) -> None:
        msg = {"t": self.now(), "event": event, "motion_id": motion_id, "detail": detail}
        msg = self.events.emit(msg)
        log.info("event %s %s %s", event, motion_id, detail)
        self._observe("event", msg)

    @staticmethod
    def _sample_bytes(fn: Callable[[bytes], None]) -> Callable[[zenoh.Sample], None]:
        return lambda sample: fn(sample.payload.to_bytes())

    def _observe(self, kind: str, msg: dict[str, Any]) -> None:
        for fn in self.observers:
            try:
                fn(kind, msg)
            except Exception:  # an observer must never break the control loop
                log.exception("observer failed")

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
            if name in ("motion", "check", "reset") and str(query.key_expr) != key:
                # A wildcard reaches every queryable at once: it must not start a motion
                # (and reset a fault) as a side effect. Stop and status are always safe.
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

    def _require_ready(self) -> Timeline:
        if self.timeline is None:
            raise FaultActiveError("no feedback from the drives yet: the service cannot move")
        if self.fault is not None:
            raise FaultActiveError(
                f"fault active ({self.fault['code']}: {self.fault['message']}); stop and reset",
                fault=self.fault,
            )
        return self.timeline

    def _start_state(self, req: MotionRequest, t_start: float, tl: Timeline) -> PlatformState:
        with self._lock:
            state = tl.state_at(t_start)
        if req.kind == "path" and not state.at_rest_now:
            raise InvalidRequestError(
                "a path starts at rest: stop the running motion first, or send a ptp move",
                field="kind",
            )
        return state

    def _check(self, body: bytes) -> dict[str, Any]:
        req = parse_request(body, allow_start=False)
        tl = self._require_ready()
        t_start = tl.grid(self.now() + self.cfg.splice_margin)
        # Only the summary comes back: a check's trajectory is never played.
        out = {"ok": True, **self._checker.summary(req, self._start_state(req, t_start, tl))}
        if req.tag is not None:
            out["tag"] = req.tag
        return out

    def _motion(self, body: bytes) -> dict[str, Any]:
        req = parse_request(body, allow_start=False)  # invalid_request, fault or not
        with self._command_lock:
            tl = self._require_ready()
            plan_here = self._plan_on_sim_clock if self.sim else self._plan_on_wall_clock
            motion_id, t_start, traj, replaced = plan_here(req, tl)
        self._send(self.now())  # the new samples go out now, not at the next tick
        self._replaced(replaced, motion_id, t_start)
        summary = traj.summary()
        self._emit("motion_started", motion_id, request=req.to_dict(), starts_at=t_start, **summary)
        self._observe("plan", {"motion_id": motion_id, "start": t_start, "trajectory": traj})
        out = {"ok": True, "motion_id": motion_id, "starts_at": t_start, **summary}
        if req.tag is not None:
            out["tag"] = req.tag
        return out

    def _replaced(self, replaced: list[Segment], by: str, at: float) -> None:
        """Tell of the motions a splice at ``at`` replaced (cut short, or still settling)."""
        for seg in replaced:
            if seg.motion_id is not None:
                err = self.goals.max_following(seg.motion_id)
                self.goals.forget(seg.motion_id)
                self._emit("motion_replaced", seg.motion_id, by=by, at=at, max_following_error=err)
        fb = self._feedback
        q, qd = (fb[1], fb[2]) if fb is not None else (None, None)
        for event, mid, detail in self.goals.resolve(
            self.now(), q, qd, event="motion_replaced", by=by, at=at
        ):
            self._emit(event, mid, **detail)

    def _plan_on_sim_clock(
        self, req: MotionRequest, tl: Timeline
    ) -> tuple[str, float, Trajectory, list[Segment]]:
        """Plan with the stream held: the drives stop where the setpoints sent so far end,
        so the motion can start right after them, however long the plan takes."""
        with self._lock:
            self._held += 1
            epoch = self._epoch
            t_start = tl.grid(
                max(self.now() + self.cfg.splice_margin, self._sent_until + self.cfg.dt)
            )
        try:
            traj = self._planner.plan(req, self._start_state(req, t_start, tl))
            with self._lock:
                if self._epoch != epoch:
                    raise PlanningFailedError(
                        "a stop arrived while this motion was being planned; not started"
                    )
                self._require_ready()
                motion_id = uuid.uuid4().hex[:12]
                replaced = self._splice([Segment(traj, t_start, motion_id)])
        finally:
            with self._lock:
                self._held -= 1
        return motion_id, t_start, traj, replaced

    def _plan_on_wall_clock(
        self, req: MotionRequest, tl: Timeline
    ) -> tuple[str, float, Trajectory, list[Segment]]:
        epoch = self._epoch
        for attempt in range(4):  # a late plan is retried, each time further ahead
            typical = float(np.percentile(self._plan_times, 75)) if self._plan_times else 0.0
            margin = max(self.cfg.splice_margin, 2.0 * typical)
            t_start = tl.grid(self.now() + margin * (1 + attempt))
            began = time.perf_counter()
            with self._lock:  # holding still, with nothing else planned after?
                resting = tl.segment_at(t_start) is None and not [
                    s for s in tl.segments if s.start > t_start
                ]
            idle_from = t_start if resting else None
            traj = self._planner.plan(req, self._start_state(req, t_start, tl))
            took = time.perf_counter() - began
            if req.kind == "ptp":  # retargets of a moving robot are ptp moves
                self._plan_times.append(took)
            with self._lock:
                if self._epoch != epoch:
                    raise PlanningFailedError(
                        "a stop arrived while this motion was being planned; not started"
                    )
                self._require_ready()
                if idle_from is not None and tl.segment_at(idle_from) is None:
                    # From rest the plan does not depend on when it starts: start it
                    # as soon as possible after planning, however long that took (the
                    # first samples go out at once, well before they are due).
                    # Not before the timeline comes to rest (a motion may still run
                    # now that ends before idle_from).
                    soonest = self.now() + self.cfg.lookahead / 2
                    rest_from = max((g.end + self.cfg.dt for g in tl.segments), default=soonest)
                    t_start = tl.grid(max(soonest, rest_from))
                if self.now() < t_start - self.cfg.dt:
                    motion_id = uuid.uuid4().hex[:12]
                    replaced = self._splice([Segment(traj, t_start, motion_id)])
                    return motion_id, t_start, traj, replaced
        raise PlanningFailedError("planning missed its deadline four times")

    def _splice(self, segments: list[Segment]) -> list[Segment]:
        """Splice under the lock; rewinds the stream when the splice starts inside what was
        already sent (the drives replace those samples from the batch's first timestamp)."""
        tl = self.timeline
        assert tl is not None
        t0 = segments[0].start
        replaced = tl.splice(segments)
        if t0 <= self._sent_until + 1e-9:
            self._sent_until = t0 - self.cfg.dt
            self.guard.rewind(self._sent.rewind(self._sent_until))
        return replaced

    def _schedule_stop(self, reason: str) -> tuple[float, float]:
        """Splice a jerk-limited stop; returns (start, duration).

        Takes only the timeline lock, never the command lock: a stop must not wait for a
        motion being planned (that motion sees the epoch change and is not started).
        """
        tl = self.timeline
        assert tl is not None
        with self._lock:
            self._epoch += 1
            if self.sim:  # time waits for the plan: start right after what was sent
                t_start = tl.grid(max(self.now(), self._sent_until) + self.cfg.dt)
                stop = plan_stop(self.robot, tl.state_at(t_start), dt=self.cfg.dt,
                                 model=self.cfg.model)  # fmt: skip
                replaced = self._splice([Segment(stop, t_start, None)])
                self._send(self.now())
        for attempt in range(0 if self.sim else 5):  # each retry allows more time
            t_start = tl.grid(self.now() + self.cfg.lookahead * (1 + attempt))
            with self._lock:
                state = tl.state_at(t_start)
            stop = plan_stop(self.robot, state, dt=self.cfg.dt, model=self.cfg.model)
            with self._lock:
                if self.now() < t_start - self.cfg.dt:
                    replaced = self._splice([Segment(stop, t_start, None)])
                    self._send(self.now())
                    break
        else:  # could not plan in time five times over: the drives' watchdog is the backstop
            if not self.sim:
                raise PlanningFailedError("the stop could not be planned in time")
        self._replaced(replaced, "stop", t_start)
        self._stops_pending.append((t_start + stop.duration, reason))
        return t_start, stop.duration

    def _stop(self, body: bytes) -> dict[str, Any]:
        if self.timeline is None:
            raise FaultActiveError("no feedback from the drives yet: nothing is moving")
        t_start, duration = self._schedule_stop("requested")
        return {"ok": True, "starts_at": t_start, "duration": duration}

    def _reset(self, body: bytes) -> dict[str, Any]:
        with self._command_lock, self._lock:
            if self.fault is None:
                return {"ok": True, "cleared": None}
            tl = self.timeline
            if tl is not None and tl.segment_at(self.now()) is not None:
                raise FaultActiveError("the stop is still running; reset when at rest")
            if self._feedback_missing():
                raise FaultActiveError("feedback from the drives is still missing")
            cleared, self.fault = self.fault, None
            fb = self._feedback
            if self._drives_braked and fb is not None:
                # Braked drives stand wherever the brake caught them and take no setpoint
                # that does not hold them there: take over from where they stand.
                self._hold_here(fb[1])
        self._emit("fault_cleared", None, fault=cleared)
        return {"ok": True, "cleared": cleared}

    def _status(self, body: bytes) -> dict[str, Any]:
        if body.strip() == b'{"brief":true}':  # a runner's poll: the clock, no kinematics
            with self._lock:
                return {"ok": True, "t": self.now(), "clock": self.cfg.clock, "fault": self.fault}
        with self._lock:  # on the sim clock: a consistent picture between two feedbacks
            msg = self._state_message(self.now())
        return {"ok": True, **msg, "fault": self.fault}

    def _recent(self, body: bytes) -> dict[str, Any]:
        """``{}`` or ``{"since": SEQ}``: the kept events (numbered after SEQ), oldest first."""
        d = decode_json(body) if body.strip() else {}
        if not isinstance(d, dict) or set(d) - {"since"}:
            raise InvalidRequestError('expected {} or {"since": SEQ}', field="body")
        since = d.get("since")
        if since is not None and (isinstance(since, bool) or not isinstance(since, int)):
            raise InvalidRequestError("since: expected an event number (integer)", field="since")
        return {"ok": True, "events": self.events.recent(since)}

    # ---- feedback and supervision ----------------------------------------------------

    def _parse_feedback(
        self, payload: bytes
    ) -> tuple[dict[str, Any], float, np.ndarray, np.ndarray] | None:
        try:
            msg = json.loads(payload)
            q = np.asarray(msg["q"], dtype=float).reshape(6)
            qd = np.asarray(msg["qd"], dtype=float).reshape(6)
            t = float(msg["t"])
        except Exception:
            log.warning("malformed feedback ignored")
            return None
        if not (np.isfinite(q).all() and np.isfinite(qd).all() and np.isfinite(t)):
            self._fault_later("feedback_invalid", "feedback holds NaN or inf")
            return None
        return msg, t, q, qd

    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            who = json.loads(sample.payload.to_bytes()).get("who")
        except (ValueError, AttributeError):
            return
        if who == "drives":
            self._heard = time.monotonic()

    def _on_feedback(self, payload: bytes) -> None:
        parsed = self._parse_feedback(payload)
        if parsed is not None:
            self._take_feedback(*parsed)

    def _take_feedback(self, msg: dict[str, Any], t: float, q: np.ndarray, qd: np.ndarray) -> None:
        braked = bool(msg.get("braked", False))
        with self._lock:
            self._feedback = (t, q, qd, self.now())
            if self.timeline is None:
                self._hold_here(q)
                if braked:  # e.g. a restart after the old service died mid-motion
                    self.fault = {
                        "code": "drives_braked",
                        "message": "the drives braked before this service started; reset to "
                        "take over from where they stand",
                    }
            elif braked and not self._drives_braked:
                self._fault_later("drives_braked", "the drives braked by themselves")
            elif not braked:
                self._check_following(t, q)
            self._drives_braked = braked
        self._observe("feedback", msg)

    def _hold_here(self, q: np.ndarray) -> None:
        """Hold where the sliders ``q`` put the platform (forward kinematics), with nothing
        planned and nothing sent: at the first feedback, and when taking over from braked
        drives."""
        fk = forward_kinematics(self.robot, q, self._pose_estimate)
        self._pose_estimate = (fk.position, fk.rotation)
        hold = PlatformState(fk.position, fk.rotation, np.zeros(6), np.zeros(6))
        self.timeline = Timeline(self.robot, hold, self.cfg.dt, self.cfg.model)
        self._sent_until = -math.inf  # nothing sent: _send starts on time from now
        self._sent.clear()
        self.guard.rewind(None)
        log.info("holding at %s", fk.position)

    def _feedback_missing(self) -> bool:
        if self.sim:
            return time.monotonic() - self._heard > self.cfg.sim_timeout
        fb = self._feedback
        return fb is None or self.now() - fb[3] > self.cfg.feedback_timeout

    def _fault_later(self, code: str, message: str, **detail: Any) -> None:
        if self._pending_fault is None:  # the first cause is the one to report
            self._pending_fault = (code, message, detail)

    def _trip(self, code: str, message: str, **detail: Any) -> None:
        """Latch a fault and stop (once; further trips while latched are ignored)."""
        with self._lock:
            if self.fault is not None:
                return
            self.fault = {"code": code, "message": message}
        self._emit("fault", None, code=code, message=message, **detail)
        for event, mid, d in self.goals.resolve(self.now(), None, None, event="motion_failed",
                                                code=code, message=message):  # fmt: skip
            self._emit(event, mid, **d)
        self._schedule_stop(code)
        tl = self.timeline
        with self._lock:  # motions that end before the stop starts did not end well either
            ending = (
                [g.motion_id for g in tl.segments if g.motion_id and not g.was_cut] if tl else []
            )
        for mid in ending:
            self._failed[mid] = {"code": code, "message": f"a fault ({code}) came before it ended"}

    def _supervise(self, now: float) -> None:
        if self._pending_fault is not None:
            code, message, detail = self._pending_fault
            self._pending_fault = None
            self._trip(code, message, **detail)
        fb = self._feedback
        if self.sim:
            silent = time.monotonic() - self._heard
            if fb is not None and silent > self.cfg.sim_timeout:
                self._trip("feedback_lost", f"no feedback or sign of the drives for {silent:.1f} s")
        elif fb is not None and now - fb[3] > self.cfg.feedback_timeout:
            self._trip("feedback_lost", f"no feedback for {now - fb[3]:.3f} s")

    def _check_following(self, t: float, q: np.ndarray) -> None:
        """Every feedback sample against the setpoint the drives had then: a jump or a
        push shows in the one sample it happens in, not only if a tick samples it."""
        q_cmd = self._commanded_q(t)
        if q_cmd is None or self.fault is not None:
            return
        err = np.abs(q - q_cmd)
        tl = self.timeline
        seg = tl.segment_at(t) if tl is not None else None
        if seg is None or seg.motion_id is not None:  # stops are nobody's motion
            self.goals.note_following(None if seg is None else seg.motion_id, float(err.max()))
        if err.max() > self.cfg.following_error_limit:
            i = int(np.argmax(err))
            self._fault_later(
                "following_error",
                f"slider {i + 1} following error {err[i] * 1e3:.2f} mm over "
                f"{self.cfg.following_error_limit * 1e3:.2f} mm",
                slider=i + 1,
                error=float(err[i]),
                at=t,
                measured=q.tolist(),
                commanded=q_cmd.tolist(),
            )

    def _commanded_q(self, t: float) -> np.ndarray | None:
        """The commanded slider positions at time t (see :meth:`SentHistory.commanded_q`)."""
        with self._lock:
            return self._sent.commanded_q(t)

    # ---- the streaming thread --------------------------------------------------------

    def _stream(self) -> None:
        realtime_thread()
        next_tick = self.now()
        next_state = next_tick
        while not self._stop_event.is_set():
            now = self.now()
            try:
                if self.timeline is not None:
                    self._send(now)
                    self._supervise(now)
                    self._finish(now)
                if now >= next_state:
                    self._publish_state(now)
                    next_state = now + self.cfg.state_period
            except Exception:
                log.exception("streaming tick failed")
            next_tick += self.cfg.tick
            delay = next_tick - self.now()
            if delay > 0:
                time.sleep(delay)
            else:
                next_tick = self.now()

    def _stream_sim(self) -> None:
        """The stream on the sim clock: one feedback at a time, in order (see the module)."""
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
                    self._pub_alive.put(encode({"who": "service", "t": self._sim_now}))
                    next_alive = wall + 0.5
                if not payload:
                    if self.timeline is not None:
                        with self._lock:
                            self._supervise(self.now())
                    continue
                parsed = self._parse_feedback(payload)
                self._heard = wall
                if parsed is None:
                    continue
                msg, t, q, qd = parsed
                if msg.get("repeat") and self.timeline is not None and t <= self._sim_now:
                    continue  # the drives wait and say so: nothing new
                with self._lock:
                    self._sim_now = max(self._sim_now, t)
                    self._take_feedback(msg, t, q, qd)
                    now = self._sim_now
                    self._send(now)
                    self._supervise(now)
                    self._finish(now)
                    if now >= next_state:
                        self._publish_state(now)
                        next_state = now + self.cfg.state_period - 1e-9
            except Exception:
                log.exception("streaming step failed")

    def _send(self, now: float) -> None:
        with self._lock:  # the timeline too: a reset may replace it (see _hold_here)
            tl = self.timeline
            assert tl is not None
            if self.sim and (self._held or self._sent_until > now + self.cfg.lookahead / 2):
                return  # planning (time waits), or enough sent: refill in batches
            if not self._sent:  # nothing sent since a hold began: start on time
                self._sent_until = max(self._sent_until, tl.grid(now))
            runs = tl.samples(self._sent_until, now + self.cfg.lookahead)
            for run in runs:
                problem = self.guard.check(run)
                if problem is not None:
                    stopping = tl.segment_at(float(run.t[0]))
                    if stopping is not None and stopping.motion_id is None:
                        self.guard.accept_anyway(run)  # a stop goes out regardless
                    else:
                        self._fault_later("guard", f"setpoint refused: {problem}")
                        return
                msg = {"seq": self._seq, "samples": run.to_messages(), "motion_id": run.motion_id}
                self._pub_cmd.put(encode(msg))
                self._seq += 1
                self._sent_until = float(run.t[-1])
                self._sent.extend(run)
                self._observe("cmd", msg)

    def _finish(self, now: float) -> None:
        tl = self.timeline
        assert tl is not None
        with self._lock:
            done = tl.prune(now)
        for seg in done:
            if seg.motion_id in self._failed:
                why = self._failed.pop(seg.motion_id)
                err = self.goals.max_following(seg.motion_id)
                self.goals.forget(seg.motion_id)
                self._emit("motion_failed", seg.motion_id, max_following_error=err, **why)
            elif seg.motion_id is not None and not seg.was_cut:
                tr = seg.trajectory
                final = tr.state(len(tr.t) - 1)
                target = (final.position, final.rotation)
                self.goals.settle(seg.motion_id, tr.q[-1], target, seg.end, tr.duration)
        fb = self._feedback
        if fb is not None and self.goals.settling and not self._drives_braked:
            for event, mid, detail in self.goals.check(fb[0], fb[1], fb[2]):
                self._emit(event, mid, **detail)
                if event == "motion_failed":
                    self._trip("goal_tolerance", detail["message"], motion_id=mid)
        for item in [s for s in self._stops_pending if s[0] <= now]:
            self._stops_pending.remove(item)
            self._emit("stopped", None, reason=item[1], at=item[0])

    def _state_message(self, now: float) -> dict[str, Any]:
        tl = self.timeline
        fb = self._feedback
        mode, motion_id, progress = "idle", None, 0.0
        q_cmd = None
        if tl is not None:
            with self._lock:
                seg = tl.segment_at(now)
                q_cmd = tl.q_at(now)
            if seg is not None:
                mode = "moving" if seg.motion_id is not None else "stopping"
                motion_id = seg.motion_id
                progress = min(
                    1.0, max(0.0, (now - seg.start) / max(seg.trajectory.duration, 1e-9))
                )
        if self.fault is not None and mode != "stopping":
            mode = "fault"
        pose = None
        if fb is not None:
            guess = self._pose_estimate
            try:
                fk = forward_kinematics(self.robot, fb[1], guess)
                self._pose_estimate = (fk.position, fk.rotation)
                pose = pose_dict(fk.position, fk.rpy)
            except PrrsError:
                pose = None
        q_cmd_fb = self._commanded_q(fb[0]) if fb is not None else None
        err = (fb[1] - q_cmd_fb).tolist() if fb is not None and q_cmd_fb is not None else None
        return {
            "t": now,
            "clock": self.cfg.clock,
            "mode": mode,
            "pose": pose,
            "q_cmd": None if q_cmd is None else q_cmd.tolist(),
            "q": None if fb is None else fb[1].tolist(),
            "following_error": err,
            "motion_id": motion_id,
            "progress": progress,
        }

    def _publish_state(self, now: float) -> None:
        msg = self._state_message(now)
        self._pub_state.put(encode(msg))
        self._observe("state", msg)
