"""Motion requests: the JSON body the service and ``prrs plan`` take, validated whole.

Protocol v1 (SI units):

- ``{"kind": "ptp", "target": POSE, "speed": 0..1, "tag": str, "start": POSE}``
- ``{"kind": "path", "waypoints": [POSE, ...], "speed": ..., "tag": ..., "start": POSE}``
- ``{"kind": "trajectory", "times": [0, t1, ...], "poses": [POSE, ...], "tag": ..., "start":
  POSE}``: the poses at the times (:mod:`planner.timed`; no ``speed``: the timing is the user's)

Every kind also takes ``"tool": POSE`` (the tool frame in platform coordinates, its origin
the pivot point) and ``"work": POSE`` (the work frame in base coordinates); ``target``,
``waypoints`` and ``poses`` are then the tool frame's pose in the work frame
(:mod:`planner.frames`). A ptp move may be ``"relative": true``: its ``target`` is then a
displacement of the tool frame in work axes from the commanded pose at the move's start.

POSE = ``{"position": [x, y, z], "rpy": [r, p, y]}``. ``speed`` (default 1, at least
:data:`MIN_SPEED`) scales the platform limits as a time scale; ``tag`` (a string) is echoed
back; ``start`` (offline planning only, default home) is the rest pose the plan starts
from. Anything else, a wrong type, NaN or infinity, too many waypoints or too large a body
is an ``invalid_request`` naming the field (``details["field"]``). A body may have at most
:data:`MAX_BODY_BYTES`, a trajectory's :data:`MAX_TRAJECTORY_BODY_BYTES` (room for
:data:`planner.timed.MAX_POSES` poses written out in full precision, ~160 bytes each).

The validation is total: whatever JSON value stands in any place of the body, at any depth
(a list or an object where a string or a number belongs, ``null``, a boolean, a number of
4,300 digits), the only exception :func:`parse_request` raises is
:class:`~control.errors.InvalidRequestError`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from control.errors import InvalidRequestError, describe, number_in_range
from control.pose import ANGLE_RANGE, POSITION_RANGE, Pose
from planner.soft_limits import SoftLimits

MAX_WAYPOINTS = 64
MAX_BODY_BYTES = 64 * 1024
#: A timed trajectory's body: 100,000 poses of ~160 bytes (17 significant digits) and their
#: times fit twice over. Only a body whose kind is "trajectory" may exceed MAX_BODY_BYTES.
MAX_TRAJECTORY_BODY_BYTES = 32 * 1024 * 1024
#: At most this many times and poses in a timed trajectory.
MAX_POSES = 100_000
#: A timed trajectory lasts at most this long [s]: every sample is kept in memory with its
#: IK, rates and forces. Every time lies in [0, MAX_DURATION].
MAX_DURATION = 300.0
MAX_TAG_LENGTH = 200
#: The slowest speed: 1/100 of the limits' time scale (a 1 cm move then takes ~25 s; at
#: 1e-3 it took 252 s and 250,000 samples to plan, below 1e-6 ruckig fails).
MIN_SPEED = 0.01
_KINDS = {"ptp": {"target", "relative"}, "path": {"waypoints"}, "trajectory": {"times", "poses"}}
_COMMON = {"kind", "speed", "tag", "start", "tool", "work"}


@dataclass(frozen=True)
class MotionRequest:
    """A validated motion request."""

    kind: str  # "ptp", "path" or "trajectory"
    target: Pose | None
    waypoints: tuple[Pose, ...]
    speed: float
    tag: str | None
    start: Pose | None
    tool: Pose | None = None  # g_pt, tool frame in platform coordinates [m, rad]
    work: Pose | None = None  # g_bw, work frame in base coordinates [m, rad]
    relative: bool = False  # ptp: target is a displacement (Δp, Δrpy) in work axes
    times: tuple[float, ...] = ()  # trajectory: [s], t0 = 0
    poses: tuple[Pose, ...] = ()  # trajectory: tool in the work frame at each time
    #: Set by the service from its config, never by a body: the box every sample keeps.
    soft_limits: SoftLimits | None = None

    def to_dict(self, *, poses: bool = True) -> dict[str, Any]:
        """The request as a body (plus ``soft_limits`` when set). ``poses=False`` leaves
        out a trajectory's times and poses (for events: up to megabytes) and says how many
        there were (``"n_poses"``)."""
        out: dict[str, Any] = {"kind": self.kind}
        if self.kind != "trajectory":
            out["speed"] = self.speed
        if self.target is not None:
            out["target"] = self.target.to_dict()
        if self.relative:
            out["relative"] = True
        if self.waypoints:
            out["waypoints"] = [w.to_dict() for w in self.waypoints]
        if self.kind == "trajectory":
            if poses:
                out["times"] = list(self.times)
                out["poses"] = [p.to_dict() for p in self.poses]
            else:
                out["n_poses"] = len(self.poses)
        if self.tool is not None:
            out["tool"] = self.tool.to_dict()
        if self.work is not None:
            out["work"] = self.work.to_dict()
        if self.tag is not None:
            out["tag"] = self.tag
        if self.start is not None:
            out["start"] = self.start.to_dict()
        if self.soft_limits is not None:
            out["soft_limits"] = self.soft_limits.to_dict()
        return out


def _reject_constant(name: str) -> float:
    raise InvalidRequestError(f"body: {name} is not a number in JSON", field="body")


def decode_json(body: bytes | str, *, max_bytes: int = MAX_BODY_BYTES) -> Any:
    """Strict JSON: UTF-8, at most ``max_bytes``, no NaN/Infinity, no absurd nesting."""
    if isinstance(body, str):
        raw = body.encode("utf-8", "surrogatepass")
    elif isinstance(body, bytes | bytearray | memoryview):
        raw = bytes(body)
    else:
        raise InvalidRequestError(
            f"body: expected JSON text or bytes, got {type(body).__name__}", field="body"
        )
    if len(raw) > max_bytes:
        raise InvalidRequestError(
            f"body: {len(raw)} bytes, over the limit of {max_bytes}", field="body", size=len(raw)
        )
    try:
        return json.loads(raw.decode("utf-8"), parse_constant=_reject_constant)
    except InvalidRequestError:
        raise
    except ValueError as exc:  # not UTF-8, not JSON, or an integer of over 4,300 digits
        raise InvalidRequestError(f"body: not valid JSON ({exc})", field="body") from None
    except RecursionError:
        raise InvalidRequestError("body: JSON nested too deeply", field="body") from None


def parse_request(body: bytes | str | dict[str, Any], *, allow_start: bool = True) -> MotionRequest:
    """Validate a motion request body (bytes, text or an already decoded object).

    Raises :class:`~control.errors.InvalidRequestError` and nothing else; its
    ``details["field"]`` names the first field found wrong (``body`` for the whole).
    """
    size = 0
    if isinstance(body, dict):
        d: Any = body
    else:
        if isinstance(body, str):
            size = len(body.encode("utf-8", "surrogatepass"))
        elif isinstance(body, bytes | bytearray | memoryview):
            size = memoryview(body).nbytes
        try:
            d = decode_json(body, max_bytes=MAX_TRAJECTORY_BODY_BYTES)
        except InvalidRequestError:
            if size > MAX_BODY_BYTES:
                _oversized(size)
            raise
    if not isinstance(d, dict):
        if size > MAX_BODY_BYTES:
            _oversized(size)
        raise InvalidRequestError(f"body: expected a JSON object, got {describe(d)}", field="body")
    kind = d.get("kind")
    if not isinstance(kind, str) or kind not in _KINDS:
        if size > MAX_BODY_BYTES:
            _oversized(size)
        raise InvalidRequestError(
            f"kind: got {describe(kind)}; expected one of {sorted(_KINDS)}", field="kind"
        )
    if size > MAX_BODY_BYTES and kind != "trajectory":
        _oversized(size)
    allowed = (_COMMON - ({"speed"} if kind == "trajectory" else set())) | _KINDS[kind]
    unknown = sorted(str(k) for k in d if k not in allowed)
    if unknown:
        raise InvalidRequestError(
            f"unknown field(s) {unknown} for kind {kind!r}; allowed: {sorted(allowed)}",
            field=unknown[0],
        )
    speed = number_in_range(d.get("speed", 1.0), MIN_SPEED, 1.0, "speed", unit="of the limits")
    tag = d.get("tag")
    if "tag" in d and (not isinstance(tag, str) or len(tag) > MAX_TAG_LENGTH):
        raise InvalidRequestError(
            f"tag: got {describe(tag)}; expected a string of at most {MAX_TAG_LENGTH} characters",
            field="tag",
        )
    start = None
    if "start" in d:
        if not allow_start:
            raise InvalidRequestError(
                "start: only offline plans take a start pose; the robot starts where it is",
                field="start",
            )
        start = Pose.from_dict(d["start"], "start")
    tool = Pose.from_dict(d["tool"], "tool") if "tool" in d else None
    work = Pose.from_dict(d["work"], "work") if "work" in d else None
    relative = d.get("relative", False)
    if not isinstance(relative, bool):
        raise InvalidRequestError(
            f"relative: got {describe(relative)}; expected true or false", field="relative"
        )
    target: Pose | None = None
    waypoints: tuple[Pose, ...] = ()
    times: tuple[float, ...] = ()
    poses: tuple[Pose, ...] = ()
    if kind == "ptp":
        if "target" not in d:
            raise InvalidRequestError("target: missing", field="target")
        target = Pose.from_dict(d["target"], "target")
    elif kind == "trajectory":
        times, poses = _timed(d)
    else:
        w = _array(d, "waypoints", 1, MAX_WAYPOINTS, "poses")
        waypoints = tuple(Pose.from_dict(p, f"waypoints[{i}]") for i, p in enumerate(w))
    return MotionRequest(kind, target, waypoints, speed, tag, start, tool, work,
                         relative, times, poses)  # fmt: skip


def _oversized(size: int) -> None:
    raise InvalidRequestError(
        f"body: {size} bytes, over the limit of {MAX_BODY_BYTES} (only a trajectory may "
        f"have up to {MAX_TRAJECTORY_BODY_BYTES})",
        field="body",
        size=size,
    )


def _timed(d: dict[str, Any]) -> tuple[tuple[float, ...], tuple[Pose, ...]]:
    """A trajectory's ``times`` and ``poses``: as many of each, 2 to :data:`MAX_POSES`,
    times in [0, :data:`MAX_DURATION`] s and poses (the grid, t0 = 0 and the order are
    checked by :func:`planner.timed.grid_indices` when it is planned)."""
    t = _array(d, "times", 2, MAX_POSES, "times [s]")
    times = tuple(number_in_range(x, 0.0, MAX_DURATION, f"times[{i}]", unit="s")
                  for i, x in enumerate(t))  # fmt: skip
    p = _array(d, "poses", len(t), len(t), "poses (one per time)")
    poses = tuple(_plain_pose(x) or Pose.from_dict(x, f"poses[{i}]") for i, x in enumerate(p))
    return times, poses


def _array(d: dict[str, Any], name: str, lo: int, hi: int, items: str) -> list[Any]:
    """``d[name]`` when it is an array of ``lo`` to ``hi`` entries, else the invalid
    request naming ``name`` that says how many ``items`` it takes and what it got."""
    v = d.get(name)
    if not isinstance(v, list) or not lo <= len(v) <= hi:
        count = f"{lo}" if lo == hi else f"{lo} to {hi}"
        raise InvalidRequestError(
            f"{name}: expected an array of {count} {items}, got "
            + (f"{len(v)}" if isinstance(v, list) else describe(v)),
            field=name,
        )
    return v


def _plain_pose(x: Any) -> Pose | None:
    """The pose of ``x`` when it is plainly valid (only floats, within their ranges), else
    None: then :meth:`Pose.from_dict` decides, and names what is wrong. About 40× faster
    than from_dict: 100,000 poses in a fraction of a second on the service's thread."""
    if type(x) is not dict or not x.keys() <= _POSE_KEYS:
        return None
    p, r = x.get("position"), x.get("rpy", _ZEROS)
    if type(p) is not list or type(r) is not list or len(p) != 3 or len(r) != 3:
        return None
    (p_lo, p_hi), (a_lo, a_hi) = POSITION_RANGE, ANGLE_RANGE
    for v in p:  # a NaN fails the comparison too
        if type(v) is not float or not p_lo <= v <= p_hi:
            return None
    for v in r:
        if type(v) is not float or not a_lo <= v <= a_hi:
            return None
    return Pose((p[0], p[1], p[2]), (r[0], r[1], r[2]))


_POSE_KEYS = frozenset(("position", "rpy"))
_ZEROS = [0.0, 0.0, 0.0]
