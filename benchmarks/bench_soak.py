"""Soak benchmark on the wall clock: the real processes (``prrs serve --rerun-save``, ``prrs
sim`` or with ``--drives canopen`` ``prrs canopen --simulate``, the CiA 402 master and its
simulated drives) move back and forth for ``--minutes`` while ``--clients`` clients query
status and check. Run: ``python -m benchmarks.bench_soak --minutes M [--clients 50]
[--drives canopen]``, plain and on a slow, noisy host (a fraction of a core with random
20-120 ms freezes of the whole process group, as shared 2-vCPU VMs do).

It reports, against the real-time budgets on a 2-vCPU machine:

- CPU per process (from /proc, % of one core): the service at idle hold (≤ 5 %) and while
  streaming (≤ 20 %), the simulated drives (≤ 30 %), the diagnostics writer (≤ 5 %), and
  the planner processes;
- drive brakes (target 0), setpoints late at the drives: by host stalls and by the service;
- how every motion ended, and its final error (target: all ``motion_finished`` within
  0.1 mm);
- reply latency p50 / p99 of status and of check queries;
- the request-to-effect latency of stops and retargets: from the client's query to the
  moment the drives play the first sample of the batch that superseded their buffer;
- resident memory of each process at the start and at the end of the motion phase
  (target: ≤ 20 MB growth over 10 minutes);
- with ``--drives canopen``: the faults by kind (each one reset, and whether the next
  motion then finished), SYNC period jitter p50 / p99 / max, late SYNCs, lost and late
  TPDOs and how many of them a host stall explains, the cycle thread's host stalls and
  the longest lag they caused.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from benchmarks.clients import start_clients
from benchmarks.proc import tree
from control import load_robot
from service.network import make_config
from service.protocol import decode
from service.stack.launch import LocalStack

ROBOT = load_robot()
HOME = np.asarray(ROBOT.home.position)
BUDGET = {"service": 0.05, "service (streaming)": 0.20, "drives": 0.30, "writer": 0.05}


def _proc_stat(pid: int) -> tuple[float, int] | None:
    """(CPU seconds, resident bytes) of one process."""
    import os

    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        rss = int(Path(f"/proc/{pid}/statm").read_text().split()[1])
    except (OSError, IndexError, ValueError):
        return None
    tick, page = os.sysconf("SC_CLK_TCK"), os.sysconf("SC_PAGE_SIZE")
    return (int(fields[11]) + int(fields[12])) / tick, rss * page


def _role(pid: int) -> str:
    """What a process of the stack is, from its command line."""
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return "?"
    if " -c " in cmd and "--nice" in cmd:  # before "serve": its program text names it
        return "writer"
    if " serve " in cmd:
        return "service"
    if " sim " in cmd or " canopen " in cmd:
        return "drives"
    if "resource_tracker" in cmd:
        return "resource tracker"
    if "multiprocessing" in cmd:
        return "planners"
    return "other"


def snapshot(roots: list[int]) -> dict[str, tuple[float, int]]:
    """CPU seconds and resident bytes per role, summed over the processes of that role."""
    out: dict[str, tuple[float, int]] = {}
    for root in roots:
        for pid in tree(root):
            st = _proc_stat(pid)
            if st is None:
                continue
            role = _role(pid)
            cpu, rss = out.get(role, (0.0, 0))
            out[role] = (cpu + st[0], rss + st[1])
    return out


@dataclass
class Soak:
    motions: list[tuple[str, float | None]] = field(default_factory=list)  # event, error
    latency: dict[str, list[float]] = field(default_factory=lambda: {"status": [], "check": []})
    failures: list[str] = field(default_factory=list)  # no reply, or an internal error
    refused: dict[str, int] = field(default_factory=dict)  # error replies by code
    busy: int = 0
    resets: list[tuple[str, bool]] = field(default_factory=list)  # (fault, re-enabled)
    rss: list[tuple[float, dict[str, int]]] = field(default_factory=list)  # (s, role → B)
    effect: dict[str, list[float]] = field(default_factory=lambda: {"stop": [], "retarget": []})


class Watch:
    """The drives' feedback (their counts of brakes and late setpoints, the batches that
    superseded their buffer) and the events, as a subscriber that joined the stack."""

    def __init__(self, stack: LocalStack) -> None:
        self.session = zenoh.open(make_config(connect=[stack.endpoint, stack.sim_endpoint]))
        self.lock = threading.Lock()
        self.last: dict[str, Any] = {}
        self.events: list[dict[str, Any]] = []
        self.supersessions: list[tuple[float, float]] = []  # (first t, arrived) at the drives
        self.braked_times = 0  # the feedback turned braked (any cause)
        self._subs = [
            self.session.declare_subscriber(stack.keys["feedback"], self._on_feedback),
            self.session.declare_subscriber(stack.keys["events"], self._on_event),
        ]

    def _on_feedback(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes())
        with self.lock:
            sup = msg.get("superseded")
            if sup is not None and (not self.supersessions or self.supersessions[-1] != tuple(sup)):
                self.supersessions.append(tuple(sup))
            if msg.get("braked") and not self.last.get("braked", False):
                self.braked_times += 1
            self.last = msg

    def _on_event(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.events.append(json.loads(sample.payload.to_bytes()))

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()


def _move(stack: LocalStack, k: int) -> dict[str, Any]:
    y = 0.08 * (-1) ** k
    position = (HOME + [0.02 * np.sin(0.3 * k), y, 0.0]).tolist()
    return stack.client.move(position, rpy=[0.0, 0.0, 0.05 * (-1) ** k])


def _clients(
    stack: LocalStack, n: int, res: Soak, until: float
) -> tuple[list[threading.Thread], list[zenoh.Session]]:
    def on_reply(
        i: int, k: int, name: str, got: int, msg: dict[str, Any] | None, dt: float
    ) -> None:
        if msg is None:
            res.failures.append(f"client {i} {name}: {got} replies")
        elif not msg.get("ok"):
            err = msg["error"]
            if err.get("details", {}).get("status") == "busy":
                res.busy += 1
            elif err["code"] == "internal":
                res.failures.append(f"client {i} {name}: {err}")
            else:  # a valid answer (e.g. unreachable from where the robot is)
                res.refused[err["code"]] = res.refused.get(err["code"], 0) + 1
                res.latency[name].append(dt)
        else:
            res.latency[name].append(dt)

    more = lambda k: time.monotonic() < until  # noqa: E731
    return start_clients(stack, n, ("status", "check"), more, on_reply, HOME)


def _effect_latency(stack: LocalStack, watch: Watch, res: Soak, repeats: int) -> None:
    """Stops and retargets mid-motion: client query → first superseding sample played.

    Every round starts a move to the other side (its target alternates ±80 mm in y), so
    the stop or the retarget 0.3 s later meets a moving robot; a round whose move had
    already ended (it was not replaced) is a failure, not a figure."""
    stack.client.wait(_move(stack, 0)["motion_id"], timeout=10)  # to one side first
    j = 1
    for k in range(repeats):
        for what in ("stop", "retarget"):
            r = _move(stack, j)
            j += 1
            time.sleep(0.3 + 0.01 * (k % 7))
            with watch.lock:
                seen = len(watch.supersessions)
            t0 = time.monotonic()
            if what == "stop":
                stack.client.stop()
            else:
                _move(stack, j)
                j += 1
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                with watch.lock:
                    new = watch.supersessions[seen:]
                if new:
                    first, arrived = new[0]
                    effect = max(first, arrived) - t0
                    break
                time.sleep(0.005)
            else:
                effect = None
                res.failures.append(f"{what} {k}: the drives saw no superseding batch")
            try:
                ended = stack.client.wait(r["motion_id"], timeout=10)
            except Exception as exc:
                with watch.lock:
                    mine = [e["event"] for e in watch.events if e["motion_id"] == r["motion_id"]]
                res.failures.append(f"{what} {k}: {exc}; its events: {mine}")
            else:
                if ended["event"] != "motion_replaced":
                    res.failures.append(f"{what} {k}: the move was not moving ({ended['event']})")
                elif effect is not None:
                    res.effect[what].append(effect)
            time.sleep(0.1)
            try:  # the retarget's own motion: let it end before the next round
                while stack.client.status().get("motion_id") is not None:
                    time.sleep(0.05)
            except Exception:
                pass


def _reset_fault(stack: LocalStack, watch: Watch, res: Soak) -> None:
    """After a motion that did not finish: the fault the service has latched (its kind
    from the latest fault event), then its reset, and whether the drives came off their
    brakes within 2 s of it."""
    try:
        if not stack.client.status().get("fault"):
            return
        time.sleep(0.5)  # the stop and the brake first
        with watch.lock:
            last = next((e for e in reversed(watch.events) if e.get("event") == "fault"), {})
        detail = last.get("detail", {})
        kind = detail.get("drive_fault", {}).get("kind") or detail.get("code", "?")
        stack.client.reset()
        deadline, enabled = time.monotonic() + 2.0, False
        while time.monotonic() < deadline and not enabled:  # the drives enabled again
            time.sleep(0.02)
            with watch.lock:
                enabled = not watch.last.get("braked", True)
        res.resets.append((kind, enabled))
    except Exception as exc:
        res.failures.append(f"reset: {exc}")


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(xs, q)) * 1e3 if xs else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=1.0, help="of back-and-forth motion")
    ap.add_argument("--clients", type=int, default=0)
    ap.add_argument("--idle", type=float, default=15.0, help="[s] of idle hold measured first")
    ap.add_argument("--effects", type=int, default=10, help="stops and retargets timed")
    ap.add_argument("--serve-arg", action="append", default=[], help="passed to prrs serve")
    ap.add_argument("--drives", choices=("sim", "canopen"), default="sim",
                    help="canopen: the CiA 402 master and its simulated drives")  # fmt: skip
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_soak_"))
    rrd = tmp / "soak.rrd"
    stack = LocalStack(tmp, serve_args=("--rerun-save", str(rrd), *args.serve_arg), record=False,
                       drives=args.drives)  # fmt: skip
    watch = Watch(stack)
    roots = [stack.procs["serve"].pid, stack.procs["sim"].pid]
    res = Soak()
    try:
        time.sleep(2.0)  # the writer imports rerun: not idle cost
        a = snapshot(roots), time.monotonic()
        time.sleep(args.idle)
        b = snapshot(roots), time.monotonic()
        idle = {r: (b[0][r][0] - a[0].get(r, (0.0, 0))[0]) / (b[1] - a[1]) for r in b[0]}
        with watch.lock:
            late0 = (watch.last.get("late_samples", 0), watch.last.get("late_in_host_stalls", 0))
        until = time.monotonic() + 60.0 * args.minutes
        clients, sessions = _clients(stack, args.clients, res, until)
        c = snapshot(roots), time.monotonic()
        k, next_rss = 0, 0.0
        while time.monotonic() < until:
            if time.monotonic() >= next_rss:  # resident memory over the run, by role
                snap = snapshot(roots)
                res.rss.append((time.monotonic() - c[1], {r: v[1] for r, v in snap.items()}))
                next_rss = time.monotonic() + 30.0
            try:
                r = _move(stack, k)
                end = stack.client.wait(r["motion_id"], timeout=60)
                err = end.get("detail", {}).get("position_error")
                res.motions.append((end["event"], err))
            except Exception as exc:  # fault_active after a fault: reset, go on
                res.motions.append((getattr(exc, "code", type(exc).__name__), None))
                time.sleep(0.5)
            if res.motions[-1][0] != "motion_finished":
                _reset_fault(stack, watch, res)
            k += 1
        d = snapshot(roots), time.monotonic()
        moving = {r: (d[0][r][0] - c[0].get(r, (0.0, 0))[0]) / (d[1] - c[1]) for r in d[0]}
        for t in clients:
            t.join()
        for sess in sessions:
            sess.close()
        time.sleep(0.2)
        with watch.lock:
            fb = dict(watch.last)
        late = fb.get("late_samples", 0) - late0[0]
        by_host = fb.get("late_in_host_stalls", 0) - late0[1]
        try:
            _effect_latency(stack, watch, res, args.effects)
        except Exception as exc:  # the table still prints
            res.failures.append(f"effect latency: {exc}")
    finally:
        watch.close()
        stack.close()
    rrd.unlink(missing_ok=True)

    wall = 60.0 * args.minutes
    print(f"\nsoak: {args.minutes:g} min of motion, {args.clients} clients, idle {args.idle:g} s, "
          f"drives {args.drives}; load average at the end {_load()}")  # fmt: skip
    print(f"{'process':<18}{'idle %':>8}{'moving %':>10}{'budget %':>10}"
          f"{'RSS start MB':>14}{'RSS end MB':>12}{'growth MB':>11}")  # fmt: skip
    for role in sorted(d[0]):
        budget = BUDGET.get(role)
        if role == "service":
            budget_s = f"{BUDGET['service'] * 100:.0f}/{BUDGET['service (streaming)'] * 100:.0f}"
        else:
            budget_s = "-" if budget is None else f"{budget * 100:.0f}"
        r0, r1 = c[0].get(role, (0.0, 0))[1], d[0][role][1]
        cpu_idle, cpu_moving = idle.get(role, float("nan")) * 100, moving[role] * 100
        print(f"{role:<18}{cpu_idle:>8.1f}{cpu_moving:>10.1f}{budget_s:>10}"
              f"{r0 / 1e6:>14.1f}{r1 / 1e6:>12.1f}{(r1 - r0) / 1e6:>11.1f}")  # fmt: skip
    half = [(t, m) for t, m in res.rss if t >= wall / 2]
    if len(half) >= 2:  # the second half's slope: start-up growth (caches, arenas) excluded
        (t0, m0), (t1, m1) = half[0], half[-1]
        slope = {r: (m1.get(r, 0) - m0.get(r, 0)) / (t1 - t0) * 600 / 1e6 for r in m1}
        print(
            "RSS growth per 10 min over the second half: "
            + ", ".join(f"{r} {v:+.1f} MB" for r, v in sorted(slope.items()))
        )
    print(
        "RSS over the run (s: service MB): "
        + ", ".join(f"{t:.0f}: {m.get('service', 0) / 1e6:.0f}" for t, m in res.rss)
    )
    ends = [e for e, _ in res.motions]
    errs = [e for ev, e in res.motions if ev == "motion_finished" and e is not None]
    within = sum(1 for e in errs if e <= 1e-4)
    print(f"motions: {len(ends)}; finished {ends.count('motion_finished')}, within 0.1 mm "
          f"{within}; others {sorted(set(ends) - {'motion_finished'})}")  # fmt: skip
    if errs:
        print(f"final position error: median {statistics.median(errs) * 1e6:.1f} µm, "
              f"max {max(errs) * 1e6:.1f} µm")  # fmt: skip
    longest = fb.get("host_stall_longest", 0) * 1e3
    print(f"drive brakes: {fb.get('brakes', 0)} (target 0); late setpoints at the drives: "
          f"{late}, of them {by_host} by host stalls, {late - by_host} by the service; host "
          f"stalls seen {fb.get('host_stalls', 0)}, longest {longest:.0f} ms")  # fmt: skip
    for name, xs in res.latency.items():
        print(f"{name} replies: {len(xs)}, p50 {_pct(xs, 50):.1f} ms, p99 {_pct(xs, 99):.1f} ms")
    print(
        f"checks refused busy: {res.busy}; other error replies (valid answers): "
        f"{res.refused}; failures (no reply, internal): {len(res.failures)}"
    )
    for name, xs in res.effect.items():
        print(f"{name} request-to-effect: {len(xs)}, p50 {_pct(xs, 50):.1f} ms, "
              f"p99 {_pct(xs, 99):.1f} ms, max {_pct(xs, 100):.1f} ms")  # fmt: skip
    if args.drives == "canopen":
        _canopen_table(fb, watch.braked_times, res)
    for f in res.failures[:5]:
        print(f"  failure: {f}")


def _load() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "?"


def _canopen_table(fb: dict[str, Any], braked: int, res: Soak) -> None:
    """The CANopen master's counts (its latest feedback) as the README's table has them."""
    faults = fb.get("faults", {})
    print("CANopen master, whole run (start-up included):")
    print(f"{'fault kind':<16}{'count':>7}   (the service's resets of it; drives enabled again)")
    for kind in ("sync_late", "heartbeat_lost", "tpdo_lost", "drive_fault", "underrun"):
        after = [ok for k, ok in res.resets if k == kind]
        print(f"{kind:<16}{faults.get(kind, 0):>7}   resets {len(after)}, "
              f"re-enabled {sum(after)}")  # fmt: skip
    others = {k: v for k, v in faults.items() if v and k not in
              ("sync_late", "heartbeat_lost", "tpdo_lost", "drive_fault", "underrun")}  # fmt: skip
    if others:
        print(f"other faults of the master: {others}")
    service_own = sorted({k for k, _ok in res.resets} - set(faults))
    for kind in service_own:  # faults the service found itself (following error, ...)
        after = [ok for k, ok in res.resets if k == kind]
        print(f"the service's {kind}: resets {len(after)}, re-enabled {sum(after)}")
    jit = {k: v * 1e3 if k != "n" else v for k, v in (fb.get("sync_jitter") or {}).items()}
    print(f"SYNC period jitter: p50 {jit.get('p50', 0):.2f} ms, p99 {jit.get('p99', 0):.2f} ms, "
          f"max {jit.get('max', 0):.1f} ms over {jit.get('n', 0)} SYNCs")  # fmt: skip
    print(f"late SYNCs {fb.get('late_syncs', 0)} (host stalls explain "
          f"{fb.get('late_syncs_in_host_stalls', 0)}); TPDOs lost {fb.get('lost_frames', 0)} "
          f"(host stalls explain {fb.get('lost_frames_in_host_stalls', 0)}), of them late "
          f"{fb.get('late_frames', 0)}; heartbeats lost {fb.get('heartbeat_lost', 0)}")  # fmt: skip
    print(f"host stalls seen by the cycle thread {fb.get('host_stalls', 0)}, longest "
          f"{fb.get('host_stall_longest', 0) * 1e3:.0f} ms (the witness: "
          f"{fb.get('witness_stalls', 0)}, longest {fb.get('witness_stall_longest', 0) * 1e3:.0f} "
          f"ms); lag longest {fb.get('lag_longest', 0) * 1e3:.0f} ms, dropped at rest "
          f"{fb.get('lag_dropped', 0)} times; the feedback turned braked {braked} "
          "times")  # fmt: skip


if __name__ == "__main__":
    main()
