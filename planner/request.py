"""Motion requests: the JSON body the service and ``prrs plan`` take, validated whole.

Protocol v1 (SI units):

- ``{"kind": "ptp", "target": POSE, "speed": 0..1, "tag": str, "start": POSE}``
- ``{"kind": "path", "waypoints": [POSE, ...], "speed": ..., "tag": ..., "start": POSE}``

POSE = ``{"position": [x, y, z], "rpy": [r, p, y]}``. ``speed`` (default 1, at least
:data:`MIN_SPEED`) scales the platform limits as a time scale; ``tag`` (a string) is echoed
back; ``start`` (offline planning only, default home) is the rest pose the plan starts
from. Anything else, a wrong type, NaN or infinity, too many waypoints or too large a body
is an ``invalid_request`` naming the field (``details["field"]``).

The validation is total: whatever JSON value stands in any place of the body, at any depth
(a list or an object where a string or a number belongs, ``null``, a boolean, a number of
4,300 digits), the only exception :func:`parse_request` raises is
:class:`~control.errors.InvalidRequestError`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from control.errors import InvalidRequestError, describe, is_finite_number
from control.pose import Pose

MAX_WAYPOINTS = 64
MAX_BODY_BYTES = 64 * 1024
MAX_TAG_LENGTH = 200
#: The slowest speed: 1/100 of the limits' time scale (a 1 cm move then takes ~25 s; at
#: 1e-3 it took 252 s and 250,000 samples to plan, below 1e-6 ruckig fails).
MIN_SPEED = 0.01
_KINDS = {"ptp": {"target"}, "path": {"waypoints"}}
_COMMON = {"kind", "speed", "tag", "start"}


@dataclass(frozen=True)
class MotionRequest:
    """A validated motion request."""

    kind: str  # "ptp" or "path"
    target: Pose | None
    waypoints: tuple[Pose, ...]
    speed: float
    tag: str | None
    start: Pose | None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": self.kind, "speed": self.speed}
        if self.target is not None:
            out["target"] = self.target.to_dict()
        if self.waypoints:
            out["waypoints"] = [w.to_dict() for w in self.waypoints]
        if self.tag is not None:
            out["tag"] = self.tag
        if self.start is not None:
            out["start"] = self.start.to_dict()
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
    d = body if isinstance(body, dict) else decode_json(body)
    if not isinstance(d, dict):
        raise InvalidRequestError(f"body: expected a JSON object, got {describe(d)}", field="body")
    kind = d.get("kind")
    if not isinstance(kind, str) or kind not in _KINDS:
        raise InvalidRequestError(
            f"kind: got {describe(kind)}; expected one of {sorted(_KINDS)}", field="kind"
        )
    allowed = _COMMON | _KINDS[kind]
    unknown = sorted(str(k) for k in d if k not in allowed)
    if unknown:
        raise InvalidRequestError(
            f"unknown field(s) {unknown} for kind {kind!r}; allowed: {sorted(allowed)}",
            field=unknown[0],
        )
    speed = d.get("speed", 1.0)
    if not is_finite_number(speed) or not MIN_SPEED <= float(speed) <= 1.0:
        raise InvalidRequestError(
            f"speed: got {describe(speed)}; expected a number in [{MIN_SPEED:g}, 1]",
            field="speed",
        )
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
    target: Pose | None = None
    waypoints: tuple[Pose, ...] = ()
    if kind == "ptp":
        if "target" not in d:
            raise InvalidRequestError("target: missing", field="target")
        target = Pose.from_dict(d["target"], "target")
    else:
        w = d.get("waypoints")
        if not isinstance(w, list) or not 1 <= len(w) <= MAX_WAYPOINTS:
            raise InvalidRequestError(
                f"waypoints: expected an array of 1 to {MAX_WAYPOINTS} poses, got "
                + (f"{len(w)}" if isinstance(w, list) else describe(w)),
                field="waypoints",
            )
        waypoints = tuple(Pose.from_dict(p, f"waypoints[{i}]") for i, p in enumerate(w))
    return MotionRequest(kind, target, waypoints, float(speed), tag, start)
