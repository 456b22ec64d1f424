"""A small Python client of the motion service.

    with Client() as c:                          # peer on loopback, robot "hit6"
        reply = c.move([0.02, 0.1, -0.1], rpy=[0, 0, 0.05])
        c.wait(reply["motion_id"], progress=lambda s: print(s["progress"]))

Errors come back as the same typed exceptions the robot model raises
(:class:`~control.errors.UnreachableError`, ...), chosen by the reply's code; no reply in
time is :class:`ServiceTimeoutError` (a :class:`TimeoutError`).
"""

from __future__ import annotations

import json
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import zenoh

from control.errors import (
    InvalidRequestError,
    LimitViolationError,
    PlanningFailedError,
    PrrsError,
    SingularError,
    UnreachableError,
)
from control.pose import Pose
from service.network import make_config, open_session
from service.protocol import DEFAULT_ROBOT_ID, FaultActiveError, keys

if TYPE_CHECKING:
    from service.servo_client import ServoStream


class ServiceInternalError(PrrsError):
    code = "internal"


class ServiceTimeoutError(PrrsError, TimeoutError):
    """No reply (or no awaited event) in time."""

    code = "timeout"


_ERRORS: dict[str, type[PrrsError]] = {
    "invalid_request": InvalidRequestError,
    "unreachable": UnreachableError,
    "limit_violation": LimitViolationError,
    "singular": SingularError,
    "planning_failed": PlanningFailedError,
    "fault_active": FaultActiveError,
    "internal": ServiceInternalError,
}

#: Events that end a motion, as :meth:`Client.wait` sees them.
_ENDINGS = {"motion_finished", "motion_failed", "motion_replaced", "fault"}


PoseLike = Pose | dict[str, Any] | Sequence[float]


def _frames(body: dict[str, Any], tool: PoseLike | None, work: PoseLike | None) -> None:
    if tool is not None:
        body["tool"] = _pose(tool)
    if work is not None:
        body["work"] = _pose(work)


def pose_body(p: PoseLike) -> dict[str, Any]:
    """A pose as the protocol writes it: a Pose, a ``{"position", "rpy"}`` dict, or
    a list x, y, z (and roll, pitch, yaw), in m and rad."""
    return _pose(p)


def _pose(p: PoseLike) -> dict[str, Any]:
    if isinstance(p, Pose):
        return p.to_dict()
    if isinstance(p, dict):
        return p
    v = [float(x) for x in p]
    return {"position": v[:3], "rpy": v[3:6] if len(v) == 6 else [0.0, 0.0, 0.0]}


class Client:
    """Requests, status and waiting for motions over zenoh (see the module docstring)."""

    def __init__(
        self,
        *,
        robot_id: str = DEFAULT_ROBOT_ID,
        config: zenoh.Config | None = None,
        session: zenoh.Session | None = None,
        timeout: float = 5.0,
    ) -> None:
        self._own = session is None
        self.session = session or open_session(config or make_config(role="client"))
        self.keys, self.timeout = keys(robot_id), timeout
        self._events: deque[dict[str, Any]] = deque(maxlen=1000)
        self._cond = threading.Condition()
        self._states: queue.Queue[dict[str, Any]] = queue.Queue(maxsize=50)
        self._subs = [
            self.session.declare_subscriber(self.keys["events"], self._on_event),
        ]

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        if self._own:
            self.session.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _on_event(self, sample: zenoh.Sample) -> None:
        with self._cond:
            self._events.append(json.loads(sample.payload.to_bytes()))
            self._cond.notify_all()

    # ---- requests --------------------------------------------------------------------

    def request(
        self,
        name: str,
        body: dict[str, Any] | bytes | None = None,
        *,
        timeout: float | None = None,
    ) -> dict[str, Any]:
        """One query to ``{ns}/<name>``; returns the reply or raises its typed error.
        ``timeout`` [s] overrides the client's for this query (a long timed trajectory
        takes seconds to send and plan)."""
        payload = body if isinstance(body, bytes) else json.dumps(body or {}).encode()
        timeout = self.timeout if timeout is None else timeout
        replies = self.session.get(self.keys[name], payload=payload, timeout=timeout)
        for reply in replies:
            if reply.ok is None:
                continue
            msg: dict[str, Any] = json.loads(reply.ok.payload.to_bytes())
            if msg.get("ok"):
                return msg
            err = msg.get("error", {})
            cls = _ERRORS.get(err.get("code"), ServiceInternalError)
            raise cls(err.get("message", "error"), **err.get("details", {}))
        raise ServiceTimeoutError(
            f"no reply on {self.keys[name]} within {timeout:g} s: is a service for this "
            "robot running, and reachable from here (--connect, --zenoh-config)?"
        )

    def move(
        self,
        position: Sequence[float],
        rpy: Sequence[float] = (0.0, 0.0, 0.0),
        *,
        speed: float = 1.0,
        tag: str | None = None,
        check: bool = False,
        tool: PoseLike | None = None,
        work: PoseLike | None = None,
        relative: bool = False,
    ) -> dict[str, Any]:
        """A point-to-point move to ``position`` [m], ``rpy`` [rad]: the tool frame's pose
        in the work frame (``tool``: the tool frame in platform coordinates, ``work``: the
        work frame in base coordinates; default the platform and the base frame). With
        ``relative``, a displacement of the tool frame in work axes from the commanded
        pose (p + Δp, R(Δrpy) R)."""
        body: dict[str, Any] = {"kind": "ptp", "target": _pose([*position, *rpy]), "speed": speed}
        if relative:
            body["relative"] = True
        _frames(body, tool, work)
        if tag is not None:
            body["tag"] = tag
        return self.request("check" if check else "motion", body)

    def path(
        self,
        waypoints: Sequence[PoseLike],
        *,
        speed: float = 1.0,
        tag: str | None = None,
        check: bool = False,
        tool: PoseLike | None = None,
        work: PoseLike | None = None,
    ) -> dict[str, Any]:
        """A smooth path through ``waypoints`` (poses, dicts or [x, y, z, r, p, y]; the tool
        in the work frame, see :meth:`move`)."""
        body: dict[str, Any] = {"kind": "path", "waypoints": [_pose(w) for w in waypoints]}
        body["speed"] = speed
        _frames(body, tool, work)
        if tag is not None:
            body["tag"] = tag
        return self.request("check" if check else "motion", body)

    def trajectory(
        self,
        times: Sequence[float],
        poses: Sequence[PoseLike],
        *,
        tag: str | None = None,
        check: bool = False,
        tool: PoseLike | None = None,
        work: PoseLike | None = None,
        timeout: float | None = None,
    ) -> dict[str, Any]:
        """A timed trajectory: ``poses`` (the tool in the work frame) at ``times`` [s], t0 = 0
        and the first pose the commanded one (``status()["pose_cmd"]`` without frames),
        every time on the 1 ms grid; played as given, never rescaled."""
        body: dict[str, Any] = {
            "kind": "trajectory",
            "times": [float(t) for t in times],
            "poses": [_pose(p) for p in poses],
        }
        _frames(body, tool, work)
        if tag is not None:
            body["tag"] = tag
        if timeout is None:
            timeout = max(self.timeout, 10.0 + 5e-4 * len(body["poses"]))
        return self.request("check" if check else "motion", body, timeout=timeout)

    def config(self) -> dict[str, Any]:
        """The service's settings (``{ns}/config/read``: observers may ask too)."""
        return self.request("config_read", {})

    def set_soft_limits(self, low: Sequence[float], high: Sequence[float]) -> dict[str, Any]:
        """A box ``low`` ≤ [x, y, z, roll, pitch, yaw] ≤ ``high`` [m, rad] on the platform pose
        in base coordinates that every later motion and check keeps (operators only)."""
        box = {"min": [float(x) for x in low], "max": [float(x) for x in high]}
        return self.request("config", {"soft_limits": box})

    def clear_soft_limits(self) -> dict[str, Any]:
        return self.request("config", {"soft_limits": None})

    def travel(self, direction: Sequence[float], start: PoseLike | None = None) -> dict[str, Any]:
        """How far the platform can go along ``direction`` [dx, dy, dz, wx, wy, wz] (base
        frame, normalised) from ``start`` (default: the commanded pose):
        ``{"distance", "chain", "reason", ...}`` as :func:`control.workspace.travel_range`."""
        body: dict[str, Any] = {"direction": [float(x) for x in direction]}
        if start is not None:
            body["from"] = _pose(start)
        return self.request("travel", body)

    def stop(self) -> dict[str, Any]:
        return self.request("stop")

    def reset(self) -> dict[str, Any]:
        return self.request("reset")

    def status(self) -> dict[str, Any]:
        return self.request("status")

    def servo(
        self,
        *,
        input: str = "pose",
        timeout: float = 0.1,
        tool: PoseLike | None = None,
        work: PoseLike | None = None,
        speed: float = 1.0,
    ) -> ServoStream:
        """A servo session as a context manager (:mod:`service.servo_client`): armed now,
        ``send`` streams targets, leaving the block stops to rest and ends it."""
        from service.servo_client import ServoStream

        body: dict[str, Any] = {"input": input, "timeout": timeout, "speed": speed}
        _frames(body, tool, work)
        return ServoStream(self, body)

    # ---- waiting ---------------------------------------------------------------------

    def wait(
        self,
        motion_id: str,
        *,
        timeout: float | None = None,
        progress: Callable[[dict[str, Any]], None] | None = None,
        poll: float = 0.05,
    ) -> dict[str, Any]:
        """Block until the motion finishes (or is replaced, or a fault stops it); returns
        that event. ``progress`` gets the status every ``poll`` seconds meanwhile."""
        deadline = time.monotonic() + (timeout if timeout is not None else 600.0)
        while True:
            with self._cond:
                events = list(self._events)
                # Only what happened after the motion started can end it.
                starts = [
                    i
                    for i, e in enumerate(events)
                    if e.get("event") == "motion_started" and e.get("motion_id") == motion_id
                ]
                for ev in events[starts[0] + 1 :] if starts else events:
                    if ev.get("motion_id") == motion_id and ev.get("event") in _ENDINGS:
                        return ev
                    if starts and ev.get("event") == "fault":
                        return ev
                left = deadline - time.monotonic()
                if left <= 0:
                    raise ServiceTimeoutError(f"motion {motion_id} did not end within the timeout")
                self._cond.wait(min(poll, left))
            if progress is not None:
                try:
                    progress(self.status())
                except PrrsError:
                    pass

    def events(self) -> list[dict[str, Any]]:
        """The events seen so far (the most recent 1000)."""
        with self._cond:
            return list(self._events)
