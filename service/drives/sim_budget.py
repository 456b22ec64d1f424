"""The time budget of a drive node that owns simulated time (``prrs sim --clock sim``,
``prrs canopen --clock sim``): its ``{ns}/sim/run`` queryable, one way for both.

A node sets its budget from a runner's body (:func:`~service.drives.sim_bodies.parse_budget`)
and replies with its report at once, or, with ``"wait": true``, once time has reached the
budget. The node says what its report is and when time is short of the budget (the plant's
step, or the CANopen master's next SYNC).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from functools import partial
from typing import Any

import zenoh

from service.drives.sim_bodies import parse_budget
from service.protocol import answer, encode_reply

#: How long a waiting ``sim/run`` query waits for time to reach the budget [s of wall time].
WAIT_LIMIT = 60.0


class SimBudget:
    """The budget and its queryable, for a drive node that keeps these attributes under
    ``_cond``: ``_until`` (the budget [s], math.inf: none), ``_stop``, ``keys`` and ``log``."""

    _cond: threading.Condition
    _stop: threading.Event
    _until: float
    keys: dict[str, str]
    log: logging.Logger

    def _report(self) -> dict[str, Any]:
        """Where the drives are (under the lock): the reply of every ``sim/run``."""
        raise NotImplementedError

    def _short_of_budget(self) -> bool:
        """Whether time has not yet reached the budget (under the lock)."""
        raise NotImplementedError

    def _on_run(self, query: zenoh.Query) -> None:
        answer(query, self.keys["sim_run"], partial(self._set_budget, query), self.log)

    def _set_budget(self, query: zenoh.Query, raw: bytes) -> dict[str, Any] | None:
        """The time budget: ``{"until": T}`` runs until T, ``{"until": null}`` freely, ``{}``
        changes nothing; every reply reports where the drives are, with ``wait`` once time
        is there (None: a thread of its own replies then)."""
        budget = parse_budget(raw)
        with self._cond:
            if budget.until is not None:
                self._until = budget.until
                self._cond.notify_all()
            reply = self._report()
        if budget.wait and not math.isinf(self._until):
            # Not on zenoh's thread: it also delivers the setpoints time waits for.
            threading.Thread(target=self._reply_at_budget, args=(query,), daemon=True).start()
            return None
        return reply

    def _reply_at_budget(self, query: zenoh.Query) -> None:
        """Reply once time has reached the budget (or after WAIT_LIMIT of wall time)."""
        deadline = time.monotonic() + WAIT_LIMIT
        with self._cond:
            while self._short_of_budget() and not self._stop.is_set():
                if not self._cond.wait(min(1.0, deadline - time.monotonic())):
                    if time.monotonic() >= deadline:
                        break
            reply = self._report()
        with query:
            query.reply(self.keys["sim_run"], encode_reply(reply))
