"""Host stalls: a witness process that sees them, and the rule that tells a setpoint made
late by one from a setpoint the service sent late.

This 2-vCPU VM freezes now and then as a whole: two threads at SCHED_FIFO priority, one
pinned to each vCPU and doing nothing but sleep 1 ms, both see the same gaps of 10-100 ms
at the same instants, about twice a second, with the machine otherwise idle (measured
with the witness, :mod:`service.drives.witness`; the kernel log says ``hrtimer:
interrupt took 50315263 ns``). No process of the guest can run during such a freeze, so
a setpoint due inside it reaches the drives late however early the service meant to send
it. A real drive runs on its own hardware; our simulated drives run in the frozen guest
too.

So the drives count every late setpoint, and also those the stalls explain: a setpoint
due at t that arrived at r > t is *late by host stalls* when its lateness r − t is at most
the time the host stood still between t − window − recovery and r, plus a grace for each
stall in that time. The window is 20 ms: with the wall clock's 300 ms buffer only a
batch that supersedes it (a stop, a new motion) can be late at all, and it is sent 10 ms
or more before its first sample is due (``ServiceConfig.react``); after a thaw every
process catches up at once (the drives replay the frozen time, the service sends what it
owes), which took up to ~30 ms
(measured: setpoints 1-5 ms late when a 100 ms freeze had ended 20-30 ms before they were
due), hence the recovery. Any other late setpoint is the stream's fault: the load test
demands none.

The witness is a process of its own at the highest SCHED_FIFO priority, so neither the
interpreter lock nor any of our threads can hold it up: only the host (or the kernel)
can. It needs root for that priority; without it, it still reports, but what it sees is
then also ordinary scheduling delay.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
from collections import deque

import numpy as np
from numpy.typing import NDArray

from service.drives.witness import witness
from service.realtime import children_ignore_sigint

#: A gap of the witness's sleep loop beyond its period plus this [s] is reported as a stall.
THRESHOLD = 0.003


class StallWitness:
    """Starts one witness process per CPU and keeps the stalls they report over the last
    ``memory`` seconds (CLOCK_MONOTONIC, shared by the processes of one host).

    One per CPU, because the host also freezes one vCPU alone (measured: a third of the
    gaps of two pinned witnesses were seen by one of them only), and a setpoint passes
    through a dozen threads (the service's streaming thread and zenoh runtime, the drives'
    zenoh runtime and callback) on either CPU.
    """

    def __init__(self, period: float = 4e-3, memory: float = 30.0) -> None:
        # 4 ms, not 1: each witness then costs ~1 % of a core instead of ~4 % (measured),
        # and sees every stall over 7 ms; the setpoint buffer hides shorter ones anyway.
        ctx = multiprocessing.get_context("spawn")
        ours, theirs = ctx.Pipe(duplex=False)
        self._procs = [
            ctx.Process(
                target=witness,
                args=(theirs, cpu, period, THRESHOLD),
                name=f"prrs-stall-witness-{cpu}",
                daemon=True,
            )
            for cpu in sorted(os.sched_getaffinity(0))
        ]
        with children_ignore_sigint():
            for proc in self._procs:
                proc.start()
        theirs.close()
        self._conn = ours
        self._memory = memory
        self._lock = threading.Lock()
        self._stalls: deque[tuple[float, float]] = deque()
        self.count = 0  # stalls seen since the start
        self.longest = 0.0  # [s]
        self._reader = threading.Thread(target=self._read, name="prrs-stalls", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while True:
            try:
                a, b = self._conn.recv()
            except (EOFError, OSError):
                return
            with self._lock:
                self._stalls.append((a, b))
                self.count += 1
                self.longest = max(self.longest, b - a)
                while self._stalls and self._stalls[0][1] < b - self._memory:
                    self._stalls.popleft()

    def stalls(self) -> NDArray[np.float64]:
        """(K, 2) [start, end] of the stalls remembered, oldest first."""
        with self._lock:
            return np.asarray(self._stalls, dtype=float).reshape(-1, 2)

    def close(self) -> None:
        for proc in self._procs:  # all at once, then wait for them together
            proc.terminate()
        for proc in self._procs:
            proc.join(timeout=2.0)
        self._conn.close()


def merged(stalls: NDArray[np.float64]) -> NDArray[np.float64]:
    """(K, 2) intervals → their union as disjoint intervals, in order."""
    if len(stalls) == 0:
        return stalls.reshape(0, 2)
    s = stalls[np.argsort(stalls[:, 0])]
    # An interval starts a new group when it begins after every earlier one has ended.
    ends = np.maximum.accumulate(s[:, 1])
    new = np.concatenate([[True], s[1:, 0] > ends[:-1]])
    return np.column_stack([s[new, 0], np.maximum.reduceat(s[:, 1], np.flatnonzero(new))])


def late_by_stall(
    due: NDArray[np.float64],
    arrived: NDArray[np.float64],
    stalls: NDArray[np.float64],
    *,
    window: float,
    recovery: float,
    grace: float,
) -> NDArray[np.bool_]:
    """Which late setpoints host stalls explain (see the module docstring).

    due, arrived: (N,) [s]; stalls: (K, 2) [start, end] from any CPU. True where the
    setpoint's lateness, arrived − due, is at most the time the host stood still between
    due − window − recovery and its arrival (the union of the stalls) plus ``grace`` for each stall
    in that time: after every thaw the chain of threads a setpoint passes through must be
    scheduled again, behind the backlog of every other process.
    """
    if len(due) == 0:
        return np.zeros(0, dtype=bool)
    m = merged(stalls)
    lo = (due - window - recovery)[:, None]
    hi = arrived[:, None]
    overlap = np.minimum(hi, m[None, :, 1]) - np.maximum(lo, m[None, :, 0])
    frozen = np.clip(overlap, 0.0, None).sum(axis=1)
    thaws = (overlap > 0).sum(axis=1)
    return np.asarray(arrived - due <= frozen + grace * thaws)
