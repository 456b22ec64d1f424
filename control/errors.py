"""Typed errors of the robot model.

Every error carries a machine-readable ``code`` (the service's reply codes, so the service
maps them one-to-one), a human sentence and a ``details`` mapping of plain JSON values.
"""

from __future__ import annotations

import json
import math
from collections.abc import Collection
from typing import TYPE_CHECKING, Any, ClassVar

if TYPE_CHECKING:
    from pydantic import ValidationError


class PrrsError(Exception):
    """Base of every error this project raises on purpose."""

    code: ClassVar[str] = "internal"

    def __init__(self, message: str, **details: Any) -> None:
        super().__init__(message)
        self.message = message
        self.details: dict[str, Any] = details

    def to_dict(self) -> dict[str, Any]:
        """The error as the protocol's ``{"code", "message", "details"}`` object."""
        return {"code": self.code, "message": self.message, "details": self.details}


class InvalidRequestError(PrrsError, ValueError):
    """Input that is malformed, of the wrong type or shape, or not finite."""

    code = "invalid_request"


class RobotDescriptionError(InvalidRequestError):
    """A robot description file that cannot describe a robot: names field, value, expectation."""


class UnreachableError(PrrsError):
    """A pose (or slider vector) the robot cannot take: says which chain and why."""

    code = "unreachable"


class SingularError(PrrsError):
    """A pose where the Jacobian is too badly conditioned to control the platform."""

    code = "singular"


class ForwardKinematicsError(UnreachableError):
    """Newton iteration of the forward kinematics did not converge."""


class LimitViolationError(PrrsError):
    """A motion that cannot be made to keep the robot's limits (or a limit request that
    cannot be met), naming the limit, the value and the bound."""

    code = "limit_violation"


class PlanningFailedError(PrrsError):
    """A solver (ruckig, toppra, OSQP) failed; carries its status."""

    code = "planning_failed"


def describe(v: Any, limit: int = 60) -> str:
    """A JSON value for a message: its JSON type and its text, cut to ``limit`` characters
    (a value may be a 64 kB list)."""
    try:
        text = json.dumps(v)
    except (TypeError, ValueError, RecursionError):  # not JSON (a caller's own object)
        text = f"<{type(v).__name__}>"
    if len(text) > limit:
        text = text[: limit - 1] + "…"
    return f"{json_type(v)} {text}"


def json_type(v: Any) -> str:
    """The JSON type of a decoded value: null, boolean, number, string, array or object."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, int | float):
        return "number"
    if isinstance(v, str):
        return "string"
    if isinstance(v, list | tuple):
        return "array"
    if isinstance(v, dict):
        return "object"
    return f"non-JSON {type(v).__name__}"  # a caller's own value (not from a body)


def number_in_range(
    v: Any, low: float, high: float, where: str, *, unit: str, field: str | None = None
) -> float:
    """A decoded JSON value as a float in [low, high], else an :class:`InvalidRequestError`
    whose ``details`` name the ``field`` (default ``where``) and the ``range`` [low, high].

    Every physical quantity that enters from outside is bounded here, where it enters: a
    number far beyond the robot (1e308 m) would otherwise overflow the arithmetic after it
    into infinities and NaN, which no reply may carry and no solver takes."""
    if not is_finite_number(v):
        raise InvalidRequestError(
            f"{where}: expected a finite number [{unit}], got {describe(v)}",
            field=field or where,
            range=[low, high],
        )
    x = float(v)
    if not low <= x <= high:
        raise InvalidRequestError(
            f"{where}: {x:g} {unit} is outside [{low:g}, {high:g}] {unit}",
            field=field or where,
            range=[low, high],
        )
    return x


def json_object(
    v: Any, where: str | None, allowed: Collection[str], expected: str = "a JSON object"
) -> dict[str, Any]:
    """``v`` as a JSON object with no keys but ``allowed``, else an
    :class:`InvalidRequestError`: ``field`` ``where`` when it is no object, ``where.KEY``
    for the first unknown key in sorted order. ``where`` None is the body itself (fields
    ``body`` and ``KEY``)."""
    if not isinstance(v, dict):
        raise InvalidRequestError(
            f"{where or 'body'}: expected {expected}, got {describe(v)}", field=where or "body"
        )
    unknown = sorted(str(k) for k in v if k not in allowed)
    if unknown:
        raise InvalidRequestError(
            ("" if where is None else f"{where}: ")
            + f"unknown field(s) {unknown}; allowed: {sorted(allowed)}",
            field=unknown[0] if where is None else f"{where}.{unknown[0]}",
        )
    return v


def is_finite_number(v: Any) -> bool:
    """Whether a decoded JSON value is a finite number: not a boolean, not NaN or infinite,
    not an integer beyond double range (``math.isfinite(10**400)`` raises OverflowError)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def describe_validation(exc: ValidationError, source: str, whole: str = "") -> str:
    """A description file's validation errors in one sentence for a person: each as
    ``where: got what; expected: what`` (``where`` as ``drives[2].node_id``; ``whole`` for
    an error of the file as a whole), after the file's name ``source``."""
    lines = []
    for err in exc.errors():
        loc = ""
        for part in err["loc"]:
            loc += f"[{part}]" if isinstance(part, int) else (f".{part}" if loc else str(part))
        got = "missing" if err["type"] == "missing" else f"got {err.get('input')!r}"
        lines.append(f"{loc or whole}: {got}; expected: {err['msg'].lower()}")
    return f"{source}: " + "; ".join(lines)
