"""The feedback side of the service: what the drives report, and what follows from it.

Every feedback sample is checked against the command interpolated at its time (following
error), for NaN, and for drives that brake by themselves; feedback that stops coming is
a fault too. A fault latches, is told as an event and stops the robot (jerk-limited);
motion is refused until reset. How each motion ended is decided here from the feedback
(:mod:`service.node.outcomes`), and so is the state message.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from control.errors import PlanningFailedError, PrrsError
from control.kinematics import forward_kinematics
from service.node.context import NodeContext
from service.node.drive_faults import CODE as DRIVE_FAULT
from service.node.drive_faults import drive_fault_of
from service.node.outcomes import GoalMonitor
from service.node.stream import Stream
from service.node.timeline import Segment
from service.protocol import decode, feedback_frame, pose_dict

log = logging.getLogger("prrs.service")

Feedback = tuple[dict[str, Any], np.ndarray, np.ndarray, np.ndarray]  # msg, t, q, q̇ (batch)


class Supervisor:
    """Feedback, faults and outcomes of one service (see the module docstring)."""

    def __init__(self, ctx: NodeContext, stream: Stream) -> None:
        self.ctx, self.stream = ctx, stream
        #: Called with the service time at the end of each step of the streaming loop.
        self.tickers: list[Callable[[float], None]] = []
        #: ``state.servo`` (service.node.servo_follower).
        self.servo_state: Callable[[], dict[str, Any] | None] = lambda: None
        self.start_over()
        stream.refused = self.fault_later

    def start_over(self) -> None:
        """Forget every fault, motion and feedback: as started (a new simulated world)."""
        self.fault: dict[str, str] | None = None
        self.goals = GoalMonitor(self.ctx.robot, self.ctx.cfg.goal)
        # (t, q, q̇, service time when it came) of the latest feedback
        self.feedback: tuple[float, np.ndarray, np.ndarray, float] | None = None
        self.drives_braked = False  # as the drives last reported (trip on the edge only)
        # A fault found off the streaming thread, tripped (stop planned) on it:
        self._pending: tuple[str, str, dict[str, Any]] | None = None
        self._failed: dict[str, dict[str, str]] = {}  # motion id → why, for a fault's
        self._stops_pending: list[tuple[float, str]] = []  # (end time, reason) of stops
        self._pose_estimate: tuple[np.ndarray, np.ndarray] | None = None
        self._pose_of: tuple[np.ndarray, dict[str, list[float]]] | None = None  # q → pose

    # ---- feedback --------------------------------------------------------------------

    def parse(self, payload: bytes) -> Feedback | None:
        """A feedback message as (msg, t (n,), q (n, 6), q̇ (n, 6)), oldest sample first:
        the drives' ``frame`` when they batch (the wall clock), else the one sample ``t``,
        ``q``, ``qd``."""
        try:
            msg = decode(payload)
            cols = feedback_frame(msg)
            t = np.asarray(cols["t"], dtype=float).reshape(-1)
            q = np.asarray(cols["q"], dtype=float).reshape(len(t), 6)
            qd = np.asarray(cols["qd"], dtype=float).reshape(len(t), 6)
            if len(t) == 0:
                raise ValueError("an empty frame")
        except Exception:
            log.warning("malformed feedback ignored")
            return None
        if not (np.isfinite(q).all() and np.isfinite(qd).all() and np.isfinite(t).all()):
            self.fault_later("feedback_invalid", "feedback holds NaN or inf")
            return None
        return msg, t, q, qd

    def take(
        self,
        msg: dict[str, Any],
        t: np.ndarray,
        q: np.ndarray,
        qd: np.ndarray,
        observed: list[dict[str, Any]] | None = None,
    ) -> None:
        """One feedback message (see :meth:`parse`), or the samples of several
        (``observed``: their messages, for the observers): every sample's following error,
        the latest sample as the robot's state."""
        braked = bool(msg.get("braked", False))
        with self.ctx.lock:
            self.feedback = (float(t[-1]), q[-1], qd[-1], self.ctx.now())
            for m in observed or [msg]:  # a drive's own fault comes first: it says why
                found = drive_fault_of(m)
                if found is not None:
                    self.fault_later(DRIVE_FAULT, found[0], **found[1])
            if self.stream.timeline is None:
                self.stream.hold_here(q[-1])
                if braked:  # e.g. a restart after the old service died mid-motion
                    self.fault = {
                        "code": "drives_braked",
                        "message": "the drives braked before this service started; reset to "
                        "take over from where they stand",
                    }
            elif braked and not self.drives_braked:
                self.fault_later("drives_braked", "the drives braked by themselves")
            elif not braked:
                self._check_following(t, q)
            self.drives_braked = braked
        for m in observed or [msg]:
            self.ctx.observe("feedback", m)

    def take_all(self, frames: list[Feedback]) -> None:
        """The feedback messages that came since the last wake-up, oldest first: as
        :meth:`take`, with one following-error lookup for a run of them (two or three at
        rest, where the stream waits): each lookup costs ~50 µs however many samples."""
        i = 0
        while i < len(frames):
            j = i + 1
            braked = bool(frames[i][0].get("braked", False))
            while j < len(frames) and bool(frames[j][0].get("braked", False)) == braked:
                j += 1
            run = frames[i:j]
            t, q, qd = (np.concatenate([f[k] for f in run]) for k in (1, 2, 3))
            self.take(run[-1][0], t, q, qd, observed=[f[0] for f in run])
            i = j

    def missing(self) -> bool:
        """Is the drives' feedback missing (as the clock judges it)?"""
        return self.ctx.clock.drives_lost(self.feedback, self.ctx.now()) is not None

    def _check_following(self, t: np.ndarray, q: np.ndarray) -> None:
        """Every feedback sample (t (n,), q (n, 6)) against the setpoint the drives had
        then: a jump or a push shows in the one sample it happens in, not only if a tick
        samples it."""
        if self.fault is not None:
            return
        q_cmd = self.stream.commanded_q_many(t)
        known = ~np.isnan(q_cmd[:, 0])
        if not known.any():
            return
        t, q, q_cmd = t[known], q[known], q_cmd[known]
        err = np.abs(q - q_cmd)
        worst = err.max(axis=1)
        tl = self.stream.timeline
        if tl is not None:
            first, last = tl.segment_at(float(t[0])), tl.segment_at(float(t[-1]))
            if first is last:  # one segment (or the hold) for the whole batch, as a rule
                self._note_following(first, float(worst.max()))
            else:
                for k in range(len(t)):
                    self._note_following(tl.segment_at(float(t[k])), float(worst[k]))
        limit = self.ctx.cfg.following_error_limit
        over = np.flatnonzero(worst > limit)
        if len(over):
            k = int(over[0])
            i = int(np.argmax(err[k]))
            self.fault_later(
                "following_error",
                f"slider {i + 1} following error {err[k, i] * 1e3:.2f} mm over "
                f"{limit * 1e3:.2f} mm",
                slider=i + 1,
                error=float(err[k, i]),
                at=float(t[k]),
                measured=q[k].tolist(),
                commanded=q_cmd[k].tolist(),
            )

    def _note_following(self, seg: Segment | None, error: float) -> None:
        if seg is None or seg.motion_id is not None:  # stops are nobody's motion
            self.goals.note_following(None if seg is None else seg.motion_id, error)

    # ---- faults and stops ------------------------------------------------------------

    def fault_later(self, code: str, message: str, **detail: Any) -> None:
        """A fault found off the streaming thread: tripped at its next supervision."""
        if self._pending is None:  # the first cause is the one to report
            self._pending = (code, message, detail)

    def trip(self, code: str, message: str, **detail: Any) -> None:
        """Latch a fault and stop (once; further trips while latched are ignored)."""
        ctx = self.ctx
        with ctx.lock:
            if self.fault is not None:
                return
            self.fault = {"code": code, "message": message}
        ctx.emit("fault", None, code=code, message=message, **detail)
        for event, mid, d in self.goals.resolve(ctx.now(), None, None, event="motion_failed",
                                                code=code, message=message):  # fmt: skip
            ctx.emit(event, mid, **d)
        self.stop(code)
        tl = self.stream.timeline
        with ctx.lock:  # motions that end before the stop starts did not end well either
            ending = (
                [g.motion_id for g in tl.segments if g.motion_id and not g.was_cut] if tl else []
            )
        for mid in ending:
            self._failed[mid] = {"code": code, "message": f"a fault ({code}) came before it ended"}

    def stop(self, reason: str) -> tuple[float, float]:
        """A jerk-limited stop from whatever state; returns (start, duration)."""
        planned = self.stream.splice_stop()
        if planned is None:  # five late attempts: the drives' watchdog is the backstop
            raise PlanningFailedError("the stop could not be planned in time")
        segment, replaced = planned
        self.replaced(replaced, "stop", segment.start)
        duration = segment.trajectory.duration
        self._stops_pending.append((segment.start + duration, reason))
        return segment.start, duration

    def supervise(self, now: float) -> None:
        """Trip what was found, and a feedback that stopped coming."""
        if self._pending is not None:
            code, message, detail = self._pending
            self._pending = None
            self.trip(code, message, **detail)
        fb = self.feedback
        lost = None if fb is None else self.ctx.clock.drives_lost(fb, now)
        if lost is not None:
            self.trip("feedback_lost", lost)

    # ---- how motions end -------------------------------------------------------------

    def replaced(self, replaced: list[Segment], by: str, at: float) -> None:
        """Tell of the motions a splice at ``at`` replaced (cut short, or still settling)."""
        ctx = self.ctx
        for seg in replaced:
            if seg.motion_id is not None:
                err = self.goals.max_following(seg.motion_id)
                self.goals.forget(seg.motion_id)
                ctx.emit("motion_replaced", seg.motion_id, by=by, at=at, max_following_error=err)
        fb = self.feedback
        q, qd = (fb[1], fb[2]) if fb is not None else (None, None)
        for event, mid, detail in self.goals.resolve(
            ctx.now(), q, qd, event="motion_replaced", by=by, at=at
        ):
            ctx.emit(event, mid, **detail)

    def finish(self, now: float) -> None:
        """Motions whose commanded timeline ended settle; the feedback decides how they
        end. Stops that ended are told."""
        ctx, tl = self.ctx, self.stream.timeline
        assert tl is not None
        with ctx.lock:
            done = tl.prune(now)
        for seg in done:
            if seg.motion_id in self._failed:
                why = self._failed.pop(seg.motion_id)
                err = self.goals.max_following(seg.motion_id)
                self.goals.forget(seg.motion_id)
                ctx.emit("motion_failed", seg.motion_id, max_following_error=err, **why)
            elif seg.motion_id is not None and not seg.was_cut:
                tr = seg.trajectory
                final = tr.state(len(tr.t) - 1)
                target = (final.position, final.rotation)
                self.goals.settle(seg.motion_id, tr.q[-1], target, seg.end, tr.duration)
        fb = self.feedback
        if fb is not None and self.goals.settling and not self.drives_braked:
            for event, mid, detail in self.goals.check(fb[0], fb[1], fb[2]):
                ctx.emit(event, mid, **detail)
                if event == "motion_failed":
                    self.trip("goal_tolerance", detail["message"], motion_id=mid)
        for item in [s for s in self._stops_pending if s[0] <= now]:
            self._stops_pending.remove(item)
            if item[1] != "requested" and self.fault is not None:
                # A real controller does not leave faulted drives holding on their loops
                # (an unknown payload made them ring for seconds): onto the brakes.
                self.stream.brake = True
            ctx.emit("stopped", None, reason=item[1], at=item[0], brake=self.stream.brake)
        for fn in self.tickers:
            fn(now)

    # ---- what a person sees ----------------------------------------------------------

    def state_message(self, now: float) -> dict[str, Any]:
        """The state message: mode, motion and progress, measured pose and errors."""
        tl, fb = self.stream.timeline, self.feedback
        mode, motion_id, progress = "idle", None, 0.0
        q_cmd = None
        if tl is not None:
            with self.ctx.lock:
                seg = tl.segment_at(now)
                q_cmd = tl.q_at(now)
            if seg is not None:
                moving = seg.motion_id is not None or seg.servo_seq is not None
                mode = "moving" if moving else "stopping"
                motion_id = seg.motion_id
                progress = min(
                    1.0, max(0.0, (now - seg.start) / max(seg.trajectory.duration, 1e-9))
                )
        if self.fault is not None and mode != "stopping":
            mode = "fault"
        pose = None
        if fb is not None and self._pose_of is not None and np.array_equal(fb[1], self._pose_of[0]):
            pose = self._pose_of[1]  # at rest the sliders often do not move at all
        elif fb is not None:
            try:
                fk = forward_kinematics(self.ctx.robot, fb[1], self._pose_estimate)
                self._pose_estimate = (fk.position, fk.rotation)
                pose = pose_dict(fk.position, fk.rpy)
                self._pose_of = (fb[1], pose)
            except PrrsError:
                pose = None
        q_cmd_fb = self.stream.commanded_q(fb[0]) if fb is not None else None
        err = (fb[1] - q_cmd_fb).tolist() if fb is not None and q_cmd_fb is not None else None
        return {
            "t": now,
            "clock": self.ctx.cfg.clock,
            "mode": mode,
            "pose": pose,
            "q_cmd": None if q_cmd is None else q_cmd.tolist(),
            "q": None if fb is None else fb[1].tolist(),
            "following_error": err,
            "motion_id": motion_id,
            "progress": progress,
            "brake": self.stream.brake,
            "servo": self.servo_state(),
        }
