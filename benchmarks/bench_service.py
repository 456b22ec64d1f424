"""Benchmark: the motion service in real processes on loopback (service.stack.launch).

1. Reply latency of accepted point-to-point requests, planning included: p50 / p99 over
   ``--requests`` requests (each replaces the previous motion). Target: p99 ≤ 20 ms.
2. A ``--duration`` second run of back-and-forth motions: setpoints that reached the drives
   after their own timestamp (counted by the simulated drives), the period and jitter of
   the setpoint messages as received, and the CPU the service process used.

Run: ``python -m benchmarks.bench_service`` (about 90 s with the defaults).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from control import load_robot
from service.stack.launch import LocalStack


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=60.0)
    args = ap.parse_args()
    robot = load_robot()
    home = np.asarray(robot.home.position)
    stack = LocalStack(Path(tempfile.mkdtemp(prefix="bench_service_")))
    try:
        # 1. reply latency
        lat = []
        for k in range(args.requests):
            y = 0.05 * np.sin(0.7 * k)
            target = (home + [0.01 * np.cos(1.3 * k), y, 0.01 * np.sin(0.4 * k)]).tolist()
            t0 = time.perf_counter()
            stack.client.move(target)
            lat.append(time.perf_counter() - t0)
        stack.client.stop()
        time.sleep(0.5)
        lat_ms = np.array(lat) * 1e3

        # 2. a long run of motions
        n_cmd0 = stack.count("cmd")
        late0 = (stack.latest("feedback") or {})["late_samples"]
        arrivals: list[float] = []
        pid = stack.procs["serve"].pid
        cpu0, wall0 = _cpu_seconds(pid), time.monotonic()
        k = 0
        while time.monotonic() - wall0 < args.duration:
            target = (home + [0.0, 0.12 * (-1) ** k, 0.02 * np.sin(k)]).tolist()
            r = stack.client.move(target, [0.0, 0.0, 0.04 * (-1) ** k])
            stack.client.wait(r["motion_id"], timeout=30)
            k += 1
        cpu1, wall1 = _cpu_seconds(pid), time.monotonic()
        msgs = stack.seen("cmd", n_cmd0)
        late = (stack.latest("feedback") or {})["late_samples"] - late0
        arrivals = [m["_received"] for m in msgs]
        samples = sum(len(m["samples"]) for m in msgs)
        lead = np.array([m["samples"][0]["t"] - m["_received"] for m in msgs]) * 1e3
        period = np.diff(arrivals) * 1e3
    finally:
        stack.close()

    print(f"{'what':<58} {'value':>12}  target")
    print(f"{'reply latency of accepted ptp requests, p50':<58} {np.median(lat_ms):>9.2f} ms")
    print(f"{'reply latency, p99 (' + str(args.requests) + ' requests)':<58} "
          f"{np.percentile(lat_ms, 99):>9.2f} ms  ≤ 20")  # fmt: skip
    print(f"{'reply latency, max':<58} {lat_ms.max():>9.2f} ms")
    print(f"{'run: motions / setpoint messages / setpoints':<58} {k:>4}/{len(msgs)}/{samples}")
    print(f"{'setpoints that reached the drives after their timestamp':<58} {late:>12d}  0")
    print(f"{'setpoint message period, median':<58} {statistics.median(period):>9.2f} ms")
    p99 = np.percentile(period, 99)
    jitter = f"{period.std():>5.2f}/{p99:.2f}/{period.max():.2f}"
    print(f"{'  jitter (std) / p99 / max':<58} {jitter} ms")
    print(f"{'lead of first setpoint over arrival, min / median':<58} {lead.min():>5.1f}/"
          f"{np.median(lead):.1f} ms")  # fmt: skip
    print(
        f"{'service CPU (one core = 100 %)':<58} {100 * (cpu1 - cpu0) / (wall1 - wall0):>10.1f} %"
    )


if __name__ == "__main__":
    main()
