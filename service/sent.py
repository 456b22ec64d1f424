"""The setpoints the service has sent, newest last: what the drives were told to do at
each instant, for the following error of every feedback sample and for rewinds."""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

from service.timeline import Samples

Array = NDArray[np.float64]


class SentHistory:
    """The last ``keep`` setpoints sent, consecutive on the ``dt`` grid (a rewind drops the
    newest, and what follows is sent from right after what is kept)."""

    def __init__(self, dt: float, keep: int = 4000) -> None:
        self.dt = dt
        self._rows: deque[tuple[float, Array, Array, Array]] = deque(maxlen=keep)

    def __bool__(self) -> bool:
        return bool(self._rows)

    def clear(self) -> None:
        self._rows.clear()

    def extend(self, run: Samples) -> None:
        for k in range(len(run.t)):
            self._rows.append((float(run.t[k]), run.q[k], run.qd[k], run.qdd[k]))

    def rewind(self, after: float) -> tuple[Array, Array, Array] | None:
        """Forget the samples after ``after``; returns the newest kept (q, q̇, q̈)."""
        rows = self._rows
        while rows and rows[-1][0] > after + 1e-9:
            rows.pop()
        return rows[-1][1:] if rows else None

    def commanded_q(self, t: float) -> Array | None:
        """The commanded slider positions at time ``t``, interpolated between the two
        setpoints around it (the newest one after it), or None if ``t`` is before them.

        Interpolated, not the setpoint last in force: feedback comes at the drives' own
        clock phase, up to 1 ms after a setpoint's time, and at 0.5 m/s a zero-order hold
        would report up to 0.5 mm of following error the robot does not have (measured:
        ~1 µm or ~400 µm from one start of the drives to the next). O(1): the samples are
        consecutive on the grid, so the one at or before ``t`` is found by its index."""
        rows = self._rows
        if not rows or t < rows[0][0] - 1e-9:
            return None
        t_new = rows[-1][0]
        if t >= t_new - 1e-9:
            return rows[-1][1]
        back = int(np.ceil((t_new - t) / self.dt - 1e-6))  # rows back to the one ≤ t
        i = len(rows) - 1 - back
        ts, q = rows[i][0], rows[i][1]
        t1, q1 = rows[i + 1][0], rows[i + 1][1]
        if not ts <= t + 1e-9 < t1 or t1 - ts > 1.5 * self.dt:  # not on the grid after all
            return self._search(t)
        out: Array = q + (t - ts) / (t1 - ts) * (q1 - q)
        return out

    def _search(self, t: float) -> Array | None:
        later = None
        for ts, q, _, _ in reversed(self._rows):
            if ts <= t + 1e-9:
                if later is None or later[0] - ts > 1.5 * self.dt:
                    return q
                out: Array = q + (t - ts) / (later[0] - ts) * (later[1] - q)
                return out
            later = (ts, q)
        return None
