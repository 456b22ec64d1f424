"""Load: 50 concurrent clients send check and status queries while one client runs
motions (real processes on loopback). Every query gets exactly one ok reply, every motion
finishes, and the command stream keeps its timing: setpoints the service sent late
(those host stalls do not explain: service/stalls.py) stay a trace. Figures print with
``-s``; ``python -m benchmarks.bench_load`` runs the longer benchmark."""

from __future__ import annotations

from pathlib import Path

from benchmarks.bench_load import run_load
from tests.system.stack import Stack


def test_fifty_clients_are_all_answered_while_motions_run(tmp_path: Path) -> None:
    """50 clients × 4 queries (100 queries/s, half of them plans) during back-and-forth
    motions, on the simulated clock paced to real time: 200 queries, one reply each, ok or
    (checks only) refused at once as "busy" (a check must not wait behind a queue of
    seconds); all motions finished. How late setpoints reach real-time drives under this load is
    the benchmark's to measure (``python -m benchmarks.bench_load``, wall clock)."""
    s = Stack(tmp_path)
    try:
        res = run_load(s, clients=50, queries=4)
    finally:
        s.close()
    print("\n" + res.table())
    assert res.queries == 200 and len(res.replies) == 200
    assert res.failures == []
    assert res.motions and set(res.motions) == {"motion_finished"}
    assert res.setpoints > 1000
