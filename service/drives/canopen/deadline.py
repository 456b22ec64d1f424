"""Sleeping until an instant of CLOCK_MONOTONIC, not for a duration.

A cycle that sleeps its period after its work drifts by the work's time and by every
late wake-up; one that sleeps until ``t_k`` does not: a late wake-up makes one cycle
late, the next is on its instant again. ``clock_nanosleep(CLOCK_MONOTONIC,
TIMER_ABSTIME)`` is that sleep (ctypes releases the interpreter lock for it), and
:func:`time.monotonic` is the same clock on Linux.
"""

from __future__ import annotations

import ctypes
import errno
import math
import time
from typing import Any

_CLOCK_MONOTONIC = 1
_TIMER_ABSTIME = 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_clock_nanosleep: Any
try:
    _clock_nanosleep = ctypes.CDLL("libc.so.6", use_errno=True).clock_nanosleep
    _clock_nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec),
                                 ctypes.c_void_p]  # fmt: skip
except (OSError, AttributeError):  # not glibc: a relative sleep to the same instant
    _clock_nanosleep = None


def sleep_until(t: float) -> None:
    """Return at CLOCK_MONOTONIC ``t`` [s] or at once if it has passed."""
    if _clock_nanosleep is None:
        delay = t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        return
    frac, whole = math.modf(t)
    ts = _Timespec(int(whole), int(frac * 1e9))
    while _clock_nanosleep(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ctypes.byref(ts), None) == errno.EINTR:
        pass


#: SCHED_FIFO priority of the wall clock's cycle thread, of python-can's receiving
#: thread and of the simulated devices: above the service's streaming thread (10), whose
#: buffer reaches 300 ms ahead, where the bus's beat has 4 ms.
CYCLE_PRIORITY = 20
#: SCHED_FIFO priority of the master's other threads that hold the interpreter lock
#: (zenoh's callbacks, the publishing thread): below the cycle, above every ordinary
#: process, so that no other process's work preempts one of them while the cycle
#: thread waits for the lock it holds.
HELPER_PRIORITY = 5

_helpers: set[int] = set()


def helper_thread() -> None:
    """Put the calling thread at :data:`HELPER_PRIORITY` once (where the host allows);
    cheap to call on every callback."""
    import os
    import threading

    tid = threading.get_native_id()
    if tid in _helpers:
        return
    _helpers.add(tid)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(HELPER_PRIORITY))
    except (AttributeError, OSError):
        pass
