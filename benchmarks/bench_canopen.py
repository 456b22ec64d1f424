"""The CANopen master's numbers: bus load, SYNC jitter, CPU, tracking.

Run: ``python -m benchmarks.bench_canopen [--seconds 20] [--slow-host PATH]
[--tracking]``. It reports

- bus load: the frames and bits per cycle counted on the bus (the simulated devices log
  every frame; a second of cycles on the simulated clock after bring-up, heartbeats
  included) for the ``basic`` (default) and ``extended`` (full) PDO sets at 2, 4 and
  8 ms, as a share of the bit rate: nominal CAN 2.0A frame length (47 + 8 n bits) and
  with worst-case bit stuffing (one stuff bit per 4 bits of the 34 + 8 n stuffed ones);
- SYNC period jitter on the wall clock, |SYNC-to-SYNC time − period| p50 / p99 / max,
  of the master's cycle thread (absolute instants, SCHED_FIFO where allowed) against a
  baseline in the same process: the same cycle driven by a plain thread that sleeps a
  period after each cycle (the first cut); with ``--slow-host PATH`` the same again
  under ``PATH --cpus 1.0`` (a core's worth of CPU, random 20-120 ms freezes);
- CPU of the master (its cycle thread and python-can's receiving thread) and of the
  simulated devices (their thread: frames and the plant), % of one core, from /proc;
- with ``--tracking``: the demo's motions on the wall clock through the bus against the
  same through ``prrs sim``: max following error and final pose error per motion.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from control import load_robot
from control.robot import Robot
from service.drives.canopen.bringup import BringUp
from service.drives.canopen.config import DrivesConfig, load_drives_config
from service.drives.canopen.device import SimulatedDrive
from service.drives.canopen.lockstep_link import LockstepLink
from service.drives.canopen.master import Cia402Master
from service.drives.canopen.master_bus import MasterBus, from_a_drive
from service.drives.canopen.rack import DeviceRack
from service.drives.canopen.setpoint_inbox import SetpointInbox
from service.drives.canopen.wall_cycle import CycleTimes, WallCycle
from service.drives.cia402.cycle import CycleTiming

PERIODS = (0.002, 0.004, 0.008)
TICK = os.sysconf("SC_CLK_TCK")


def frame_bits(n: int) -> tuple[int, int]:
    """(nominal, worst case stuffed) bits of a CAN 2.0A data frame of ``n`` bytes, the
    3-bit interframe space included: 47 + 8 n, plus one stuff bit per 4 of the 34 + 8 n
    bits from start of frame to the CRC (the worst case: 11110000... patterns)."""
    return 47 + 8 * n, 47 + 8 * n + (34 + 8 * n - 1) // 4


def _config(pdo_set: str, period: float, channel: str) -> DrivesConfig:
    cfg = load_drives_config().with_channel("virtual", channel)
    return DrivesConfig(**{**cfg.__dict__, "pdo_set": pdo_set,
                           "timing": CycleTiming(period=period)})  # fmt: skip


def _devices(cfg: DrivesConfig) -> list[SimulatedDrive]:
    return [SimulatedDrive(e.node_id, e.scaling, serial=1 + e.node_id) for e in cfg.drives]


def bus_load(robot: Robot, pdo_set: str, period: float, seconds: float = 1.0) -> dict[str, Any]:
    """Frames and bits per cycle as the devices saw them on the bus (simulated clock)."""
    cfg = _config(pdo_set, period, f"bench-load-{pdo_set}-{period}-{os.getpid()}")
    link = LockstepLink()
    rack = DeviceRack(robot, _devices(cfg), cfg.channel, link=link)
    rack.start()
    bus = MasterBus(cfg)
    try:
        reports = BringUp(bus, cfg, robot).run()
        m = Cia402Master(bus, cfg, [r.position for r in reports], link=link)
        m.enable()
        q = np.array([e.scaling.metres(r.position) for e, r in zip(cfg.drives, reports,
                                                                     strict=True)])  # fmt: skip
        first = len(rack.frames)
        cycles = round(seconds / period)
        for _ in range(cycles):
            m.cycle(q, np.zeros(6))
        frames = rack.frames[first:]
    finally:
        bus.close()
        rack.close()
    nominal = sum(frame_bits(len(f.data))[0] for f in frames)
    worst = sum(frame_bits(len(f.data))[1] for f in frames)
    per_s = cycles * period
    return {
        "frames": len(frames) / cycles,
        "from_drives": sum(1 for f in frames if from_a_drive(f.can_id)) / cycles,
        "bits": nominal / cycles,
        "bits_worst": worst / cycles,
        "load": nominal / per_s / cfg.bitrate,
        "load_worst": worst / per_s / cfg.bitrate,
    }


def _thread_cpu() -> dict[str, float]:
    """CPU seconds of this process's threads, by name."""
    out: dict[str, float] = {}
    for t in threading.enumerate():
        if t.native_id is None:
            continue
        try:
            fields = Path(f"/proc/self/task/{t.native_id}/stat").read_text().rsplit(")", 1)[1]
        except OSError:
            continue
        f = fields.split()
        out[t.name] = out.get(t.name, 0.0) + (int(f[11]) + int(f[12])) / TICK
    return out


def _roles(cpu: dict[str, float]) -> dict[str, float]:
    master = sum(v for k, v in cpu.items() if k == "prrs-canopen-cycle"
                 or k.startswith("Notifier for bus"))  # fmt: skip
    return {"master": master, "devices": cpu.get("prrs-canopen-devices", 0.0)}


def _jitter(sent: list[float], period: float) -> dict[str, float]:
    x = np.abs(np.diff(np.asarray(sent)) - period)
    if not len(x):
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan"), "n": 0}
    p50, p99 = np.percentile(x, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(x.max()), "n": len(x)}


def wall_run(robot: Robot, seconds: float) -> dict[str, Any]:
    """SYNC jitter and CPU of the cycle thread, then of the baseline loop, in this
    process, the drives holding where they stand."""
    cfg = load_drives_config().with_channel("virtual", f"bench-wall-{os.getpid()}")
    rack = DeviceRack(robot, _devices(cfg), cfg.channel, clock=time.monotonic, log_frames=False)
    rack.start()
    bus = MasterBus(cfg)
    bus.realtime_receiver()
    out: dict[str, Any] = {}
    try:
        reports = BringUp(bus, cfg, robot).run()
        m = Cia402Master(bus, cfg, [r.position for r in reports])
        m.enable()
        q0 = np.array([e.scaling.metres(r.position) for e, r in zip(cfg.drives, reports,
                                                                      strict=True)])  # fmt: skip
        sent: list[float] = []

        def emit(fb: object, times: CycleTimes) -> None:
            sent.append(times.sent)

        cycle = WallCycle(m, SetpointInbox(cfg.timing), threading.Condition(), q0,
                          watchdog=0.02, max_lag=10.0, switches=lambda k, h: None,
                          heard_service=lambda: None, emit=emit)  # fmt: skip
        out["cycle"] = _measured(lambda: (cycle.start(), time.sleep(seconds), cycle.stop()),
                                 sent, cfg.timing.period)  # fmt: skip
        out["cycle"].update(cycle.counters.to_dict(), **m.counters())
        sent2: list[float] = []

        def naive() -> None:
            """The first cut: a plain thread that sleeps a period after each cycle."""
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                m.wall_cycle(q0, np.zeros(6), time.monotonic())
                sent2.append(m.sync_sent_at)
                time.sleep(cfg.timing.period)

        def run_naive() -> None:
            th = threading.Thread(target=naive, name="prrs-canopen-cycle")
            th.start()
            th.join()

        out["baseline"] = _measured(run_naive, sent2, cfg.timing.period)
    finally:
        bus.close()
        rack.close()
    return out


def _measured(run: Callable[[], object], sent: list[float], period: float) -> dict[str, Any]:
    a, t0 = _thread_cpu(), time.monotonic()
    b_roles: dict[str, float] = {}

    def sample() -> None:  # the threads' CPU just before they end
        nonlocal b_roles
        b_roles = _roles(_thread_cpu())

    run_with = threading.Thread(target=run)
    run_with.start()
    while run_with.is_alive():
        sample()
        run_with.join(0.5)
    wall = time.monotonic() - t0
    a_roles = _roles(a)
    cpu = {k: (b_roles.get(k, 0.0) - a_roles.get(k, 0.0)) / wall for k in a_roles}
    return {"jitter": _jitter(sent, period), "cpu": cpu, "syncs": len(sent)}


def tracking(robot: Robot) -> dict[str, list[tuple[str, float, float, str]]]:
    """The demo's motions on the wall clock through each drive node: (name, max
    following error [m], final position error [m], how it ended)."""
    from service.stack.demo import run_demo

    out = {}
    for drives in ("sim", "canopen"):
        with tempfile.TemporaryDirectory(prefix=f"bench_canopen_{drives}_") as tmp:
            run = run_demo(robot, Path(tmp), clock="wall", drives=drives)
        out[drives] = [(r.name, r.max_following_error, r.final_position_error, r.ended)
                       for r in run.results]  # fmt: skip
    return out


def _load() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def _print_wall(title: str, res: dict[str, Any]) -> None:
    c, b = res["cycle"], res["baseline"]
    print(f"\nSYNC period jitter on the wall clock, {title} (|SYNC-to-SYNC − 4 ms|):")
    print(f"{'':<34}{'p50 ms':>8}{'p99 ms':>8}{'max ms':>8}{'SYNCs':>7}{'master %':>10}"
          f"{'devices %':>10}")  # fmt: skip
    for name, r in (("cycle thread (absolute instants)", c), ("baseline: sleep a period", b)):
        j, cpu = r["jitter"], r["cpu"]
        print(f"{name:<34}{j['p50'] * 1e3:>8.3f}{j['p99'] * 1e3:>8.2f}{j['max'] * 1e3:>8.1f}"
              f"{j['n']:>7}{cpu['master'] * 100:>10.1f}{cpu['devices'] * 100:>10.1f}")  # fmt: skip
    ratio = {k: c["jitter"][k] / b["jitter"][k] if b["jitter"][k] else float("nan")
             for k in ("p50", "p99", "max")}  # fmt: skip
    print(f"ratio cycle / baseline: p50 {ratio['p50']:.2f}, p99 {ratio['p99']:.2f}, "
          f"max {ratio['max']:.2f}")  # fmt: skip
    print(f"cycle thread: host stalls {c['host_stalls']} (longest "
          f"{c['host_stall_longest'] * 1e3:.0f} ms), late SYNCs {c['late_syncs']}, TPDOs lost "
          f"{c['lost_frames']} (late {c['late_frames']}), lag longest {c['lag_longest'] * 1e3:.0f}"
          " ms")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="of each wall-clock run")
    ap.add_argument("--slow-host", metavar="PATH",
                    help="the slow-host harness: the wall-clock runs again under it")  # fmt: skip
    ap.add_argument("--tracking", action="store_true", help="the demo through both nodes")
    ap.add_argument("--wall-only", action="store_true", help=argparse.SUPPRESS)  # its child
    args = ap.parse_args()
    robot = load_robot()
    if args.wall_only:
        print(json.dumps(wall_run(robot, args.seconds)))
        return
    print(f"load average at the start: {_load()}")
    print("\nbus load at 1 Mbit/s, six drives, counted on the bus over 1 s of cycles:")
    print(f"{'PDO set':<10}{'period':>8}{'frames':>8}{'bits':>8}{'bits stuffed':>14}"
          f"{'load':>8}{'worst':>8}")  # fmt: skip
    for pdo_set in ("basic", "extended"):
        for period in PERIODS:
            r = bus_load(robot, pdo_set, period)
            print(f"{pdo_set:<10}{period * 1e3:>6.0f}ms{r['frames']:>8.2f}{r['bits']:>8.0f}"
                  f"{r['bits_worst']:>14.0f}{r['load'] * 100:>7.1f}%"
                  f"{r['load_worst'] * 100:>7.1f}%")  # fmt: skip
    _print_wall(f"plain, load {_load()}", wall_run(robot, args.seconds))
    if args.slow_host:
        cmd = [args.slow_host, "--cpus", "1.0", "--", sys.executable, "-m",
               "benchmarks.bench_canopen", "--wall-only", "--seconds",
               str(args.seconds)]  # fmt: skip
        done = subprocess.run(cmd, capture_output=True, text=True, check=True)
        line = [x for x in done.stdout.splitlines() if x.startswith("{")][-1]
        tail = done.stderr.strip().splitlines()[-1:]
        _print_wall(f"under slow-host --cpus 1.0, load {_load()}", json.loads(line))
        print(" ".join(tail))
    if args.tracking:
        res = tracking(robot)
        print(
            "\ntracking on the wall clock, the demo's motions (µm): max following error, "
            "final position error"
        )
        print(f"{'motion':<32}{'prrs sim':>18}{'canopen':>18}{'ratio':>8}")
        for (name, fs, ps, es), (_n, fc, pc, ec) in zip(res["sim"], res["canopen"], strict=False):
            print(f"{name:<32}{fs * 1e6:>9.1f}{ps * 1e6:>9.1f}{fc * 1e6:>9.1f}{pc * 1e6:>9.1f}"
                  f"{fc / fs if fs else float('nan'):>8.2f}  {es}/{ec}")  # fmt: skip
    print(f"\nload average at the end: {_load()}")


if __name__ == "__main__":
    main()
