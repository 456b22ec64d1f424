"""The service's events: numbered, kept, and published reliably from a thread of their own.

An event that a subscriber misses is a fault it never hears of. So events go out with
congestion control BLOCK (a congested subscriber slows this thread, never the stream
that emits them), and the last :data:`RECENT` of them are kept for ``{ns}/events/recent``:
a late joiner, or a runner that must not depend on delivery order, asks for them.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections import deque
from typing import Any

import zenoh

from service.protocol import encode

log = logging.getLogger("prrs.service")

#: How many events ``{ns}/events/recent`` returns at most.
RECENT = 256


class EventLog:
    """Numbered events: kept in a ring and published in order by one thread."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self._pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        self._lock = threading.Lock()
        self._recent: deque[dict[str, Any]] = deque(maxlen=RECENT)
        self._seq = 0
        self._outbox: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._publish, name="prrs-events", daemon=True)
        self._thread.start()

    def emit(self, msg: dict[str, Any]) -> dict[str, Any]:
        """Number ``msg`` (adds ``"seq"``), keep it and queue it; returns it. Never blocks."""
        with self._lock:
            msg = {**msg, "seq": self._seq}
            self._seq += 1
            self._recent.append(msg)
        self._outbox.put(encode(msg))
        return msg

    def recent(self, since: int | None = None) -> list[dict[str, Any]]:
        """The kept events, oldest first; with ``since``, only those numbered after it."""
        with self._lock:
            return [e for e in self._recent if since is None or e["seq"] > since]

    def _publish(self) -> None:
        while (payload := self._outbox.get()) is not None:
            try:
                self._pub.put(payload)
            except Exception:  # the session is closing
                log.exception("event not published")

    def close(self, timeout: float = 2.0) -> None:
        """Publish what is queued, then stop."""
        self._outbox.put(None)
        self._thread.join(timeout=timeout)
        self._pub.undeclare()
