"""How long this host has recently stood still, seen from the streaming thread.

On the wall clock a batch that supersedes the drives' buffer must reach them before its
first sample is due, or the drives jump onto the new profile where it is by then. A stop
takes that risk (it must act at once); a motion from rest need not: its plan does not
depend on when it starts, so it starts later than the longest freeze seen lately
(measured under ``slow-host --cpus 1.0``: a motion started 10 ms after its plan reached
the drives after a freeze, 119 ms into its profile, and faulted on 5.09 mm of following
error). The streaming thread wakes for every feedback frame (20 ms; at rest it waits
50 ms); a longer gap between two wake-ups is the service, the drives or the host standing
still.
"""

from __future__ import annotations

from collections import deque


class RecentFreezes:
    """The longest gap between the streaming thread's wake-ups over the last ``window``
    seconds, gaps no longer than the usual one not kept."""

    def __init__(self, window: float = 60.0) -> None:
        self.window = window
        self._gaps: deque[tuple[float, float]] = deque()  # (when it ended, how long)
        self._last: float | None = None

    def woke(self, now: float, usual: float) -> None:
        """A wake-up at ``now``; ``usual`` is the longest gap to it that is no freeze (a
        frame, or the rest tick after the thread chose to wait, with some slack)."""
        if self._last is not None and now - self._last > usual:
            self._gaps.append((now, now - self._last))
        self._last = now
        while self._gaps and self._gaps[0][0] < now - self.window:
            self._gaps.popleft()

    def longest(self) -> float:
        return max((g for _, g in self._gaps), default=0.0)
