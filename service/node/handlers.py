"""The service's answers to requests: motion, check, stop, reset, status, events/recent,
config (and config/read), travel.

A motion is planned in a child process (:mod:`service.node.planning`) from the commanded
state at the instant it will start, then spliced into the timeline; requests that change
the motion are serialized. When it starts is the clock's to say
(:meth:`service.node.clock.Clock.schedule_motion`).

Soft limits (``{ns}/config``) are the service's setting; each motion and check request
carries them to the planner process (:attr:`planner.request.MotionRequest.soft_limits`),
which refuses a plan whose samples leave the box, so checks (planned and cached there)
are held to the same box as motions.
"""

from __future__ import annotations

import dataclasses
import threading
import uuid
from typing import Any

import numpy as np

from control.errors import (
    InvalidRequestError,
    PlanningFailedError,
    describe,
    json_object,
    number_in_range,
)
from control.kinematics import inverse_kinematics
from control.pose import Pose, rpy_from_matrix
from control.screws import exp_so3
from control.workspace import travel_range
from planner.request import MotionRequest, parse_request
from planner.soft_limits import AXES, SoftLimits
from planner.trajectory import PlatformState, Trajectory
from service.node.context import NodeContext
from service.node.planning import PlannerProcess
from service.node.servo_follower import ServoFollower
from service.node.stream import Stream
from service.node.supervisor import Supervisor
from service.node.timeline import Segment, Timeline
from service.protocol import FaultActiveError, decode_body

#: A travel direction's elements (any scale: it is normalised) and its least norm.
DIRECTION_RANGE = (-1e6, 1e6)
MIN_DIRECTION_NORM = 1e-9


class Commands:
    """One method per queryable, each ``(body) -> reply`` (see the module docstring)."""

    def __init__(
        self,
        ctx: NodeContext,
        stream: Stream,
        supervisor: Supervisor,
        planner: PlannerProcess,
        checker: PlannerProcess,
    ) -> None:
        self.ctx, self.stream, self.supervisor = ctx, stream, supervisor
        self._planner, self._checker = planner, checker
        self._command_lock = threading.Lock()
        self.soft_limits: SoftLimits | None = None  # set through {ns}/config
        #: Servo sessions: a stop ends one, a motion replaces one (set by the service).
        self.servo: ServoFollower | None = None

    def handlers(self) -> dict[str, Any]:
        return {
            "motion": self.motion,
            "check": self.check,
            "stop": self.stop,
            "reset": self.reset,
            "status": self.status,
            "recent": self.recent,
            "config": self.config,
            "config_read": self.config_read,
            "travel": self.travel,
        }

    def _parse(self, body: bytes) -> MotionRequest:
        """The request of a motion or check body, with the service's soft limits."""
        req = parse_request(body, allow_start=False)
        return dataclasses.replace(req, soft_limits=self.soft_limits)

    # ---- motion and check ------------------------------------------------------------

    def _require_ready(self) -> Timeline:
        tl, fault = self.stream.timeline, self.supervisor.fault
        if tl is None:
            raise FaultActiveError("no feedback from the drives yet: the service cannot move")
        if fault is not None:
            raise FaultActiveError(
                f"fault active ({fault['code']}: {fault['message']}); stop and reset",
                fault=fault,
            )
        return tl

    def _start_state(self, req: MotionRequest, t_start: float, tl: Timeline) -> PlatformState:
        with self.ctx.lock:
            state = tl.state_at(t_start)
        if req.kind in ("path", "trajectory") and not state.at_rest_now:
            raise InvalidRequestError(
                f"a {req.kind} starts at rest: stop the running motion first, or send a ptp move",
                field="kind",
            )
        return state

    def check(self, body: bytes) -> dict[str, Any]:
        req = self._parse(body)
        tl = self._require_ready()
        t_start = tl.grid(self.ctx.now() + self.ctx.cfg.splice_margin)
        # Only the summary comes back: a check's trajectory is never played.
        out = {"ok": True, **self._checker.summary(req, self._start_state(req, t_start, tl))}
        if req.tag is not None:
            out["tag"] = req.tag
        return out

    def motion(self, body: bytes) -> dict[str, Any]:
        ctx, stream = self.ctx, self.stream
        req = self._parse(body)  # invalid_request, fault or not
        request = req.to_dict(poses=False)  # a trajectory's poses stay out of the events

        with self._command_lock:
            tl = self._require_ready()
            if self.servo is not None and self.servo.session is not None:
                # A ptp replaces a servo session as it replaces a motion; a path or a
                # trajectory only from rest (else it stays refused, the session going on).
                with ctx.lock:  # nothing moving now nor planned after
                    resting = not [g for g in tl.segments if g.end >= ctx.now()]
                if req.kind == "ptp" or resting:
                    self.servo.end_for_motion()
            epoch = stream.epoch

            def plan(t_start: float) -> Trajectory:
                return self._planner.plan(req, self._start_state(req, t_start, tl))

            def still_wanted() -> None:
                if stream.epoch != epoch:
                    raise PlanningFailedError(
                        "a stop arrived while this motion was being planned; not started"
                    )
                self._require_ready()

            def commit(t_start: float, traj: Trajectory) -> str:
                motion_id = uuid.uuid4().hex[:12]
                replaced = stream.splice([Segment(traj, t_start, motion_id)])
                # Under the lock of the splice: the streaming thread cannot tell of this
                # motion's end (a short one ends within a frame) before its start is told
                # (measured: a motion_finished that came before its motion_started).
                self.supervisor.replaced(replaced, motion_id, t_start)
                summary = traj.summary()
                ctx.emit("motion_started", motion_id, request=request, starts_at=t_start,
                         **summary)  # fmt: skip
                ctx.observe("plan", {"motion_id": motion_id, "start": t_start, "trajectory": traj})
                return motion_id

            motion_id, t_start, traj = ctx.clock.schedule_motion(
                stream, tl, plan, still_wanted, commit, ptp=req.kind == "ptp"
            )
        stream.send(ctx.now())  # the new samples go out now, not at the next tick
        summary = traj.summary()
        out = {"ok": True, "motion_id": motion_id, "starts_at": t_start, **summary}
        if req.tag is not None:
            out["tag"] = req.tag
        return out

    # ---- stop, reset, status, events -------------------------------------------------

    def stop(self, body: bytes) -> dict[str, Any]:
        if self.stream.timeline is None:
            raise FaultActiveError("no feedback from the drives yet: nothing is moving")
        t_start, duration = self.supervisor.stop("requested")
        if self.servo is not None:
            self.servo.end_after_stop(t_start + duration)
        return {"ok": True, "starts_at": t_start, "duration": duration}

    def reset(self, body: bytes) -> dict[str, Any]:
        sup, ctx = self.supervisor, self.ctx
        with self._command_lock, ctx.lock:
            if sup.fault is None:
                return {"ok": True, "cleared": None}
            tl = self.stream.timeline
            if tl is not None and tl.segment_at(ctx.now()) is not None:
                raise FaultActiveError("the stop is still running; reset when at rest")
            if sup.missing():
                raise FaultActiveError("feedback from the drives is still missing")
            cleared, sup.fault = sup.fault, None
            self.stream.brake = False  # released: the hold below re-enables the drives
            fb = sup.feedback
            if sup.drives_braked and fb is not None:
                # Braked drives stand wherever the brake caught them and take no setpoint
                # that does not hold them there: take over from where they stand.
                # On the simulated clock the hold starts after the braked setpoints already
                # sent: replacing them raced the drives, which may have played them once a
                # runner raised their budget (1 run in 4 re-enabled a cycle later, and its
                # hash differed).
                self.stream.hold_here(fb[1], after_sent=not ctx.clock.supersedes_sent())
        ctx.emit("fault_cleared", None, fault=cleared)
        return {"ok": True, "cleared": cleared}

    def status(self, body: bytes) -> dict[str, Any]:
        ctx, sup = self.ctx, self.supervisor
        if body.strip() == b'{"brief":true}':  # a runner's poll: the clock, no kinematics
            with ctx.lock:
                servo = self.servo
                return {"ok": True, "t": ctx.now(), "clock": ctx.cfg.clock, "fault": sup.fault,
                        "servo_handled": 0 if servo is None else servo.handled,
                        "servo_planned": -1 if servo is None else servo.planned_seq}  # fmt: skip
        with ctx.lock:  # on the sim clock: a consistent picture between two feedbacks
            now = ctx.now()
            msg = sup.state_message(now)
            tl = self.stream.timeline
            cmd = tl.state_at(tl.grid(now)).pose.to_dict() if tl is not None else None
        # pose_cmd: the commanded platform pose (a timed trajectory's first pose is it).
        if self.servo is not None:  # the state's servo part, and the stream's counts
            idle = {"session": None, "seq": None, "target": None, "limited": None}
            msg["servo"] = {**(msg["servo"] or idle), **self.servo.status()}
        return {"ok": True, **msg, "pose_cmd": cmd, "fault": sup.fault}

    def recent(self, body: bytes) -> dict[str, Any]:
        """``{}`` or ``{"since": SEQ}``: the kept events (numbered after SEQ), oldest first."""
        d = decode_body(body)
        if not isinstance(d, dict) or set(d) - {"since"}:
            raise InvalidRequestError('expected {} or {"since": SEQ}', field="body")
        since = d.get("since")
        if since is not None and (isinstance(since, bool) or not isinstance(since, int)):
            raise InvalidRequestError("since: expected an event number (integer)", field="since")
        return {"ok": True, "events": self.ctx.events.recent(since)}

    # ---- config and travel -----------------------------------------------------------

    def _config_reply(self) -> dict[str, Any]:
        cfg = self.ctx.cfg
        return {
            "ok": True,
            "soft_limits": None if self.soft_limits is None else self.soft_limits.to_dict(),
            "clock": cfg.clock,
            "dt": cfg.dt,
            "model": cfg.model,
            "following_error_limit": cfg.following_error_limit,
            "feedback_timeout": cfg.feedback_timeout,
            "goal_tolerance": cfg.goal.position,
            "goal_time": cfg.goal.time,
            # What a motion reply's limit ratios are ratios of, for a client without the
            # robot's description file (prrs run's peak forces).
            "slider_force_limit": self.ctx.robot.limits.slider.force,
        }

    def config_read(self, body: bytes) -> dict[str, Any]:
        """``{}`` (or nothing): the settings, as ``{ns}/config`` with ``{}``. A key of its
        own, so that access control can let observers read but not set."""
        d = decode_body(body)
        if d != {}:
            raise InvalidRequestError("config/read: expected {} (it only reads)", field="body")
        return self._config_reply()

    def config(self, body: bytes) -> dict[str, Any]:
        """``{}``: the settings; ``{"soft_limits": null | {"min": [6], "max": [6]}}``: set
        (or clear) the box on the platform pose in base coordinates that every sample of
        every later motion and check must keep. A box that the commanded pose, now or
        where the scheduled motion ends, lies outside is refused: no motion could start."""
        d = decode_body(body)
        if not isinstance(d, dict):
            raise InvalidRequestError(f"body: expected a JSON object, got {describe(d)}",
                                      field="body")  # fmt: skip
        unknown = sorted(str(k) for k in d if k != "soft_limits")
        if unknown:
            raise InvalidRequestError(
                f"unknown or read-only setting(s) {unknown}; settable: ['soft_limits']",
                field=unknown[0],
            )
        if "soft_limits" in d:
            box = SoftLimits.from_value(d["soft_limits"])
            with self._command_lock:  # not while a motion is being planned and spliced
                if box is not None:
                    self._require_inside(box)
                self.soft_limits = box
        return self._config_reply()

    def _require_inside(self, box: SoftLimits) -> None:
        tl = self.stream.timeline
        if tl is None:
            return
        with self.ctx.lock:
            states = [tl.state_at(tl.grid(self.ctx.now())), tl.final_hold.state]
        for where, s in zip(("now", "at the end of the scheduled motion"), states, strict=True):
            x = np.concatenate([s.position, rpy_from_matrix(s.rotation)])
            hit = box.outside(x)
            if hit is not None:
                _, i, side = hit
                raise InvalidRequestError(
                    f"soft_limits.{side}[{i}]: the commanded pose {where} has {AXES[i]} = "
                    f"{x[i]:.6g}, outside the box; no motion could start",
                    field=f"soft_limits.{side}[{i}]",
                    axis=AXES[i],
                    value=float(x[i]),
                )

    def travel(self, body: bytes) -> dict[str, Any]:
        """``{"direction": [6], "from": POSE?}``: how far the platform can go from ``from``
        (default: the commanded pose now) along the unit 6-D direction [d_v; d_ω] in base
        coordinates, the pose at s being (p + s d_v, exp(s d_ω) R)
        (:func:`control.workspace.travel_range`)."""
        d = json_object(decode_body(body), None, ("direction", "from"))
        v = d.get("direction")
        if not (isinstance(v, list) and len(v) == 6):
            raise InvalidRequestError(
                f"direction: expected 6 finite numbers [dx, dy, dz, wx, wy, wz], got {describe(v)}",
                field="direction",
            )
        direction = np.array([number_in_range(x, *DIRECTION_RANGE, f"direction[{i}]", unit="",
                                              field="direction")
                              for i, x in enumerate(v)])  # fmt: skip
        if not np.linalg.norm(direction) >= MIN_DIRECTION_NORM:
            raise InvalidRequestError(
                f"direction: its norm is under {MIN_DIRECTION_NORM:g}: no direction",
                field="direction",
                range=[MIN_DIRECTION_NORM, None],
            )
        if "from" in d:
            pose = Pose.from_dict(d["from"], "from")
            p, R = np.array(pose.position), pose.rotation
        else:
            tl = self.stream.timeline
            if tl is None:
                raise InvalidRequestError(
                    "from: no commanded pose yet (no feedback from the drives); give a pose",
                    field="from",
                )
            with self.ctx.lock:
                s = tl.state_at(tl.grid(self.ctx.now()))
            p, R = s.position, s.rotation
        robot = self.ctx.robot
        ik = inverse_kinematics(robot, p, R)
        if not ik.reachable[0]:
            raise InvalidRequestError(
                "from: the start pose is not reachable: " + "; ".join(ik.why(0)), field="from"
            )
        t = travel_range(robot, p, R, direction)
        u = direction / np.linalg.norm(direction)
        end_p = p + t.distance * u[:3]
        end_R = exp_so3(t.distance * u[3:]) @ R
        return {
            "ok": True,
            "distance": t.distance,
            "chain": t.limiting_chain,
            "reason": t.reason,
            "direction": u.tolist(),
            "from": {"position": [float(x) for x in p], "rpy": rpy_from_matrix(R).tolist()},
            "to": {"position": end_p.tolist(), "rpy": rpy_from_matrix(end_R).tolist()},
        }
