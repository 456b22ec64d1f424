"""Scripts for ``prrs run``: what to send, and when in simulated time.

SCRIPT = ``{"steps": [STEP, ...]}``; a STEP is ``{"request": MOTION_BODY}``,
``{"stop": {}}`` or a servo stream (below), with at most one timing:

- none: sent when the previous step's motion has ended;
- ``"after": S``: S seconds of simulated time after the previous step's motion started;
- ``"at": T``: at simulated time T from the start of the run (never decreasing).

A servo step is ``{"servo": {"file": CSV} | {"times": [...], "poses": [...]}, "rate": HZ,
"jitter": S, "drop": P, "seed": N}``: the targets (a CSV file with a header
``t,x,y,z[,roll,pitch,yaw]`` in SI, its path relative to the script, or the lists; a pose
is [x, y, z] or [x, y, z, roll, pitch, yaw]) streamed at simulated instants, resampled at
``rate`` when given, each message delayed by a jitter uniform in [0, S] and lost with
probability P, drawn from the seed N (:mod:`service.stack.servo_stream`); then
``servo/stop``. The servo object may also carry the session's ``input`` ("pose"),
``timeout``, ``speed``, ``tool`` and ``work`` (``servo/start``).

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
    action: str  # "request", "stop" or "servo"
    body: dict[str, Any]  # the motion body, {} for a stop, the stream for servo
    after: float | None = None
    at: float | None = None


def _time(value: Any, where: str, name: str) -> float:
    if not is_finite_number(value):
        raise InvalidRequestError(f"{where}: {name} must be a number of seconds", field=name)
    if value < 0:
        raise InvalidRequestError(f"{where}: {name} is negative ({value:g} s)", field=name)
    return number_in_range(value, 0.0, MAX_TIME, f"{where}: {name}", unit="s", field=name)


def parse_script(data: Any, base: Path | None = None) -> list[Step]:
    """Validate a decoded script (see the module docstring); ``base``: the folder a servo
    step's file is relative to (the script's; default the working directory)."""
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
        allowed = {"request", "stop", "servo", "after", "at"}
        if "servo" in s:
            allowed |= set(SERVO_OPTIONS)
        unknown = sorted(set(s) - allowed)
        if unknown:
            raise InvalidRequestError(
                f"{where}: unknown field(s) {unknown}; a step has request, stop or servo, "
                "and after or at",
                field=unknown[0],
            )
        actions = [k for k in ("request", "stop", "servo") if k in s]
        if len(actions) != 1:
            raise InvalidRequestError(
                f"{where}: expected exactly one of request, stop and servo", field="request"
            )
        action = actions[0]
        body = s[action]
        if action == "servo":
            body = servo_step(s, where, Path(".") if base is None else base)
        elif not isinstance(body, dict) or (action == "stop" and body):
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
    return parse_script(data, Path(path).parent)


#: A servo step's options besides its targets (module docstring).
SERVO_OPTIONS = ("rate", "jitter", "drop", "seed")
#: The servo object's session settings (``servo/start``).
SERVO_START = ("input", "timeout", "speed", "tool", "work")


def servo_step(s: dict[str, Any], where: str, base: Path) -> dict[str, Any]:
    """A servo step's stream: ``{"times", "poses", "start", "rate", "jitter", "drop",
    "seed"}``, its targets read and checked (the CSV file relative to ``base``)."""
    from service.stack.servo_stream import check_targets, read_csv

    v = s["servo"]
    if not isinstance(v, dict):
        raise InvalidRequestError(f"{where}: servo must be an object", field="servo")
    unknown = sorted(set(v) - {"file", "times", "poses", *SERVO_START})
    if unknown:
        raise InvalidRequestError(f"{where}: servo: unknown field(s) {unknown}",
                                  field=unknown[0])  # fmt: skip
    if ("file" in v) == ("times" in v or "poses" in v):
        raise InvalidRequestError(f"{where}: servo: give file, or times and poses",
                                  field="servo")  # fmt: skip
    if "file" in v:
        if not isinstance(v["file"], str):
            raise InvalidRequestError(f"{where}: servo.file: a path", field="file")
        times, poses = check_targets(*read_csv(base / v["file"]), f"{where}: servo")
    else:
        times, poses = check_targets(v.get("times"), v.get("poses"), f"{where}: servo")
    rate = s.get("rate")
    if rate is not None:
        rate = number_in_range(rate, 1.0, 10_000.0, f"{where}: rate", unit="Hz", field="rate")
    jitter = number_in_range(s.get("jitter", 0.0), 0.0, 10.0, f"{where}: jitter", unit="s",
                             field="jitter")  # fmt: skip
    drop = number_in_range(s.get("drop", 0.0), 0.0, 1.0, f"{where}: drop", unit="",
                           field="drop")  # fmt: skip
    seed = s.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InvalidRequestError(f"{where}: seed: an integer ≥ 0", field="seed")
    start = {k: v[k] for k in SERVO_START if k in v}
    return {"times": times, "poses": poses, "start": start, "rate": rate, "jitter": jitter,
            "drop": drop, "seed": seed}  # fmt: skip
