"""The master's cycle on the wall clock: one thread of its own, woken at absolute
instants, that does nothing but the cycle.

SYNC k is due at ``t_k + lag`` of CLOCK_MONOTONIC (``t_k = k · period``). The thread
sleeps until that instant (:func:`.deadline.sleep_until`), never for a period, runs at
SCHED_FIFO where the host allows (:func:`service.realtime.realtime_thread`), takes the
target for SYNC k from the master's own buffer of the service's setpoints (filled by
zenoh's thread, :class:`.setpoint_inbox.SetpointInbox`), runs the cycle
(:meth:`.master.Cia402Master.wall_cycle`: the answer to the previous SYNC, which had a
whole period to come, then the targets and this SYNC; it never waits for a frame) and
hands the feedback to the node's publishing thread. Zenoh, the service's buffer, the
publishing and the reading of a fault's error code by SDO all happen off this thread.

A host that stands still stops SYNC and the targets together. The thread sees it as a
wake-up one period or more after its instant: a host stall, counted with its length.
The SYNCs it missed are not sent afterwards in a burst, nor skipped (their targets would
jump the drives ahead by the stall): the cycle goes on from the next SYNC number at once
(one late SYNC), then on a grid later than the service's time by the stall (the lag),
and its feedback stays stamped ``t_k``, the service's time of the targets it played, so
that the service's following error compares like with like. The lag is dropped where
nothing moves: while the service holds the robot still over the lag's SYNCs, or while no
drive follows its targets (a whole number of periods: the rest is the grid's phase). A
lag beyond ``max_lag`` is a fault of kind ``sync_late``: the master quick-stops the
drives.

The service's setpoints running out for ``watchdog`` is an ``underrun``: quick stop too.
After either stop the service's brake stays on until a hold where the drives stand (its
reset).

With simulated drives, the devices stand still with the host, so a lag costs them
nothing; a real drive that misses SYNCs for longer than it tolerates faults instead
(docs/drives.md says what a real installation needs).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from control.errors import PrrsError
from service.drives.canopen.deadline import CYCLE_PRIORITY, sleep_until
from service.drives.canopen.master import Cia402Master, CycleFeedback
from service.drives.canopen.setpoint_inbox import SetpointInbox
from service.realtime import name_thread, realtime_thread

log = logging.getLogger("prrs.canopen")


@dataclass
class CycleTimes:
    """What the cycle thread saw of one cycle (CLOCK_MONOTONIC [s])."""

    due: float  # the SYNC's instant
    sent: float  # when it went out
    ended: float  # when its answer was taken (the next cycle's start)
    new_late_syncs: int
    new_lost_frames: int


@dataclass
class StallCounters:
    host_stalls: int = 0  # wake-ups one period or more after their instant
    host_stall_longest: float = 0.0  # [s]
    lag: float = 0.0  # [s] behind the service's time, now
    lag_longest: float = 0.0  # [s]
    lag_dropped: int = 0  # times the lag was dropped where nothing moved

    def to_dict(self) -> dict[str, float | int]:
        return dict(self.__dict__)


class WallCycle:
    """See the module docstring. ``lock`` guards ``inbox`` (zenoh's thread fills it);
    ``switches(k, here)`` applies the service's brake and its release at SYNC k under
    it; ``heard_service()`` is when the service was last heard (None: not yet);
    ``emit(fb, times)`` takes each cycle's feedback off the thread."""

    def __init__(
        self,
        master: Cia402Master,
        inbox: SetpointInbox,
        lock: threading.Condition,
        q0: NDArray[np.float64],
        *,
        watchdog: float,
        max_lag: float,
        switches: Callable[[int, NDArray[np.float64]], None],
        heard_service: Callable[[], float | None],
        emit: Callable[[CycleFeedback, CycleTimes], None],
    ) -> None:
        self.master, self.inbox, self.lock = master, inbox, lock
        self.watchdog, self.max_lag = watchdog, max_lag
        self._switches, self._heard, self._emit = switches, heard_service, emit
        self.counters = StallCounters()
        self.stalls_at: dict[int, float] = {}  # injected: SYNC number → [s] to stand still
        self._late: tuple[int, int] = (0, 0)  # injected: from SYNC number, how many late
        self.failure: str | None = None
        self._q = np.asarray(q0, dtype=float)
        self._tau = np.zeros(len(q0))
        self._here = self._q.copy()  # where the drives stand, as their latest TPDOs say
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="prrs-canopen-cycle", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    def _run(self) -> None:
        realtime_thread(CYCLE_PRIORITY)
        name_thread(b"prrs-can-cycle")
        m, period = self.master, self.master.timing.period
        m.k = math.ceil(time.monotonic() / period) + 1
        starved_since: float | None = None
        sent: tuple[float, float] | None = None  # the latest SYNC's (instant, sent at)
        try:
            while not self._stop.is_set():
                due = m.timing.sync_time(m.k) + self.counters.lag
                sleep_until(due)
                self._injected(m.k, due)
                now = time.monotonic()
                due = self._behind(due, now, period)
                t = m.timing.sync_time(m.k)
                with self.lock:
                    self._switches(m.k, self._here)
                    setpoints = self.inbox.setpoints(m.k)
                    self.inbox.done_with(m.k)
                    heard = self._heard()
                if setpoints is not None:
                    (self._q, self._tau), starved_since = setpoints, None
                elif heard is not None and not m.quick_stopping:
                    starved_since = now if starved_since is None else starved_since
                    if now - starved_since > self.watchdog:
                        log.warning("no setpoints for %.3f s: quick stop", now - starved_since)
                        self._quick_stop("underrun", t)
                if self.counters.lag > self.max_lag and not m.quick_stopping:
                    log.warning("%.3f s behind the service's time: quick stop",
                                self.counters.lag)  # fmt: skip
                    self._quick_stop("sync_late", t)
                before = m.counters()
                fb = m.wall_cycle(self._q, self._tau, due)
                m.late_at.discard(m.k - 1)  # counted
                if fb is not None:
                    self._here = fb.q
                if fb is not None and sent is not None:  # SYNC k − 1's answer
                    after = fb.counters
                    times = CycleTimes(*sent, time.monotonic(),
                                       after["late_syncs"] - before["late_syncs"],
                                       after["lost_frames"] - before["lost_frames"])  # fmt: skip
                    self._emit(fb, times)
                sent = (due, m.sync_sent_at)
                self._drop_lag(period)
        except PrrsError as exc:
            log.error("the drive cycle stopped: %s", exc)
            self.failure = exc.message

    def _quick_stop(self, kind: str, t: float) -> None:
        """The master's own stop. The service's brake goes on with it, and only a hold
        where the drives stand (the service's reset) releases it: without it, a stop
        while another fault was latched (or before the service started) left the drives
        quick-stopped for good, as the release of a brake never put on does nothing."""
        with self.lock:
            self.inbox.braked = True
        self.master.quick_stop(kind, t)

    def late_from(self, k: int, count: int) -> None:
        """Tests: the ``count`` SYNCs sent from number ``k`` on go out late, past the
        window (SYNC numbers, not instants: the lag's drop may skip numbers)."""
        with self.lock:
            self._late = (k, count)

    def _injected(self, k: int, due: float) -> None:
        """Tests: a SYNC sent late (past the window), or the thread standing still."""
        m = self.master
        with self.lock:
            first, left = self._late
            late = left > 0 and k >= first
            if late:
                self._late = (first, left - 1)
        if late:
            sleep_until(due + m.cfg.sync_window + 1e-3)
        stall = self.stalls_at.pop(k, None)
        if stall is not None:
            sleep_until(due + stall)

    def _behind(self, due: float, now: float, period: float) -> float:
        """The instant of this SYNC: ``due``, or after a host stall now, the grid moved
        by the stall (the lag grows by it). The SYNC that the stall held up is late, and
        counted so; the ones after it keep their period again. (Shifted by whole
        periods only, this one would go out anywhere in its period, late by chance;
        shifted for every SYNC past its window, a soak on a quiet host had ten times
        the late SYNCs and faulted on them.)"""
        behind = now - due
        if behind < period:
            return due
        c = self.counters
        c.host_stalls += 1
        c.host_stall_longest = max(c.host_stall_longest, behind)
        c.lag += behind
        c.lag_longest = max(c.lag_longest, c.lag)
        self.master.late_at.add(self.master.k)  # the drives saw one SYNC come late
        return now

    def _drop_lag(self, period: float) -> None:
        """Catch up with the service's time where that moves nothing."""
        c, m = self.counters, self.master
        cycles = math.floor(c.lag / period + 1e-9)  # the rest stays as the grid's phase
        if cycles <= 0:
            return
        with self.lock:
            # not ``enabled``: a drive whose TPDO is late still follows its targets
            still = not m.following or self.inbox.still(m.k, cycles)
        if still:
            m.advance(cycles)
            c.lag -= cycles * period
            c.lag_dropped += 1


def in_stalls(spans: NDArray[np.float64], stalls: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Which of the spans (N, 2) [from, to] [s] a host stall (K, 2) [start, end]
    overlaps: an event (a late SYNC, a lost TPDO) that a stall explains."""
    if len(spans) == 0 or len(stalls) == 0:
        return np.zeros(len(spans), dtype=bool)
    lo = np.maximum(spans[:, None, 0], stalls[None, :, 0])
    hi = np.minimum(spans[:, None, 1], stalls[None, :, 1])
    return np.asarray((hi > lo).any(axis=1))
