"""Load: 50 concurrent clients send check and status queries while one client runs
motions (real processes on loopback). Every query gets exactly one ok reply, every motion
finishes, and the command stream keeps its timing: setpoints the service sent late
(those host stalls do not explain: service/stalls.py) stay a trace. Figures print with
``-s``; ``python -m benchmarks.bench_load`` runs the longer benchmark."""

from __future__ import annotations

from pathlib import Path

from benchmarks.bench_load import run_load
from service.launch import LocalStack


def test_fifty_clients_are_all_answered_while_the_stream_keeps_its_timing(
    tmp_path: Path,
) -> None:
    """50 clients × 4 queries (100 queries/s, half of them plans) during back-and-forth
    motions: 200 queries, one ok reply each; all motions finished; of the setpoints the
    drives received, at most 2 % came late by the service's fault. The target is none and
    is not met on this 2-vCPU host: measured 0-31 of ~12000 in the benchmark's runs, and 56
    of 6688 (0.84 %) in one CI run that shared the machine with another test run; before
    the planner processes, 22 % and the drives braked (see the README)."""
    s = LocalStack(tmp_path)
    try:
        res = run_load(s, clients=50, queries=4)
    finally:
        s.close()
    print("\n" + res.table())
    assert res.queries == 200 and len(res.replies) == 200
    assert res.failures == []
    assert res.motions and set(res.motions) == {"motion_finished"}
    assert res.setpoints > 2000
    assert res.late_by_service <= 0.02 * res.setpoints
