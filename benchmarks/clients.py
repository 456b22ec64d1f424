"""Clients that query a running service at a steady pace, for the load and soak
benchmarks: ``n`` threads over :data:`SESSIONS` zenoh sessions (50 sessions in one
process would spend the 2-core machine's CPU on their own runtimes), each sending a small
ptp body to the next of its queryables every :data:`PACE` seconds, the clients spread
over one period. What a reply means is the caller's (``on_reply``)."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

from service.network import make_config
from service.stack.launch import LocalStack

PACE = 0.5  # [s] between one client's queries: 50 clients send 100 queries/s
SESSIONS = 5

#: ``on_reply(client, query, name, replies, reply, seconds)``: the number of replies that
#: came, and the one reply (None unless exactly one came); called under one lock.
OnReply = Callable[[int, int, str, int, dict[str, Any] | None, float], None]


def start_clients(
    stack: LocalStack,
    n: int,
    kinds: tuple[str, ...],
    more: Callable[[int], bool],
    on_reply: OnReply,
    home: np.ndarray,
) -> tuple[list[threading.Thread], list[zenoh.Session]]:
    """Start ``n`` client threads; client i's query k goes to ``kinds[(i + k) % len]`` (a
    ptp body to one of five targets near ``home``, the platform's home position) while
    ``more(k)``. Returns the threads (join them) and the sessions (close them after)."""
    sessions = [zenoh.open(make_config(connect=[stack.endpoint])) for _ in range(SESSIONS)]
    lock = threading.Lock()

    def client(i: int) -> None:
        sess = sessions[i % len(sessions)]
        time.sleep(PACE * i / n)  # spread the clients over one period
        k = 0
        while more(k):
            time.sleep(PACE)
            name = kinds[(i + k) % len(kinds)]
            body = {"kind": "ptp", "target": {"position": (home + [0, 0.01 * (k % 5), 0]).tolist()}}
            t0 = time.perf_counter()
            got = list(sess.get(stack.keys[name], payload=json.dumps(body).encode(), timeout=15.0))
            dt = time.perf_counter() - t0
            oks = [json.loads(r.ok.payload.to_bytes()) for r in got if r.ok is not None]
            with lock:
                on_reply(i, k, name, len(got), oks[0] if len(got) == len(oks) == 1 else None, dt)
            k += 1

    threads = [threading.Thread(target=client, args=(i,), daemon=True) for i in range(n)]
    for t in threads:
        t.start()
    return threads, sessions
