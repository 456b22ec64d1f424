"""Benchmark under load: 50 concurrent clients send check and status queries while one
client runs motions. Reports whether every query was answered, the reply latency (p50,
p99, max), the motions that finished, and how many setpoints reached the drives late:
all of them, those host stalls explain, and those the service sent late (target: none).
Run: ``python -m benchmarks.bench_load [--clients N] [--queries K] [--kinds check,status]``.

The 50 clients are threads over 5 zenoh sessions (10 each): 50 sessions in one process
of this 2-core machine spend its CPU on their own runtimes (measured: the service's
setpoints then arrive up to 350 ms late everywhere), which is a test artefact, not what
50 clients on their own machines would do to the service. ``run_load`` is also what
``tests/system/test_load.py`` runs."""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.clients import PACE, start_clients
from control import load_robot
from service.stack.launch import LocalStack

ROBOT = load_robot()
HOME = np.asarray(ROBOT.home.position)
CLIENTS = 50
QUERIES_EACH = 10


@dataclass
class LoadResult:
    queries: int  # sent
    replies: list[int] = field(default_factory=list)  # replies per query (must be 1 each)
    failures: list[str] = field(default_factory=list)  # queries without exactly one ok reply
    busy: int = 0  # checks refused at once as "busy" (documented: a reply, not a failure)
    check_latency: list[float] = field(default_factory=list)  # [s] per check query
    latency: list[float] = field(default_factory=list)  # [s] per query
    motions: list[str] = field(default_factory=list)  # how each motion ended
    late: int = 0  # setpoints that reached the drives after their time
    late_by_host: int = 0  # of them, those host stalls explain
    host_stalls: int = 0
    host_stall_longest: float = 0.0  # [s]
    setpoints: int = 0  # streamed during the run

    @property
    def late_by_service(self) -> int:
        return self.late - self.late_by_host

    def table(self) -> str:
        lat = np.array(self.latency or [np.nan]) * 1e3
        answered = len(self.replies) - len(self.failures)
        chk = np.array(self.check_latency or [np.nan]) * 1e3
        return "\n".join(
            [
                f"queries answered (one reply each, ok or a 'busy' check): {answered} of "
                f"{self.queries}; checks refused busy: {self.busy}",
                f"reply latency: p50 {np.median(lat):.1f} ms, p99 {np.percentile(lat, 99):.1f} "
                f"ms, max {lat.max():.1f} ms; checks alone: p50 {np.median(chk):.1f} ms, "
                f"p99 {np.percentile(chk, 99):.1f} ms",
                f"motions: {self.motions.count('motion_finished')} finished of "
                f"{len(self.motions)} ({sorted(set(self.motions))})",
                f"setpoints streamed: {self.setpoints}; late at the drives: {self.late}, of "
                f"them {self.late_by_host} by host stalls, {self.late_by_service} by the "
                f"service (target 0)",
                f"host stalls seen: {self.host_stalls}, longest "
                f"{self.host_stall_longest * 1e3:.0f} ms",
                *(f"  failure: {f}" for f in self.failures[:5]),
            ]
        )


def _drive_counts(stack: LocalStack) -> np.ndarray:
    time.sleep(0.15)  # the drives classify a late setpoint 0.1 s after it came
    fb = stack.latest("feedback") or {}
    keys = ("late_samples", "late_in_host_stalls", "host_stalls", "host_stall_longest")
    return np.array([fb.get(k, 0) for k in keys], dtype=float)  # none on the sim clock


def run_load(
    stack: LocalStack, *, clients: int = CLIENTS, queries: int = QUERIES_EACH,
    kinds: tuple[str, ...] = ("check", "status"),
) -> LoadResult:  # fmt: skip
    """``clients`` threads, each sending ``queries`` queries (cycling through ``kinds``)
    every PACE seconds, while this thread moves the robot back and forth until they are
    done (and for at least as long as they would take)."""
    res = LoadResult(queries=clients * queries if kinds else 0)
    before = _drive_counts(stack)
    cmd0 = stack.count("cmd")

    def on_reply(i: int, k: int, name: str, n: int, msg: dict[str, Any] | None, dt: float) -> None:
        res.replies.append(n)
        res.latency.append(dt)
        if name == "check":
            res.check_latency.append(dt)
        if msg is None:
            res.failures.append(f"client {i} query {k} ({name}): {n} replies")
        elif not msg.get("ok"):
            err = msg["error"]
            if err.get("details", {}).get("status") == "busy":
                res.busy += 1
            else:
                res.failures.append(f"client {i} query {k} ({name}): {err}")

    threads, sessions = start_clients(
        stack, clients if kinds else 0, kinds or ("status",), lambda k: k < queries, on_reply,
        HOME,
    )  # fmt: skip
    until = time.monotonic() + PACE * (queries + 1)
    moves = 0
    while any(t.is_alive() for t in threads) or time.monotonic() < until:
        try:
            r = stack.client.move((HOME + [0.0, 0.1 * (-1) ** moves, 0.0]).tolist())
            res.motions.append(stack.client.wait(r["motion_id"], timeout=30)["event"])
        except Exception as exc:  # e.g. fault_active after a fault: report, go on
            res.motions.append(getattr(exc, "code", type(exc).__name__))
            time.sleep(0.2)
        moves += 1
    for t in threads:
        t.join()
    for sess in sessions:
        sess.close()
    after = _drive_counts(stack)
    late, by_host, stalls, _ = after - before
    res.late, res.late_by_host, res.host_stalls = int(late), int(by_host), int(stalls)
    res.host_stall_longest = float(after[3])
    res.setpoints = sum(len(m["samples"]) for m in stack.seen("cmd", cmd0))
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clients", type=int, default=CLIENTS)
    ap.add_argument("--queries", type=int, default=QUERIES_EACH, help="per client")
    ap.add_argument("--kinds", default="check,status", help="comma-separated query kinds")
    args = ap.parse_args()
    stack = LocalStack(Path(tempfile.mkdtemp(prefix="bench_load_")))
    try:
        kinds = tuple(args.kinds.split(",")) if args.kinds else ()
        res = run_load(stack, clients=args.clients, queries=args.queries, kinds=kinds)
        print(f"\n{args.clients} clients x {args.queries} queries ({args.kinds or 'none'}):")
        print(res.table())
    finally:
        stack.close()


if __name__ == "__main__":
    main()
