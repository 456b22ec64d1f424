"""How a process of this project asks Linux for timely scheduling, where the OS lets it.

A motion controller on a shared machine must not wait for a core, for the interpreter lock
or for a garbage collection longer than its setpoint lookahead (20 ms). Every call here is
best effort: without the privilege (root) it does nothing, and the timing measurements
(late setpoints at the drives) show what that costs.
"""

from __future__ import annotations

import ctypes
import gc
import os
import signal
import sys

_PR_SET_PDEATHSIG = 1
_PR_SET_TIMERSLACK = 29


def _prctl(option: int, value: int) -> None:
    try:
        ctypes.CDLL("libc.so.6").prctl(option, value, 0, 0, 0)
    except OSError:
        pass


def die_with_parent() -> None:
    """In a child: get SIGTERM when the parent dies, so a killed service or a crashed test
    leaves no orphaned process running."""
    _prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))


def set_nice(value: int) -> None:
    """This process (and every thread it starts later) at ``value``: -15 runs the service
    and the drives ahead of ordinary work; planners and clients stay at 0 or above."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, value)
    except (AttributeError, OSError):
        pass


def realtime_thread() -> None:
    """Make the calling thread a better real-time citizen.

    1 ns timer slack (the default 50 µs makes short sleeps late), and SCHED_FIFO priority
    for this thread only: on a loaded machine a normal-priority thread can wait tens of
    milliseconds for a core, longer than the setpoint lookahead. The interpreter's lock
    switch interval drops to 1 ms so the thread gets the lock back soon after it wakes.
    """
    sys.setswitchinterval(0.001)
    _prctl(_PR_SET_TIMERSLACK, 1)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    except (AttributeError, OSError):
        pass


def freeze_heap() -> None:
    """Exclude everything built at start-up from garbage collection: a full collection over
    the imported libraries' objects pauses every thread for ~60 ms, three times the
    setpoint lookahead (measured as one gap per motion in the drives' feedback)."""
    gc.collect()
    gc.freeze()
