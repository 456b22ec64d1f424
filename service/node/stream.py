"""The commanded side of the service: the timeline, what was sent of it, and sending.

Setpoints go out up to the lookahead ahead of now, in batches, each sample through the
last-line guard; how far ahead, and when sending waits, is the clock's
(:meth:`~service.node.clock.Clock.buffer`, :meth:`~service.node.clock.Clock.may_send`).
A splice that starts inside what was already sent rewinds the stream, and the drives
replace those samples from the batch's first timestamp on, so a stop takes effect when it
arrives, not when the buffer ends.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

import numpy as np
import zenoh

from control.kinematics import forward_kinematics
from planner.ptp import plan_stop
from planner.trajectory import PlatformState, Trajectory
from service.node.context import NodeContext
from service.node.guard import Guard
from service.node.sent import SentHistory
from service.node.timeline import Samples, Segment, Timeline
from service.protocol import encode_stream

log = logging.getLogger("prrs.service")


class Stream:
    """The timeline and the setpoint stream of one service (see the module docstring)."""

    def __init__(self, ctx: NodeContext, publisher: zenoh.Publisher) -> None:
        self.ctx, self._pub = ctx, publisher
        self.timeline: Timeline | None = None  # until the first feedback arrives
        self.guard = Guard(ctx.robot, ctx.cfg.dt)
        self.sent = SentHistory(ctx.cfg.dt)  # for following error and rewinds
        self.sent_until = 0.0
        self.epoch = 0  # counts stops: a motion planned across a stop is not started
        self._seq = 0
        #: Sent as ``"brake": true`` on every batch: the drives stand on their brakes
        #: (set when a fault stop has ended, cleared by reset).
        self.brake = False
        self._pose_estimate: tuple[np.ndarray, np.ndarray] | None = None
        #: Where a setpoint the guard refuses is reported (the supervisor's fault_later).
        self.refused: Callable[[str, str], None] = lambda code, message: None

    def start_over(self) -> None:
        """Forget the timeline, the brake and what was sent, as started (a new simulated
        world): the next feedback holds where it says. A motion planned across this is not
        started (the epoch changes); the batches' ``seq`` goes on increasing."""
        self.timeline = None
        self.brake = False
        self.epoch += 1
        self.sent.clear()
        self.sent_until = 0.0
        self.guard.rewind(None)
        self._pose_estimate = None

    def hold_here(self, q: np.ndarray, *, after_sent: bool = False) -> None:
        """Hold where the sliders ``q`` put the platform (forward kinematics), with nothing
        planned and nothing sent: at the first feedback, and when taking over from braked
        drives (``after_sent``: starting after the setpoints already sent, not now)."""
        robot, cfg = self.ctx.robot, self.ctx.cfg
        fk = forward_kinematics(robot, q, self._pose_estimate)
        self._pose_estimate = (fk.position, fk.rotation)
        hold = PlatformState(fk.position, fk.rotation, np.zeros(6), np.zeros(6))
        self.timeline = Timeline(robot, hold, cfg.dt, cfg.model)
        if not after_sent:
            self.sent_until = -math.inf  # nothing sent: send starts on time from now
        self.sent.clear()
        self.guard.rewind(None)
        log.info("holding at %s", fk.position)

    def commanded_q(self, t: float) -> np.ndarray | None:
        """The commanded slider positions at time t (see :meth:`SentHistory.commanded_q`)."""
        with self.ctx.lock:
            return self.sent.commanded_q(t)

    def commanded_q_many(self, t: np.ndarray) -> np.ndarray:
        """(n, 6) commanded slider positions at the times t (see :class:`SentHistory`)."""
        with self.ctx.lock:
            return self.sent.commanded_q_many(t)

    def send(self, now: float, through: float | None = None) -> None:
        """Send the setpoints due up to ``now`` + lookahead that have not gone out yet;
        ``through``: at least up to that time, at once (a servo plan spliced right after
        what was sent goes out with its message's answer, not at the next refill)."""
        ctx, clock = self.ctx, self.ctx.clock
        with ctx.lock:  # the timeline too: a reset may replace it (see hold_here)
            tl = self.timeline
            assert tl is not None
            ahead, refill = clock.buffer(planned=bool(tl.segments))
            if not clock.may_send():
                return  # planning: time waits
            if through is not None and through > self.sent_until + 1e-9:
                ahead = max(ahead, through - now)
            elif self.sent_until > now + ahead - refill:
                return  # enough sent: refill in batches
            if not self.sent:  # nothing sent since a hold began: start on time
                self.sent_until = max(self.sent_until, tl.grid(now))
            # A refill is one message, however many runs of the timeline it spans: a batch
            # supersedes the drives' buffer from its first timestamp on and cuts it to what
            # it covers, so what follows must not come in a message of its own (measured:
            # a 1-sample stop from rest went out alone, the hold after it reached the
            # drives 27 ms later on a busy host, and their watchdog braked). Its
            # ``motion_id`` is its first sample's motion (null for holds and stops).
            runs: list[Samples] = []
            refused = None
            for run in tl.samples(self.sent_until, now + ahead):
                problem = self.guard.check(run)
                if problem is not None:
                    stopping = tl.segment_at(float(run.t[0]))
                    if (
                        stopping is not None
                        and stopping.motion_id is None
                        and stopping.servo_seq is None
                    ):
                        self.guard.accept_anyway(run)  # a stop goes out regardless
                    else:
                        refused = f"setpoint refused: {problem}"
                        break
                runs.append(run)
            if runs:
                samples = [m for run in runs for m in run.to_messages()]
                msg = {"seq": self._seq, "samples": samples, "motion_id": runs[0].motion_id}
                answered = [r.servo_seq for r in runs if r.servo_seq is not None]
                if answered:  # the latest servo message this batch answers
                    msg["servo_seq"] = max(answered)
                if self.brake:
                    msg["brake"] = True
                self._seq += 1
                self._pub.put(encode_stream(msg))
                for run in runs:
                    self.sent.extend(run)
                self.sent_until = float(runs[-1].t[-1])
                ctx.observe("cmd", msg)
            if refused is not None:
                self.refused("guard", refused)

    def splice(self, segments: list[Segment]) -> list[Segment]:
        """Splice under the lock; returns the segments replaced. Rewinds the stream when the
        splice starts inside what was already sent."""
        tl = self.timeline
        assert tl is not None
        t0 = segments[0].start
        replaced = tl.splice(segments)
        if t0 <= self.sent_until + 1e-9:
            self.sent_until = t0 - self.ctx.cfg.dt
            self.guard.rewind(self.sent.rewind(self.sent_until))
        return replaced

    def splice_stop(self) -> tuple[Segment, list[Segment]] | None:
        """Plan a jerk-limited stop and splice it as soon as it can start; returns it and
        the segments it replaced, or None when no attempt was in time (the clock decides
        when it can start: :meth:`~service.node.clock.Clock.schedule_stop`).

        Takes only the timeline lock, never a command lock: a stop must not wait for a
        motion being planned (that motion sees the epoch change and is not started)."""
        ctx, cfg, robot = self.ctx, self.ctx.cfg, self.ctx.robot
        tl = self.timeline
        assert tl is not None
        with ctx.lock:
            self.epoch += 1

        def plan(t_start: float) -> Trajectory:
            with ctx.lock:
                state = tl.state_at(t_start)
            return plan_stop(robot, state, dt=cfg.dt, model=cfg.model)

        def commit(t_start: float, stop: Trajectory) -> tuple[Segment, list[Segment]]:
            segment = Segment(stop, t_start, None)
            replaced = self.splice([segment])
            self.send(ctx.now())
            return segment, replaced

        return ctx.clock.schedule_stop(self, tl, plan, commit)
