"""Benchmark: what rerun diagnostics cost the motion service (the target: within 10 % of
the service's CPU and stream timing without them).

Real processes as in the service tests (``prrs serve`` and ``prrs sim`` over zenoh on
loopback): each configuration, logging off and ``--rerun-save``, runs the same motion
script for ``--seconds`` (point-to-point moves, every third one replaced mid-motion),
``--repeat`` times. By default the two configurations run at the same time, each on its
own stack, so that whatever else loads the shared machine loads both alike (which one
starts first alternates); ``--sequential`` runs one stack at a time. Measured per run:

- service CPU: utime + stime of the serve process from ``/proc/<pid>/stat`` over the run,
  as a share of one core, per thread from ``/proc/<pid>/task`` (the recorder's thread is
  ``prrs-diagnose``), and apart from it the CPU of the diagnostics writer process (rerun
  itself, 10 nice levels lower; its own figure, not part of the service's);
- stream lateness: the drives' ``late_samples`` count (setpoints that arrived after their
  own timestamp) over the run, and from a subscriber here the lead of each setpoint batch
  on arrival (t of its first sample − receive time; the lookahead is 20 ms) and the gaps
  between batches.

Prints a table with the ratios on/off. Run: ``python -m benchmarks.bench_logging``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from control import load_robot
from control.errors import PrrsError
from service.stack.launch import LocalStack

TICK = os.sysconf("SC_CLK_TCK")
ROBOT = load_robot()
HOME = np.asarray(ROBOT.home.position)
TARGETS = [  # moderate moves around home: the service's own limits are not under test here
    (HOME + [0.0, 0.08, 0.01], [0.0, 0.0, 0.0]),
    (HOME + [0.01, -0.06, -0.01], [0.02, -0.01, 0.03]),
    (HOME + [-0.01, 0.04, 0.02], [0.0, 0.02, -0.03]),
    (HOME + [0.0, -0.08, 0.0], [0.0, 0.0, 0.03]),
]


def _cpu_ticks(pid: int, task: str | None = None) -> int:
    path = f"/proc/{pid}/stat" if task is None else f"/proc/{pid}/task/{task}/stat"
    fields = Path(path).read_text().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime, stime (fields 14, 15 of stat)


def _children_ticks(pid: int) -> int:
    """CPU ticks of the process's children (the diagnostics writer), 0 without any."""
    total = 0
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            kids = Path(f"/proc/{pid}/task/{tid}/children").read_text().split()
        except OSError:
            continue
        for kid in kids:
            try:
                total += _cpu_ticks(int(kid))
            except (OSError, ValueError):
                pass
    return total


def _threads(pid: int) -> dict[str, tuple[str, int]]:
    """tid -> (thread name, CPU ticks) of every thread of the process."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            name = Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()
            out[tid] = (name, _cpu_ticks(pid, tid))
        except OSError:
            pass
    return out


def _late_samples(stack: LocalStack, timeout: float = 5.0) -> int:
    """The drives' running count of setpoints that arrived after their own timestamp."""
    got: list[int] = []
    sub = stack.session.declare_subscriber(
        stack.keys["feedback"],
        lambda s: got.append(int(json.loads(s.payload.to_bytes()).get("late_samples", 0))),
    )
    deadline = time.monotonic() + timeout
    while not got and time.monotonic() < deadline:
        time.sleep(0.01)
    sub.undeclare()
    if not got:
        raise TimeoutError("no feedback from the simulated drives")
    return got[0]


def _lighten(stack: LocalStack) -> None:
    """Drop the stack's feedback and state recorders: parsing 1.1 kHz of JSON in this
    process would compete for the two cores with the processes measured."""
    stack.stop_recording("feedback", "state")


def _recover(stack: LocalStack, timeout: float = 10.0) -> None:
    """After a fault: reset once the stop has ended."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            stack.client.reset()
            time.sleep(0.5)  # a fault right after a reset would make a storm of them
            return
        except PrrsError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def _motions(stack: LocalStack, seconds: float) -> tuple[int, int, int]:
    """Moves among the targets for ``seconds``; every third is replaced mid-motion.

    Returns (motions, replacements refused, faults). A replacement must be planned within
    the splice margin, which a loaded 2-core machine misses now and then; a fault (e.g. a
    following error after a stall) is reset and the script goes on.
    """
    end, k, refused, faults = time.monotonic() + seconds, 0, 0, 0
    while time.monotonic() < end:
        k += 1
        try:
            pos, rpy = TARGETS[k % len(TARGETS)]
            reply = stack.client.move(pos.tolist(), rpy)
            if k % 3 == 2:
                time.sleep(0.15)
                pos, rpy = TARGETS[(k + 2) % len(TARGETS)]
                try:
                    reply = stack.client.move(pos.tolist(), rpy)
                except PrrsError as exc:
                    if exc.code == "fault_active":
                        raise
                    refused += 1  # deadline missed, or the planner could not retarget
            ended = stack.client.wait(reply["motion_id"], timeout=20)
            if ended["event"] == "fault":
                raise PrrsError(ended["detail"].get("message", "fault"))
        except PrrsError:
            faults += 1
            _recover(stack)
        time.sleep(0.1)
    return k, refused, faults


class _Run:
    """One stack, logging on or off, measured over one motion script."""

    def __init__(self, logging_on: bool, tmp: Path) -> None:
        self.logging_on = logging_on
        self.rrd = tmp / f"run_{time.monotonic_ns()}.rrd"
        args = ("--rerun-save", str(self.rrd)) if logging_on else ()
        self.stack = LocalStack(tmp / ("on" if logging_on else "off"), serve_args=args)
        _lighten(self.stack)
        if self.stack.client.status()["fault"] is not None:
            # The simulated drives can brake before the service's first setpoint reaches
            # them on a loaded machine (a start-up race of the stack): take over.
            _recover(self.stack)
        self.pid = self.stack.procs["serve"].pid
        self.result: dict[str, Any] = {}

    def measure(self, seconds: float) -> None:
        try:
            self._measure(seconds)
        except Exception as exc:  # an overloaded machine can stall the service for seconds
            self.result = {"logging": self.logging_on, "error": f"{type(exc).__name__}: {exc}"}

    def _measure(self, seconds: float) -> None:
        stack, pid = self.stack, self.pid
        late0 = _late_samples(stack)
        n0 = stack.count("cmd")
        threads0, cpu0, t0 = _threads(pid), _cpu_ticks(pid), time.monotonic()
        kids0 = _children_ticks(pid)
        n, refused, faults = _motions(stack, seconds)
        threads1, cpu1, t1 = _threads(pid), _cpu_ticks(pid), time.monotonic()
        kids1 = _children_ticks(pid)
        late1 = _late_samples(stack)
        cmd = stack.seen("cmd", n0)
        wall = t1 - t0
        by_name: dict[str, int] = {}
        for tid, (name, ticks) in threads1.items():
            by_name[name] = by_name.get(name, 0) + ticks - threads0.get(tid, (name, 0))[1]
        arrivals = np.array([m["_received"] for m in cmd])
        leads = np.array([m["samples"][0]["t"] for m in cmd]) - arrivals
        gaps = np.diff(arrivals)
        self.result = {
            "logging": self.logging_on,
            "motions": n,
            "refused": refused,
            "faults": faults,
            "wall": wall,
            "cpu": (cpu1 - cpu0) / TICK / wall,
            "writer_cpu": (kids1 - kids0) / TICK / wall,
            "threads": {k: v / TICK / wall for k, v in by_name.items()},
            "late_samples": late1 - late0,
            "batches": len(leads),
            "late_batches": int((leads < 0).sum()),
            "lead_p1": float(np.percentile(leads, 1)),
            "lead_min": float(leads.min()),
            "gap_p99": float(np.percentile(gaps, 99)),
            "gap_max": float(gaps.max()),
        }

    def close(self) -> None:
        self.stack.close()
        self.result.setdefault("logging", self.logging_on)
        self.result["rrd_bytes"] = self.rrd.stat().st_size if self.rrd.exists() else 0


def run_pair(seconds: float, tmp: Path, on_first: bool) -> tuple[dict[str, Any], ...]:
    """Both configurations at once, each its own stack: whatever else loads the shared
    machine meanwhile loads both alike."""
    runs: list[_Run] = []
    try:
        for on in (on_first, not on_first):
            runs.append(_Run(on, tmp))
        time.sleep(2.0)  # start-up work (imports, the recorder opening) settles
        threads = [threading.Thread(target=r.measure, args=(seconds,)) for r in runs]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        for r in runs:
            r.close()
    return tuple(r.result for r in sorted(runs, key=lambda r: r.logging_on))


def run_alone(logging_on: bool, seconds: float, tmp: Path) -> dict[str, Any]:
    r = _Run(logging_on, tmp)
    try:
        time.sleep(2.0)
        r.measure(seconds)
    finally:
        r.close()
    return r.result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="motion script per run")
    ap.add_argument("--repeat", type=int, default=3, help="runs per configuration")
    ap.add_argument(
        "--sequential",
        action="store_true",
        help="one stack at a time (default: both configurations at once, paired)",
    )
    args = ap.parse_args()
    results: dict[bool, list[dict[str, Any]]] = {False: [], True: []}
    with tempfile.TemporaryDirectory() as d:
        for k in range(args.repeat):
            if args.sequential:
                pair = tuple(run_alone(on, args.seconds, Path(d)) for on in (False, True))
            else:
                pair = run_pair(args.seconds, Path(d), on_first=bool(k % 2))
            if any("error" in r for r in pair):  # keep the pairs whole
                print(f"run {k + 1} left out: " + "; ".join(r.get("error", "") for r in pair))
                continue
            for r in pair:
                results[r["logging"]].append(r)
                print(
                    f"logging {'on ' if r['logging'] else 'off'}: {r['motions']} motions "
                    f"({r['refused']} replacements refused, {r['faults']} faults) in "
                    f"{r['wall']:.1f} s, CPU {100 * r['cpu']:.1f} % of a core, "
                    f"{r['late_samples']} late samples, lead p1 {1e3 * r['lead_p1']:.1f} ms",
                    flush=True,
                )

    if not results[False] or not results[True]:
        raise SystemExit("no complete run: the machine is too busy to measure")

    def med(on: bool, key: str) -> float:
        return statistics.median(r[key] for r in results[on])

    rows = [
        ("service CPU [% of a core]", "cpu", 100.0),
        ("  + writer process (nice +10) [%]", "writer_cpu", 100.0),
        ("late samples (drives' count)", "late_samples", 1.0),
        ("late batches (lead < 0 on arrival)", "late_batches", 1.0),
        ("batch lead on arrival, p1 [ms]", "lead_p1", 1e3),
        ("batch lead on arrival, min [ms]", "lead_min", 1e3),
        ("gap between batches, p99 [ms]", "gap_p99", 1e3),
        ("gap between batches, max [ms]", "gap_max", 1e3),
        ("faults of the service (reset, script goes on)", "faults", 1.0),
    ]
    n = args.repeat
    how = "one stack at a time" if args.sequential else "both at once, each on its own stack"
    print(f"\nmedians of {n} runs of {args.seconds:.0f} s each per configuration ({how})")
    print(f"{'':38} {'off':>9} {'on':>9} {'on/off':>8}")
    for label, key, scale in rows:
        off, on = med(False, key) * scale, med(True, key) * scale
        ratio = f"{on / off:8.3f}" if off else ("    1.000" if on == off else "      n/a")
        print(f"{label:38} {off:9.2f} {on:9.2f} {ratio}")
    samples = statistics.median(r["batches"] for r in results[True])
    print(f"{'setpoint batches received per run':38} {samples:9.0f}")
    size = statistics.median(r["rrd_bytes"] for r in results[True]) / 1e6
    print(f"recording: {size:.1f} MB per run ({size / args.seconds * 60:.1f} MB per minute)")
    print("\nthreads of the serve process [% of a core, median; python = the interpreter's]:")
    names = sorted({k for on in (False, True) for r in results[on] for k in r["threads"]})
    for k in sorted(names, key=lambda k: -max(r["threads"].get(k, 0.0) for r in results[True])):
        off, on = (
            statistics.median(r["threads"].get(k, 0.0) for r in results[c]) for c in (False, True)
        )
        if max(off, on) >= 0.001:
            print(f"  {k:24} {100 * off:6.2f} {100 * on:6.2f}")


if __name__ == "__main__":
    main()
