"""A service and simulated drives on the simulated clock, with time handed out by a runner.

:class:`SimRun` starts ``prrs serve`` and ``prrs sim`` with ``--clock sim`` on loopback,
the drives with a time budget of 0: nothing moves until the runner says "run until T"
(``{ns}/sim/run``). The runner then waits until the *service* has processed the
feedback at T, so a request it sends next is handled at ``now = T`` exactly, on any host.
That is what makes a run repeatable to the bit: requests land at simulated instants, and
the physics between them is a pure function of the setpoints (docs/clocks.md).

:func:`run_script` plays a script (:mod:`service.stack.script`) on it and reports each step's
outcome; ``prrs run``, ``prrs demo`` and :mod:`service.testing` are built on the two.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from control.errors import PrrsError
from service.stack.drive_nodes import snapped
from service.stack.launch import LocalStack
from service.stack.script import Step

# numpy, the robot model and the client are imported where they are used: ``prrs run``
# starts the stack before it imports them (LocalStack imports them while its children boot).
if TYPE_CHECKING:
    import numpy as np

    from control.pose import Pose
    from control.robot import Robot
    from service.client import Client

#: Simulated time between looks for the end of a motion [s].
END_POLL = 0.010
#: How long past its planned end a motion may take to end before the run gives up [s]
#: (the goal time, 0.5 s by default, decides long before).
END_PATIENCE = 10.0

_ENDINGS = ("motion_finished", "motion_failed", "motion_replaced")


class RunError(PrrsError):
    """The run could not go on (a process died, time did not advance)."""

    code = "run_failed"


class SimRun:
    """The stack on the simulated clock, and the time budget (see the module docstring)."""

    def __init__(
        self,
        tmp: Path,
        *,
        robot_file: str | None = None,
        sim_args: Sequence[str] = (),
        serve_args: Sequence[str] = (),
        record: bool = False,
        wall_timeout: float = 120.0,
        drives: str = "sim",
        drives_config: str | None = None,
    ) -> None:
        robot = ("--robot", robot_file) if robot_file else ()
        self._stack_args: dict[str, Any] = {
            "serve_args": (*robot, *serve_args),
            "sim_args": (*robot, "--until", "0", *sim_args),
            "clock": "sim",
            "record": record,
            "drives": drives,
            "drives_config": drives_config,
        }
        self.tmp = tmp
        self.wall_timeout = wall_timeout
        self._start()

    def _start(self) -> None:
        self.stack = LocalStack(self.tmp, **self._stack_args)
        self.client: Client = self.stack.client
        self.t = 0.0
        #: Where this world's time began (0, or where the latest :meth:`reset_world` put
        #: it): a test's origin.
        self.t0 = 0.0
        # The drives' time grid (a CANopen master's cycle, 4 ms; the plant's 1 ms step):
        # the runner's instants snap up to it, so that the drives can stop exactly there.
        self.period = float(self.drives().get("period") or 1e-3)
        self.events: list[dict[str, Any]] = []
        self._seq = -1

    @property
    def keys(self) -> dict[str, str]:
        return self.stack.keys

    @property
    def session(self) -> Any:
        """The runner's zenoh session (for queries of your own)."""
        return self.stack.session

    def close(self) -> None:
        self.stack.close()

    def dead(self) -> list[str]:
        """The processes of the stack that have exited ("serve", "sim"), with their
        status, e.g. ``["serve (exit status 1)"]``; empty while all run."""
        return [f"{w} (exit status {p.returncode})" for w, p in self.stack.procs.items()
                if p.poll() is not None]  # fmt: skip

    def restart(self) -> None:
        """Stop what is left of the stack and start a fresh one (logs go on in ``tmp``)."""
        self.stack.close()
        self._start()

    def reset_world(self) -> None:
        """A new world for the next test, on the running stack: the plant at home at rest,
        unbraked, its noise reseeded; the service as just started (no fault, brake, soft
        limits, motion or hold of the old world); :attr:`events` and the recorded setpoints
        and feedback emptied. Time goes on, to the next whole second (:attr:`t0`), and the
        feedback hash restarts there (``{ns}/sim/reset``, docs/testing.md)."""
        self.new_events()  # the old world's, so that none counts as lost
        reply = self._ask(self.stack.keys["sim_reset"], {})
        origin = float(reply["origin"])
        deadline = time.monotonic() + self.wall_timeout
        while not any(e["event"] == "world_reset" and e["detail"]["origin"] == origin
                      for e in self.new_events()):  # fmt: skip
            if time.monotonic() > deadline:
                raise RunError(f"the service did not start over at t = {origin:.3f} s; logs "
                               f"in {self.stack.tmp}")  # fmt: skip
            time.sleep(0.001)
        self.stack.forget_before(origin)
        self.events = []
        self.t = self.t0 = origin

    def __enter__(self) -> SimRun:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- time ------------------------------------------------------------------------

    def drives(self, until: float | None = None, *, wait: bool = False) -> dict[str, Any]:
        """The drives' report (time, feedback hash, true pose); with ``until``, first set
        the budget to it (``math.inf``: none), and with ``wait``, reply once there."""
        body: dict[str, Any] = (
            {} if until is None else {"until": None if math.isinf(until) else until}
        )
        if wait:
            body["wait"] = True
        return self._ask(self.stack.keys["sim_run"], body)

    def _ask(self, key: str, body: dict[str, Any]) -> dict[str, Any]:
        """The simulated drives' reply on ``key``; RunError if they refuse or are silent."""
        for reply in self.stack.session.get(key, payload=json.dumps(body).encode(),
                                            timeout=70.0):  # fmt: skip
            if reply.ok is not None:
                msg: dict[str, Any] = json.loads(reply.ok.payload.to_bytes())
                if not msg.get("ok"):
                    raise RunError(f"the simulated drives refused: {msg.get('error')}")
                if msg.get("failed"):  # a frame lost on a lossless bus: no retry
                    raise RunError(f"the drives' cycle failed: {msg['failed']['message']}")
                return msg
        raise RunError(f"no reply from the simulated drives; logs in {self.stack.tmp}")

    def run_freely(self) -> None:
        """Lift the budget: the drives run as far as the setpoints go (no longer exact)."""
        self.drives(until=math.inf)

    def run_until(self, t: float) -> None:
        """Let simulated time run to ``t`` [s] and wait until the service has processed it.
        Does nothing if time is already there. ``t`` snaps up to the drives' time grid
        (``period``)."""
        t = snapped(t, self.period)
        if t <= self.t:
            return
        self.drives(until=t, wait=True)  # replies once the drives are there
        deadline = time.monotonic() + self.wall_timeout
        while True:
            s = self.client.request("status", b'{"brief":true}')
            if s["t"] >= t - 1e-9 and self._recorded(t):
                self.t = float(s["t"])
                return
            if time.monotonic() > deadline:
                raise RunError(
                    f"simulated time stayed at {s['t']:.3f} s, short of {t:.3f} s, for "
                    f"{self.wall_timeout:g} s of wall time; logs in {self.stack.tmp}"
                )
            time.sleep(0.001)

    def _recorded(self, t: float) -> bool:
        """With ``record``: the stack's recorder has the feedback and the setpoints up to
        ``t`` too."""
        if not self.stack.record:
            return True
        # The setpoints come on another link than the feedback: both.
        fb, cmd = self.stack.latest("feedback"), self.stack.latest("cmd")
        return (fb is not None and fb["t"] >= t - 1e-9
                and cmd is not None and cmd["samples"][-1]["t"] >= t - 1e-9)  # fmt: skip

    def advance(self, dt: float) -> None:
        self.run_until(self.t + dt)

    def wait_servo(self, handled: int, answered: Callable[[], int] | None = None) -> None:
        """Wait (time standing) until the service has taken ``handled`` servo messages in
        all: a message published now is then planned at this simulated instant. With
        ``answered`` (the latest ``servo_seq`` this process has seen on ``{ns}/cmd``),
        also until the plan of the latest message planned has been seen going out: the
        drives, which get it from the same put, then have it before time runs on."""
        deadline = time.monotonic() + self.wall_timeout
        while True:
            s = self.client.request("status", b'{"brief":true}')
            planned = int(s.get("servo_planned", -1))
            if int(s.get("servo_handled", 0)) >= handled and (
                answered is None or answered() >= planned
            ):
                return
            if time.monotonic() > deadline:
                raise RunError(
                    f"the service did not take servo message {handled} in "
                    f"{self.wall_timeout:g} s of wall time; logs in {self.stack.tmp}"
                )
            time.sleep(0.0005)

    def servo_stream(
        self,
        times: Sequence[float],
        poses: Sequence[Sequence[float]],
        *,
        start: dict[str, Any] | None = None,
        rate: float | None = None,
        jitter: float = 0.0,
        drop: float = 0.0,
        seed: int = 0,
        stop: bool = True,
    ) -> dict[str, Any]:
        """Arm a servo session (``start``: the body of ``servo/start``), deliver the
        targets ``times`` [s from now] and ``poses`` [x, y, z(, roll, pitch, yaw)] at
        simulated instants (:mod:`service.stack.servo_stream`: ``rate`` resamples, seeded
        ``jitter`` and ``drop``), then, with ``stop``, ``servo/stop`` and time until the
        session has ended. Returns ``{"session", "delivered", "ended"}`` (the
        servo_ended event, or None without ``stop``)."""
        from service.stack.servo_stream import check_targets, deliver, resample, schedule

        times, poses = check_targets(list(times), [list(p) for p in poses])
        if rate is not None:
            times, poses = resample(times, poses, rate)
        reply = self.client.request("servo_start", start or {})
        session = reply["session"]
        t0 = self.t
        sent = deliver(self, session, schedule(times, poses, jitter=jitter, drop=drop,
                                               seed=seed), t0)  # fmt: skip
        ended = None
        if stop:
            since = self.last_seq
            self.new_events()
            since = max(since, -1)
            self.client.request("servo_stop", {})
            ended = self.wait_event("servo_ended", since_seq=since)
        return {"session": session, "delivered": sent, "ended": ended}

    # ---- requests and events ---------------------------------------------------------

    def new_events(self) -> list[dict[str, Any]]:
        """Events since the last call, in order (from ``{ns}/events/recent``, so none is
        lost to a congested subscription)."""
        reply = self.client.request("recent", {"since": self._seq})
        new: list[dict[str, Any]] = reply["events"]
        if new and new[0]["seq"] != self._seq + 1:
            raise RunError(f"events {self._seq + 1}..{new[0]['seq'] - 1} were lost")
        if new:
            self._seq = new[-1]["seq"]
        self.events.extend(new)
        return new

    def wait(self, motion_id: str, *, end: float | None = None) -> dict[str, Any]:
        """Run time until ``motion_id`` ends (finished, failed, replaced); returns that
        event. ``end``: its planned end, where to look first."""
        if end is not None:
            self.run_until(math.ceil(end / 1e-3 - 1e-6) * 1e-3)
        limit = self.t + END_PATIENCE + (0.0 if end is None else max(0.0, end - self.t))
        while True:
            self.new_events()
            for e in reversed(self.events):
                if e["motion_id"] == motion_id and e["event"] in _ENDINGS:
                    return e
                if e["event"] == "motion_started" and e["motion_id"] == motion_id:
                    break
            if self.t > limit:
                raise RunError(f"motion {motion_id} did not end by t = {self.t:.3f} s")
            self.advance(END_POLL)

    def wait_stopped(self, since_seq: int) -> dict[str, Any]:
        """Run time until a ``stopped`` event numbered after ``since_seq``."""
        return self.wait_event("stopped", since_seq=since_seq)

    def wait_event(
        self,
        name: str,
        motion_id: str | None = None,
        *,
        since_seq: int = -1,
        patience: float = END_PATIENCE,
    ) -> dict[str, Any]:
        """Run time (in steps of 10 ms) until an event ``name`` (of ``motion_id``, if
        given) numbered after ``since_seq``; at most ``patience`` simulated seconds."""
        limit = self.t + patience
        while True:
            self.new_events()
            for e in self.events:
                if (e["seq"] > since_seq and e["event"] == name
                        and (motion_id is None or e["motion_id"] == motion_id)):  # fmt: skip
                    return e
            if self.t > limit:
                raise RunError(f"no {name} event by t = {self.t:.3f} s")
            self.advance(END_POLL)

    @property
    def last_seq(self) -> int:
        """The number of the latest event seen (−1: none)."""
        return self._seq

    def true_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The simulated platform's true pose now (position, rotation)."""
        import numpy as np

        d = self.drives()
        return np.asarray(d["true_position"]), np.asarray(d["true_rotation"]).reshape(3, 3)


@contextmanager
def sim_run(tmp: Path, **kwargs: Any) -> Iterator[SimRun]:
    run = SimRun(tmp, **kwargs)
    try:
        yield run
    finally:
        run.close()


# ---- scripts ---------------------------------------------------------------------------


@dataclass
class MotionRow:
    """One step's outcome in the report of ``prrs run``."""

    step: int  # 1-based
    motion_id: str | None
    kind: str | None
    tag: str | None
    outcome: str | None = None  # finished, replaced, stopped, failed, refused, ended
    duration: float | None = None
    max_following_error: float | None = None
    final_position_error: float | None = None
    final_angle_error: float | None = None
    peak_force: float | None = None
    error: dict[str, Any] | None = None
    starts_at: float | None = None
    binding_limit: str | None = None

    def report(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class RunReport:
    ok: bool
    sim_time: float
    wall_time: float
    feedback_sha256: str
    motions: list[MotionRow] = field(default_factory=list)
    fault: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "clock": "sim",
            "sim_time": self.sim_time,
            "wall_time": self.wall_time,
            "feedback_sha256": self.feedback_sha256,
            "motions": [m.report() for m in self.motions],
            "fault": self.fault,
        }


def _outcome(row: MotionRow, end: dict[str, Any], events: list[dict[str, Any]]) -> None:
    d = end["detail"]
    row.max_following_error = d.get("max_following_error")
    if end["event"] == "motion_finished":
        row.outcome = "finished"
        row.final_position_error = d.get("position_error")
        row.final_angle_error = d.get("angle_error")
    elif end["event"] == "motion_failed":
        row.outcome = "failed"
        row.error = {"code": d.get("code", "failed"), "message": d.get("message", "")}
    else:  # replaced: by a later motion, or by a stop (requested, or a fault's)
        row.outcome = "stopped" if d.get("by") == "stop" else "replaced"
        faults = [e for e in events if e["event"] == "fault" and e["seq"] < end["seq"]
                  and e["t"] >= (row.starts_at or 0.0)]  # fmt: skip
        if faults and row.outcome == "stopped":
            f = faults[-1]["detail"]
            row.outcome = "failed"
            row.error = {"code": f.get("code"), "message": f.get("message")}


def run_script(run: SimRun, steps: list[Step], robot: Robot | None = None) -> RunReport:
    """Play ``steps`` on ``run`` (see :mod:`service.stack.script`) and report every step.
    Peak forces are the replies' force ratios times ``robot``'s slider force limit, or
    without it the service's (``{ns}/config/read``: the robot model need not load here)."""
    from service.client import ServiceTimeoutError

    force_limit = (robot.limits.slider.force if robot is not None
                   else float(run.client.config()["slider_force_limit"]))  # fmt: skip

    began = time.monotonic()
    rows: list[MotionRow] = []
    open_rows: dict[str, MotionRow] = {}  # motion id → its row, until it ends
    sent_by_script: set[str] = set()  # what the script's own later steps replaced
    prev_start = 0.0
    prev_motion: str | None = None
    prev_stop_seq: int | None = None

    def settle_ended() -> None:
        for e in run.events:
            mid = e["motion_id"]
            if mid in open_rows and e["event"] in _ENDINGS:
                _outcome(open_rows.pop(mid), e, run.events)

    for step in steps:
        if step.at is not None:  # from the start of the run: this world's origin
            run.run_until(run.t0 + step.at)
        elif step.after is not None:
            run.run_until(prev_start + step.after)
        elif prev_motion is not None and prev_motion in open_rows:
            row = open_rows[prev_motion]
            run.wait(prev_motion, end=(row.starts_at or 0.0) + (row.duration or 0.0))
        elif prev_stop_seq is not None:
            run.wait_stopped(prev_stop_seq)
        run.new_events()
        settle_ended()
        body = step.body
        row = MotionRow(step.index + 1, None, body.get("kind") if step.action == "request"
                        else step.action, body.get("tag") if isinstance(body.get("tag"), str)
                        else None)  # fmt: skip
        rows.append(row)
        prev_motion, prev_stop_seq = None, None
        seq_before = run.events[-1]["seq"] if run.events else -1
        if step.action == "servo":
            sent_by_script.update(open_rows)  # a servo stream replaces what runs
            prev_start = row.starts_at = run.t
            try:
                out = run.servo_stream(body["times"], body["poses"], start=body["start"],
                                       rate=body["rate"], jitter=body["jitter"],
                                       drop=body["drop"], seed=body["seed"])  # fmt: skip
            except ServiceTimeoutError:
                raise
            except PrrsError as exc:
                row.outcome, row.error = "refused", {"code": exc.code, "message": exc.message}
                continue
            ended = out["ended"]
            row.duration = float(ended["t"]) - prev_start
            row.outcome = "ended" if ended["detail"]["reason"] == "stopped" else "failed"
            if row.outcome == "failed":
                why = ended["detail"]["reason"]
                row.error = {"code": f"servo_{why}", "message": f"the servo session ended: {why}"}
            continue
        try:
            if step.action == "request":
                reply = run.client.request("motion", body)
            else:
                reply = run.client.request("stop", {})
        except ServiceTimeoutError:
            raise
        except PrrsError as exc:
            row.outcome, row.error = "refused", {"code": exc.code, "message": exc.message}
            prev_start = run.t
            continue
        sent_by_script.update(open_rows)  # whatever runs now was replaced by the script
        prev_start = float(reply["starts_at"])
        row.starts_at, row.duration = prev_start, float(reply["duration"])
        if step.action == "request":
            row.motion_id = reply["motion_id"]
            row.kind = reply.get("kind", row.kind)
            row.binding_limit = reply.get("binding_limit")
            ratio = reply.get("limit_ratios", {}).get("slider_force")
            if ratio is not None:
                row.peak_force = float(ratio) * force_limit
            open_rows[reply["motion_id"]] = row
            prev_motion = reply["motion_id"]
        else:
            row.motion_id = None
            prev_stop_seq = seq_before
            row.outcome = "finished"
    # The last step's motion, and any still running, to their ends.
    for mid in list(open_rows):
        row = open_rows[mid]
        end = run.wait(mid, end=(row.starts_at or 0.0) + (row.duration or 0.0))
        _outcome(open_rows.pop(mid), end, run.events)
    if prev_stop_seq is not None:
        run.wait_stopped(prev_stop_seq)
    run.new_events()
    status = run.client.status()
    drives = run.drives()
    fault = status.get("fault")
    ok = fault is None and all(
        r.outcome in ("finished", "ended")
        or (r.outcome in ("replaced", "stopped") and r.motion_id in sent_by_script)
        for r in rows
    )
    sim_time = float(drives["t"]) - float(drives.get("origin", 0.0))  # since the origin
    return RunReport(ok, sim_time, time.monotonic() - began,
                     drives["feedback_sha256"], rows, fault)  # fmt: skip


def format_report(report: RunReport, names: Sequence[str] | None = None) -> str:
    """The report as a table for people (µm, degrees), one row per step."""

    def um(v: float | None) -> str:
        return "–" if v is None else f"{v * 1e6:.1f} µm"

    head = (f"{'step':<34} {'outcome':<9} {'duration':>9} {'binding limit':<22} "
            f"{'peak force':>10} {'max follow err':>14} {'final pose error':>22}")  # fmt: skip
    lines = [head, "-" * len(head)]
    for i, r in enumerate(report.motions):
        name = names[i] if names else f"{r.step}: {r.kind}" + (f" ({r.tag})" if r.tag else "")
        ang = "" if r.final_angle_error is None else f"{math.degrees(r.final_angle_error):.5f}°"
        dur = "–" if r.duration is None else f"{r.duration:.3f} s"
        force = "–" if r.peak_force is None else f"{r.peak_force:.1f} N"
        lines.append(
            f"{name:<34} {r.outcome or '?':<9} {dur:>9} {r.binding_limit or '':<22} "
            f"{force:>10} {um(r.max_following_error):>14} "
            f"{um(r.final_position_error):>12} {ang:>9}"
        )
        if r.error:
            lines.append(f"    {r.error.get('code')}: {r.error.get('message')}")
    speed = report.sim_time / report.wall_time if report.wall_time > 0 else math.inf
    lines.append(
        f"simulated {report.sim_time:.3f} s in {report.wall_time:.2f} s of wall time "
        f"({speed:.2f} simulated seconds per wall second); feedback sha256 "
        f"{report.feedback_sha256[:16]}…"
    )
    if report.fault:
        lines.append(f"fault latched: {report.fault.get('code')}: {report.fault.get('message')}")
    lines.append("run " + ("ok" if report.ok else "NOT ok"))
    return "\n".join(lines)


def target_pose(body: dict[str, Any]) -> Pose | None:
    """Where a motion body ends, the platform pose in base coordinates (ptp target, last
    waypoint or last pose of a trajectory, through its tool and work frames), if it says
    so: not for a relative move (that depends on where the robot is)."""
    from control.pose import Pose
    from planner.frames import Frames, platform_pose

    try:
        kind = body.get("kind")
        if kind == "ptp" and not body.get("relative"):
            end = Pose.from_dict(body["target"], "target")
        elif kind == "path":
            end = Pose.from_dict(body["waypoints"][-1], "waypoints")
        elif kind == "trajectory":
            end = Pose.from_dict(body["poses"][-1], "poses")
        else:
            return None
        frames = Frames(*(Pose.from_dict(body.get(f, {"position": [0, 0, 0]}), f)
                          for f in ("tool", "work")))  # fmt: skip
        return platform_pose(frames, end)
    except (PrrsError, KeyError, IndexError, TypeError, AttributeError):
        return None
