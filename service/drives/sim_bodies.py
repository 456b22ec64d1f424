"""The bodies of the queries of drives that own simulated time, as every such drive node
reads them (``prrs sim --clock sim``, ``prrs canopen --clock sim``; docs/protocol.md).

``{ns}/sim/run``: ``{"until": T}`` runs until T, ``{"until": null}`` freely, ``{}``
changes nothing; ``"wait": true`` asks for the reply once time has reached the budget.
``{ns}/sim/reset``: ``{}`` (or nothing), a new world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from control.errors import InvalidRequestError, number_in_range
from service.protocol import decode_body

#: The latest time budget a runner may give [s] (``null`` runs freely).
MAX_SIM_TIME = 1e6


@dataclass(frozen=True)
class Budget:
    """What a ``{ns}/sim/run`` body asks: a new budget or none, and whether to wait."""

    until: float | None  # the new budget [s] (math.inf: none), or None to keep it
    wait: bool


def parse_budget(raw: bytes) -> Budget:
    """A ``{ns}/sim/run`` body; :class:`~control.errors.InvalidRequestError` naming the
    field when it is not one."""
    body = decode_body(raw)
    if not isinstance(body, dict) or set(body) - {"until", "wait"}:
        raise InvalidRequestError(
            'expected {"until": T | null, "wait": bool} (all optional)', field="body"
        )
    wait = body.get("wait", False)
    if not isinstance(wait, bool):
        raise InvalidRequestError("wait: expected true or false", field="wait")
    if "until" not in body:
        return Budget(None, wait)
    until = body["until"]
    if until is None:
        return Budget(math.inf, wait)
    return Budget(number_in_range(until, 0.0, MAX_SIM_TIME, "until", unit="s"), wait)


def parse_reset(raw: bytes) -> None:
    """A ``{ns}/sim/reset`` body: ``{}`` or nothing, else an
    :class:`~control.errors.InvalidRequestError`."""
    if decode_body(raw) != {}:
        raise InvalidRequestError("expected {} (sim/reset takes no settings)", field="body")
