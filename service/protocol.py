"""Protocol v1 of the prrs motion service: key expressions, codes and message shapes.

Everything is JSON in SI units; ``{ns}`` = ``prrs/<robot id>`` (default robot id ``hit6``).

Queryables (exactly one reply per query):
  ``{ns}/motion``  plan, validate and schedule a motion (replaces a running one)
  ``{ns}/check``   the same body; plan and validate only (PI's ``VMO?``)
  ``{ns}/stop``    jerk-limited stop from whatever state
  ``{ns}/reset``   clear a fault after a stop
  ``{ns}/status``  the state message plus ``fault``
  ``{ns}/events/recent``  the last 256 events, oldest first: ``{"events": [EVENT, ...]}``
  ``{ns}/config``  the settings (``{}``) or set them (``{"soft_limits": null | BOX}``)
  ``{ns}/config/read``  the settings only (a key of its own: observers may read it)
  ``{ns}/travel``  how far along a 6-D direction: ``{"direction": [6], "from": POSE?}``
  ``{ns}/servo/start``  arm a servo session: ``{"input", "timeout", "tool", "work", "speed"}``
  ``{ns}/servo/stop``  a jerk-limited stop that ends the servo session
Publications: ``{ns}/cmd`` (slider setpoints), ``{ns}/state`` (50 Hz; 10 Hz at rest),
``{ns}/events``.
Subscriptions: ``{ns}/feedback`` from the drives; ``{ns}/servo``, the operator's stream of
targets ``{"session", "seq", "pose" | "twist", "t"?}``.

On the simulated clock (``--clock sim``) the drives own time, and three more keys exist:
  ``{ns}/sim/run``  queryable of the drives: the time budget ``{"until": T | null}``
      ("run until T"; null runs freely) and their report (time, feedback hash)
  ``{ns}/sim/reset``  queryable of the drives: ``{}`` starts a new world (refused by drives
      on the wall clock)
  ``{ns}/alive``    liveness of the service and the drives while time stands still,
      ``{"who": "service" | "drives", "t": T}`` every 0.5 s of wall time
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import orjson

from control.errors import PrrsError
from planner.request import decode_json

if TYPE_CHECKING:
    import zenoh

DEFAULT_ROBOT_ID = "hit6"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"

#: Reply error codes and when each occurs (the README documents the same table).
ERROR_CODES = {
    "invalid_request": "malformed JSON, wrong types, NaN/inf, unknown kind or fields, too "
    "many waypoints, a body over the size limit",
    "unreachable": "a target or waypoint outside the workspace, or a path or straight line "
    "that leaves it (says which chain and why)",
    "limit_violation": "no time scaling keeps a limit (e.g. holding the platform needs more "
    "force than a slider has), a timed trajectory breaks one (never rescaled), or a sample "
    "leaves the soft limits",
    "singular": "the motion passes where the Jacobian is too badly conditioned",
    "planning_failed": "a solver (ruckig, toppra, OSQP) failed, or planning missed its deadline",
    "fault_active": "a fault is latched: stop has run, reset is needed before motion",
    "internal": "a bug: the service caught an unexpected exception (the reply carries its "
    "type); the service keeps running",
}
EVENTS = (
    "motion_started",
    "motion_finished",
    "motion_replaced",
    "stopped",
    "fault",
    "fault_cleared",
    "motion_failed",
    "servo_started",
    "servo_ended",
    "servo_timeout",
    "servo_limited",
    "servo_rejected",
)
CLOCKS = ("wall", "sim")
MODES = ("idle", "moving", "stopping", "fault")


def keys(robot_id: str = DEFAULT_ROBOT_ID) -> dict[str, str]:
    """The key expressions of one robot."""
    ns = f"prrs/{robot_id}"
    names = ("motion", "check", "stop", "reset", "status", "cmd", "state", "events", "feedback")
    out = {name: f"{ns}/{name}" for name in names}
    out |= {"recent": f"{ns}/events/recent", "sim_run": f"{ns}/sim/run", "alive": f"{ns}/alive"}
    out |= {"sim_reset": f"{ns}/sim/reset"}
    out |= {"config": f"{ns}/config", "config_read": f"{ns}/config/read", "travel": f"{ns}/travel"}
    out |= {"servo_start": f"{ns}/servo/start", "servo": f"{ns}/servo",
            "servo_stop": f"{ns}/servo/stop"}  # fmt: skip
    return out


class FaultActiveError(PrrsError):
    """A fault is latched; only stop, status and reset are served until reset."""

    code = "fault_active"


def error_reply(exc: PrrsError) -> dict[str, Any]:
    return {"ok": False, "error": exc.to_dict()}


def internal_error_reply(exc: BaseException) -> dict[str, Any]:
    return {
        "ok": False,
        "error": {
            "code": "internal",
            "message": f"internal error: {type(exc).__name__}: {exc}",
            "details": {"type": type(exc).__name__},
        },
    }


def encode_reply(reply: dict[str, Any]) -> bytes:
    """A query's reply as JSON bytes, whatever it holds: a reply that cannot be encoded
    (an infinite number in an error's details, an object that is not JSON) is answered
    ``internal`` with the reason, never with silence."""
    try:
        return encode(reply)
    except (TypeError, ValueError, OverflowError, RecursionError) as exc:
        return encode(
            {
                "ok": False,
                "error": {
                    "code": "internal",
                    "message": f"internal error: the reply could not be encoded "
                    f"({type(exc).__name__}: {exc})",
                    "details": {"type": type(exc).__name__},
                },
            }
        )


def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.floating | np.integer):
        return v.item()
    raise TypeError(f"not JSON: {type(v).__name__}")


def encode(msg: Any) -> bytes:
    """Compact JSON bytes (numpy arrays and scalars become lists and numbers)."""
    return json.dumps(msg, separators=(",", ":"), default=_plain, allow_nan=False).encode()


def encode_stream(msg: Any) -> bytes:
    """Compact JSON bytes of a high-rate message (setpoints, feedback, state) by orjson:
    ~20× faster than :func:`encode` (measured: 9 µs against 193 µs for a feedback frame),
    which is most of what streaming costs at 1 kHz. orjson writes NaN as null, so this is
    only for messages whose numbers are known finite (the guard checked the setpoints;
    the drives send non-finite feedback by :func:`encode_nan`)."""
    return orjson.dumps(msg, default=_plain, option=orjson.OPT_SERIALIZE_NUMPY)


def encode_measured(msg: Any, *arrays: np.ndarray) -> bytes:
    """A message of measurements (feedback) by :func:`encode_stream` when ``arrays`` are
    finite, else by :func:`encode_nan`, so that broken numbers arrive as NaN, not null."""
    if all(np.isfinite(a).all() for a in arrays):
        return encode_stream(msg)
    return encode_nan(msg)


def encode_nan(msg: Any) -> bytes:
    """JSON with NaN and Infinity written as such (non-standard, as Python's json reads
    them): a message that must show its non-finite numbers, such as broken feedback."""
    return json.dumps(msg, separators=(",", ":"), default=_plain).encode()


def feedback_frame(msg: dict[str, Any]) -> dict[str, Any]:
    """The samples of a ``{ns}/feedback`` message as columns ``{"t", "q", "qd"}``, oldest
    first: the drives' ``frame`` when they batch (the wall clock), else the one sample
    ``t``, ``q``, ``qd``. KeyError when neither is there."""
    frame: dict[str, Any] | None = msg.get("frame")
    return frame or {k: [msg[k]] for k in ("t", "q", "qd")}


def answer(
    query: zenoh.Query,
    key: str,
    handle: Callable[[bytes], dict[str, Any] | None],
    log: logging.Logger,
) -> None:
    """Answer ``query`` on ``key`` exactly once: with what ``handle(body)`` returns, with
    the error reply of the :class:`~control.errors.PrrsError` it raises, or ``internal``
    for any other exception (a bug: logged, and whoever serves goes on). ``handle``
    returning None has handed the query on, to be answered later by whoever took it.
    Leaving the ``with`` block finalizes the query, so the asker's get returns at once:
    left to the garbage collector (an error's traceback holds the frame), it took 10 s."""
    raw = query.payload.to_bytes() if query.payload is not None else b""
    try:
        reply = handle(raw)
    except PrrsError as exc:
        reply = error_reply(exc)
    except Exception as exc:
        log.exception("query on %s failed", key)
        reply = internal_error_reply(exc)
    if reply is None:
        return
    with query:
        query.reply(key, encode_reply(reply))


def decode_body(payload: bytes) -> Any:
    """A query's body, strictly (:func:`planner.request.decode_json`: UTF-8, a size limit,
    no NaN, no absurd nesting; anything else an
    :class:`~control.errors.InvalidRequestError`); nothing but white space is ``{}``."""
    return decode_json(payload) if payload.strip() else {}


def alive_who(payload: bytes) -> str | None:
    """Who says it is alive in a ``{ns}/alive`` message ("service" or "drives"), or None
    when the message is not one."""
    try:
        who = json.loads(payload).get("who")
    except (ValueError, AttributeError, RecursionError):
        return None
    return who if isinstance(who, str) else None


def decode(payload: bytes) -> Any:
    """JSON from the network: by orjson (~9× faster), or by Python's json for what orjson
    refuses (NaN and Infinity tokens, integers beyond 64 bits)."""
    try:
        return orjson.loads(payload)
    except orjson.JSONDecodeError:
        return json.loads(payload)


def pose_dict(position: np.ndarray, rpy: np.ndarray) -> dict[str, list[float]]:
    return {"position": [float(x) for x in position], "rpy": [float(x) for x in rpy]}
