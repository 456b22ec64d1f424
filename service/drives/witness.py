"""The host-stall witness loop (see :mod:`service.drives.stalls`), in a module of its own
that imports nothing but the standard library and :mod:`service.realtime`: it runs in a
spawned process per CPU, which imports this module, and the drives' imports (numpy and
more) cost each witness about 0.4 s of a CPU at every start of the drives."""

from __future__ import annotations

import os
import signal
import time
from multiprocessing.connection import Connection

from service.realtime import die_with_parent


def witness(conn: Connection, cpu: int, period: float, threshold: float) -> None:
    """The witness loop (child process on one CPU): sleep ``period``, report longer gaps."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # its parent's to handle; it dies with it
    die_with_parent()
    os.sched_setaffinity(0, {cpu})
    try:
        os.sched_setscheduler(
            0, os.SCHED_FIFO, os.sched_param(os.sched_get_priority_max(os.SCHED_FIFO))
        )
    except (AttributeError, OSError):
        pass
    last = time.monotonic()
    while True:
        time.sleep(period)
        now = time.monotonic()
        if now - last > period + threshold:
            try:
                conn.send((last + period, now))
            except (BrokenPipeError, OSError):
                return
        last = now
