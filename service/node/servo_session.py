"""One servo session: its settings, the checks of each stream message, and the target it
makes of the stream.

A session is armed by ``{ns}/servo/start`` and then follows ``{ns}/servo`` messages
``{"session", "seq", "pose" | "twist", "t"?}``. Each message is judged here in the order
it arrives: a wrong session, a stale or repeated ``seq``, a non-finite number or a
malformed message is dropped with its reason and counted, never followed. The target of
a pose stream carries the stream's own velocity and acceleration (differences of the
latest poses over the sender's ``t`` when it gives one, else over the arrival times), so
the follower can predict it between messages; a twist is the velocity of the tool origin
and the angular velocity in work axes.
"""

from __future__ import annotations

import math
import uuid
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from control.errors import InvalidRequestError, json_object, number_in_range
from control.pose import Pose
from control.screws import log_so3
from planner.frames import IDENTITY, Frames, platforms_from_tools
from planner.request import MIN_SPEED
from service.protocol import decode

Array = NDArray[np.float64]

INPUTS = ("pose", "twist")
#: The timeout a session may ask for [s]: from two control periods to ten seconds.
TIMEOUT_RANGE = (0.002, 10.0)
DEFAULT_TIMEOUT = 0.1
#: A session without a valid message for this long ends [s].
IDLE_END = 10.0
#: Drop reasons, as counted and reported.
REASONS = ("session", "stale", "nan", "malformed")
#: Largest ``seq`` (a JSON integer any client can write).
MAX_SEQ = 2**53


class RejectedError(Exception):
    """A stream message that is dropped, with why (one of :data:`REASONS`)."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class SessionSettings:
    """What ``{ns}/servo/start`` asked for."""

    input: str
    timeout: float
    speed: float
    frames: Frames

    @classmethod
    def parse(cls, d: Any) -> SessionSettings:
        """The body of a start; InvalidRequestError naming the field otherwise."""
        d = json_object(d, None, ("input", "timeout", "tool", "work", "speed"))
        kind = d.get("input", "pose")
        if kind not in INPUTS:
            raise InvalidRequestError(
                f"input: expected one of {list(INPUTS)}, got {kind!r}", field="input"
            )
        timeout = number_in_range(d.get("timeout", DEFAULT_TIMEOUT), *TIMEOUT_RANGE, "timeout",
                                  unit="s", field="timeout")  # fmt: skip
        speed = number_in_range(d.get("speed", 1.0), MIN_SPEED, 1.0, "speed", unit="",
                                field="speed")  # fmt: skip
        tool = Pose.from_dict(d["tool"], "tool") if "tool" in d else IDENTITY
        work = Pose.from_dict(d["work"], "work") if "work" in d else IDENTITY
        return cls(kind, float(timeout), float(speed), Frames(tool, work))


@dataclass(frozen=True)
class StreamTarget:
    """A valid message, in platform coordinates of the base frame: the pose (pose mode)
    or None, the velocity [v; ω] (6,) and acceleration (6,) of the target, and the stream
    period it was measured over [s] (0: the first message)."""

    seq: int
    position: Array | None
    rotation: Array | None
    velocity: Array
    acceleration: Array
    period: float
    arrived: float  # service time [s]
    raw: dict[str, Any]  # the message's pose or twist, as sent (for the state)
    chord: Array  # (6,) the mean velocity since the message before (zero: none)
    jerk: Array | None = None  # (6,) the target's, estimated from the stream
    bend: Array | None = None  # (6,) the chords' difference quotient (acceleration then)


@dataclass
class ServoSession:
    """A running session: its settings, the latest valid message, the counters."""

    settings: SessionSettings
    started: float  # service time [s]
    id: str = field(default_factory=lambda: uuid.uuid4().hex[:12])
    last_seq: int = -1
    latest: StreamTarget | None = None
    last_valid: float = -math.inf  # service time of the latest valid message [s]
    timed_out: bool = False
    limited: dict[str, str] | None = None
    received: int = 0
    dropped: int = 0
    stale: int = 0
    pending: Counter[str] = field(default_factory=Counter)  # drops not reported yet
    _sender_t: float | None = None

    def take(self, payload: bytes, now: float) -> StreamTarget:
        """Judge one message arriving at ``now``; the target it makes, or
        :class:`RejectedError` (counted)."""
        self.received += 1
        try:
            target = self._judge(payload, now)
        except RejectedError as why:
            self.dropped += 1
            self.stale += why.reason == "stale"
            self.pending[why.reason] += 1
            raise
        self.last_seq, self.latest, self.last_valid = target.seq, target, now
        return target

    def _judge(self, payload: bytes, now: float) -> StreamTarget:
        try:
            d = decode(payload)
        except (ValueError, RecursionError):
            raise RejectedError("malformed", "not JSON") from None
        if not isinstance(d, dict):
            raise RejectedError("malformed", "not a JSON object")
        kind = self.settings.input
        unknown = set(d) - {"session", "seq", "t", kind}
        if unknown or kind not in d:
            raise RejectedError(
                "malformed", f"expected session, seq, {kind} and t; got {sorted(d)}"
            )
        if d.get("session") != self.id:
            raise RejectedError("session", f"not this session ({d.get('session')!r})")
        seq = d.get("seq")
        if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq <= MAX_SEQ:
            raise RejectedError("malformed", "seq: expected an integer ≥ 0")
        sender_t = d.get("t")
        numbers = _numbers(d[kind]) + ([sender_t] if sender_t is not None else [])
        if any(isinstance(x, float) and not math.isfinite(x) for x in numbers):
            raise RejectedError("nan", "a number is NaN or infinite")
        if seq <= self.last_seq:
            raise RejectedError("stale", f"seq {seq} is not after {self.last_seq}")
        if sender_t is not None and (isinstance(sender_t, bool)
                                     or not isinstance(sender_t, int | float)):  # fmt: skip
            raise RejectedError("malformed", "t: expected a number of seconds")
        try:
            target = self._target(d[kind], seq, now, None if sender_t is None else float(sender_t))
        except InvalidRequestError as exc:
            raise RejectedError("malformed", str(exc)) from None
        return target

    def _target(self, body: Any, seq: int, now: float, sender_t: float | None) -> StreamTarget:
        frames = self.settings.frames
        clock = now if sender_t is None else sender_t
        prev, prev_t = self.latest, self._sender_t if sender_t is not None else None
        if prev is not None and prev_t is None:
            prev_t = prev.arrived
        period = clock - prev_t if prev is not None and prev_t is not None else 0.0
        fresh = prev is not None and 0.0 < period <= self.settings.timeout and not self.timed_out
        self._sender_t = sender_t
        zero = np.zeros(6)
        if self.settings.input == "twist":
            tw = _twist(body)
            Rw = frames.work_rotation
            # tool origin velocity and angular velocity, work axes → base axes (the follower
            # moves the platform origin: v_p = v_tool − ω × r, r from its commanded pose)
            v = np.concatenate([Rw @ tw[:3], Rw @ tw[3:]])
            return StreamTarget(seq, None, None, v, zero, period if fresh else 0.0, now,
                                {"twist": tw.tolist()}, zero)  # fmt: skip
        pose = Pose.from_dict(body, "pose")
        p, R = platforms_from_tools(frames, pose.position, pose.rotation)
        p0, R0 = p[0], R[0]
        vel, acc, chord, jerk, bend = zero, zero, zero, zero, None
        if fresh and prev is not None and prev.position is not None and prev.rotation is not None:
            # Finite differences of the stream: the chord is the target's velocity half a
            # period ago, the chords' difference its acceleration a period ago, theirs its
            # jerk one and a half periods ago; each carried to now by the next.
            chord = np.concatenate([(p0 - prev.position) / period,
                                    log_so3(R0 @ prev.rotation.T) / period])  # fmt: skip
            if prev.period > 0.0:
                bend = (chord - prev.chord) / (0.5 * (period + prev.period))
                if prev.bend is not None:
                    jerk = (bend - prev.bend) / period
                acc = bend + jerk * period
            vel = chord + (acc - jerk * (0.5 * period)) * (0.5 * period)
        return StreamTarget(seq, p0, R0, vel, acc, period if fresh else 0.0, now,
                            pose.to_dict(), chord, jerk, bend)  # fmt: skip

    def rejected_report(self) -> dict[str, Any] | None:
        """The drops since the last report ({count, reasons}), or None; resets them."""
        if not self.pending:
            return None
        out = {"count": sum(self.pending.values()), "reasons": dict(sorted(self.pending.items()))}
        self.pending.clear()
        return out

    def counters(self) -> dict[str, int]:
        return {"received": self.received, "dropped": self.dropped, "stale": self.stale}


def _numbers(v: Any) -> list[Any]:
    """Every number inside a decoded JSON value (to find NaN and infinities)."""
    if isinstance(v, dict):
        return [x for item in v.values() for x in _numbers(item)]
    if isinstance(v, list):
        return [x for item in v for x in _numbers(item)]
    return [v] if isinstance(v, float) else []


def _twist(v: Any) -> Array:
    if not (isinstance(v, list) and len(v) == 6):
        raise InvalidRequestError("twist: expected 6 numbers [vx, vy, vz, wx, wy, wz]",
                                  field="twist")  # fmt: skip
    out = [number_in_range(x, -1e3, 1e3, f"twist[{i}]", unit="", field="twist")
           for i, x in enumerate(v)]  # fmt: skip
    return np.array(out, dtype=float)
