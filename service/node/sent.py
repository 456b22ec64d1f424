"""The setpoints the service has sent, newest last: what the drives were told to do at
each instant, for the following error of every feedback sample and for rewinds."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from service.node.timeline import Samples

Array = NDArray[np.float64]


class SentHistory:
    """The last ``keep`` setpoints sent, in time order (a rewind drops the newest, and what
    follows is sent from right after what is kept).

    Kept in numpy arrays twice ``keep`` long, the live rows being ``[lo, hi)``; when the
    end is reached the live rows move to the front (amortized O(1) per sample), so a batch
    of feedback is looked up with one ``searchsorted``, not a Python loop."""

    def __init__(self, dt: float, keep: int = 4000) -> None:
        self.dt, self.keep = dt, keep
        self._t = np.empty(2 * keep)
        self._x = np.empty((2 * keep, 3, 6))  # q, q̇, q̈
        self._lo = self._hi = 0

    def __bool__(self) -> bool:
        return self._hi > self._lo

    def __len__(self) -> int:
        return self._hi - self._lo

    def clear(self) -> None:
        self._lo = self._hi = 0

    def extend(self, run: Samples) -> None:
        t = np.asarray(run.t, dtype=float)[-self.keep :]
        n = len(t)
        x = np.stack([run.q[-n:], run.qd[-n:], run.qdd[-n:]], axis=1)
        if self._hi + n > len(self._t):  # move the rows still kept to the front
            first = max(self._lo, self._hi + n - self.keep)
            m = self._hi - first
            self._t[:m], self._x[:m] = self._t[first : self._hi], self._x[first : self._hi]
            self._lo, self._hi = 0, m
        self._t[self._hi : self._hi + n], self._x[self._hi : self._hi + n] = t, x
        self._hi += n
        self._lo = max(self._lo, self._hi - self.keep)

    def rewind(self, after: float) -> tuple[Array, Array, Array] | None:
        """Forget the samples after ``after``; returns the newest kept (q, q̇, q̈)."""
        ts = self._t[self._lo : self._hi]
        self._hi = self._lo + int(np.searchsorted(ts, after + 1e-9, side="right"))
        if self._hi == self._lo:
            return None
        x = self._x[self._hi - 1]
        return x[0].copy(), x[1].copy(), x[2].copy()

    def commanded_q(self, t: float) -> Array | None:
        """The commanded slider positions at time ``t``, or None if ``t`` is before them
        (see :meth:`commanded_q_many`)."""
        q = self.commanded_q_many(np.array([t]))
        return None if np.isnan(q[0, 0]) else q[0]

    def commanded_q_many(self, t: Array) -> Array:
        """(n, 6) commanded slider positions at the times ``t`` (n,), NaN rows before the
        first sample kept.

        Interpolated between the two setpoints around each time (the newest one after it),
        not the setpoint last in force: feedback comes at the drives' own clock phase, up
        to 1 ms after a setpoint's time, and at 0.5 m/s a zero-order hold would report up
        to 0.5 mm of following error the robot does not have (measured: ~1 µm or ~400 µm
        from one start of the drives to the next). Across a gap in the grid (over 1.5 dt)
        the earlier setpoint holds; after the newest, the newest does."""
        t = np.asarray(t, dtype=float)
        ts, q = self._t[self._lo : self._hi], self._x[self._lo : self._hi, 0]
        if len(ts) == 0:
            return np.full((len(t), 6), np.nan)
        i = np.searchsorted(ts, t + 1e-9, side="right") - 1  # the row at or before t
        if len(t) and i.min() >= 0 and i.max() < len(ts) - 1:  # the common case: inside
            span = ts[i + 1] - ts[i]
            if span.max() <= 1.5 * self.dt:  # on the grid throughout: interpolate all
                w = np.minimum((t - ts[i]) / span, 1.0)[:, None]
                inside: Array = q[i] + w * (q[i + 1] - q[i])
                return inside
        out = np.full((len(t), 6), np.nan)
        ok = i >= 0
        i0 = np.where(ok, i, 0)
        i1 = np.minimum(i0 + 1, len(ts) - 1)
        span = ts[i1] - ts[i0]
        interp = ok & (i1 > i0) & (span <= 1.5 * self.dt)
        w = np.where(interp, (t - ts[i0]) / np.where(span > 0, span, 1.0), 0.0)
        w = np.clip(w, 0.0, 1.0)[:, None]
        out[ok] = (q[i0] + w * (q[i1] - q[i0]))[ok]
        return out

    def _search(self, t: float) -> Array | None:
        """The plain backwards search that :meth:`commanded_q_many` must equal (tests)."""
        later = None
        for k in range(self._hi - 1, self._lo - 1, -1):
            ts, q = self._t[k], self._x[k, 0]
            if ts <= t + 1e-9:
                if later is None or later[0] - ts > 1.5 * self.dt:
                    return q.copy()
                out: Array = q + (t - ts) / (later[0] - ts) * (later[1] - q)
                return out
            later = (ts, q)
        return None
