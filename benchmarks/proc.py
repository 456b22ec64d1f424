"""CPU time and resident memory of process trees, read from /proc (Linux).

A benchmark on a shared 2-core machine must say what each process costs, not only how
long things took: the service, the drives, the planners and the clients share the cores.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

_TICK = os.sysconf("SC_CLK_TCK")
_PAGE = os.sysconf("SC_PAGE_SIZE")


def _stat(pid: int) -> tuple[int, float, int] | None:
    """(parent pid, CPU seconds (user + system), resident bytes) of one process."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        with open(f"/proc/{pid}/statm") as f:
            rss_pages = int(f.read().split()[1])
    except (OSError, IndexError, ValueError):
        return None
    # fields[0] is the state (field 3 of proc(5)): ppid is field 4, utime 14, stime 15.
    return int(fields[1]), (int(fields[11]) + int(fields[12])) / _TICK, rss_pages * _PAGE


def tree(pid: int) -> list[int]:
    """``pid`` and all its descendants alive now."""
    parents: dict[int, list[int]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            st = _stat(int(name))
            if st is not None:
                parents.setdefault(st[0], []).append(int(name))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(parents.get(p, []))
    return out


@dataclass(frozen=True)
class Usage:
    cpu: float  # [s] user + system of the tree's live processes
    rss: int  # [bytes] resident, summed over the tree
    rss_main: int  # [bytes] resident of the root process alone


def usage(pid: int) -> Usage:
    cpu, rss, main = 0.0, 0, 0
    for p in tree(pid):
        st = _stat(p)
        if st is None:
            continue
        cpu += st[1]
        rss += st[2]
        if p == pid:
            main = st[2]
    return Usage(cpu, rss, main)
