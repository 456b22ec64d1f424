"""How a process of this project asks Linux for timely scheduling, where the OS lets it.

A motion controller on a shared machine must not wait for a core, for the interpreter lock
or for a garbage collection longer than its setpoint lookahead (20 ms). Every call here is
best effort: without the privilege (root) it does nothing, and the timing measurements
(late setpoints at the drives) show what that costs.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import os
import signal
import sys
import threading
from collections.abc import Iterator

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


@contextlib.contextmanager
def children_ignore_sigint() -> Iterator[None]:
    """Processes started inside ignore SIGINT for life (an ignored signal stays ignored
    across exec, and Python then installs no KeyboardInterrupt handler): a Ctrl-C to the
    process group is the parent's to handle, and the parent stops its children. A SIGINT to
    the parent meanwhile is not lost: it is blocked while ignored (Linux keeps a blocked
    signal pending whatever its disposition) and delivered on the way out. Only the main
    thread may change dispositions; from other threads children start as usual."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)


def set_nice(value: int) -> None:
    """This process (and every thread it starts later) at ``value``: -15 runs the service
    and the drives ahead of ordinary work; planners and clients stay at 0 or above."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, value)
    except (AttributeError, OSError):
        pass


def lowest_priority_thread() -> None:
    """The calling thread at nice 19, below everything else of its process (on Linux
    nice is a thread's own): work that may wait for idle cores."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
    except (AttributeError, OSError):
        pass


def realtime_thread(priority: int = 10) -> None:
    """Make the calling thread a better real-time citizen.

    1 ns timer slack (the default 50 µs makes short sleeps late), and SCHED_FIFO priority
    for this thread only: on a loaded machine a normal-priority thread can wait tens of
    milliseconds for a core, longer than the setpoint lookahead. The interpreter's lock
    switch interval drops to 1 ms so the thread gets the lock back soon after it wakes.
    ``priority`` 1-99: a bus master's cycle goes above the service's streaming thread
    (10), whose buffer reaches far ahead.
    """
    sys.setswitchinterval(0.001)
    _prctl(_PR_SET_TIMERSLACK, 1)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError):
        pass


def freeze_heap() -> None:
    """Exclude everything built at start-up from garbage collection: a full collection over
    the imported libraries' objects pauses every thread for ~60 ms, three times the
    setpoint lookahead (measured as one gap per motion in the drives' feedback)."""
    gc.collect()
    gc.freeze()


def name_thread(name: bytes) -> None:
    """Give the calling thread an OS-level name (``top -H``, /proc/PID/task/TID/comm), so
    what diagnostics cost is visible apart from the control threads."""
    try:
        ctypes.CDLL("libc.so.6").prctl(15, name[:15], 0, 0, 0)  # PR_SET_NAME
    except (OSError, AttributeError):
        pass
