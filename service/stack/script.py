"""Scripts for ``prrs run``: what to send, and when in simulated time.

SCRIPT = ``{"steps": [STEP, ...]}``; a STEP is ``{"request": MOTION_BODY}`` or
``{"stop": {}}``, with at most one timing:

- none: sent when the previous step's motion has ended;
- ``"after": S``: S seconds of simulated time after the previous step's motion started;
- ``"at": T``: at simulated time T from the start of the run (never decreasing).

A script is checked whole before anything starts: a mistake is an
:class:`~control.errors.InvalidRequestError` naming the step and the field. The motion
bodies themselves are the service's to judge (a refused one is reported in its row).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from control.errors import InvalidRequestError, is_finite_number, number_in_range

#: Steps in one script at most (a 10-minute script of 1 s moves has 600).
MAX_STEPS = 100_000
#: A step's ``at`` and ``after`` [s] (a simulated run of over eleven days is no test).
MAX_TIME = 1e6


@dataclass(frozen=True)
class Step:
    index: int  # 0-based position in the script
    action: str  # "request" or "stop"
    body: dict[str, Any]  # the motion body, or {} for a stop
    after: float | None = None
    at: float | None = None


def _time(value: Any, where: str, name: str) -> float:
    if not is_finite_number(value):
        raise InvalidRequestError(f"{where}: {name} must be a number of seconds", field=name)
    if value < 0:
        raise InvalidRequestError(f"{where}: {name} is negative ({value:g} s)", field=name)
    return number_in_range(value, 0.0, MAX_TIME, f"{where}: {name}", unit="s", field=name)


def parse_script(data: Any) -> list[Step]:
    """Validate a decoded script (see the module docstring)."""
    if not isinstance(data, dict) or set(data) != {"steps"}:
        found = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise InvalidRequestError(
            f'script: expected {{"steps": [STEP, ...]}}, got {found}', field="steps"
        )
    raw = data["steps"]
    if not isinstance(raw, list) or not 1 <= len(raw) <= MAX_STEPS:
        raise InvalidRequestError(
            f"steps: expected a list of 1 to {MAX_STEPS} steps", field="steps"
        )
    steps: list[Step] = []
    last_at = -math.inf
    for i, s in enumerate(raw):
        where = f"step {i + 1}"
        if not isinstance(s, dict):
            raise InvalidRequestError(f"{where}: expected an object", field="steps")
        unknown = sorted(set(s) - {"request", "stop", "after", "at"})
        if unknown:
            raise InvalidRequestError(
                f"{where}: unknown field(s) {unknown}; a step has request or stop, and after or at",
                field=unknown[0],
            )
        actions = [k for k in ("request", "stop") if k in s]
        if len(actions) != 1:
            raise InvalidRequestError(
                f"{where}: expected exactly one of request and stop", field="request"
            )
        action = actions[0]
        body = s[action]
        if not isinstance(body, dict) or (action == "stop" and body):
            raise InvalidRequestError(
                f"{where}: {action} must be " + ("a motion body (object)" if action == "request"
                                                  else "{}"),
                field=action,
            )  # fmt: skip
        if "after" in s and "at" in s:
            raise InvalidRequestError(f"{where}: give after or at, not both", field="at")
        after = _time(s["after"], where, "after") if "after" in s else None
        at = _time(s["at"], where, "at") if "at" in s else None
        if at is not None:
            if at < last_at:
                raise InvalidRequestError(
                    f"{where}: at {at:g} s is before an earlier step's at {last_at:g} s", field="at"
                )
            last_at = at
        steps.append(Step(i, action, body, after, at))
    return steps


def load_script(path: str | Path) -> list[Step]:
    """Read and validate a script file."""
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise InvalidRequestError(f"script {path}: {exc.strerror}", field="script") from None
    except (ValueError, RecursionError) as exc:  # bad JSON, bad UTF-8, absurd nesting
        raise InvalidRequestError(
            f"script {path}: not valid JSON ({exc})", field="script"
        ) from None
    return parse_script(data)
