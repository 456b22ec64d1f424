"""Benchmark: servo mode following a stream of targets, on the simulated and the wall clock.

Cases (the stream: a 1 Hz ±20 mm sine in y with a 0.5 Hz ±3° yaw, unless said):

- ``sine@HZ`` at 100, 250 and 1000 Hz: the lag d that minimises the RMS of the commanded
  position against the target sent d earlier, and that RMS (after the first second: the
  command starts at rest, the sine at full speed); the message-to-effect latency p50 /
  p99: from a message's sending to the first sample of the first batch that carries its
  ``servo_seq`` (or a later one);
- ``step``: a 30 mm step in y streamed at 250 Hz: the time to settle within the goal
  tolerance, against the duration ``check`` gives for the same ptp from rest (ratio);
- ``jitter``: the 250 Hz sine, each message delayed by up to 20 ms, 10 % lost;
- ``soft``: the 250 Hz sine through a soft-limit box of ±10 mm in y;
- on the wall clock, the CPU of the service process (and its planners) at 1 kHz.

Every case also reports the worst ratio of a commanded slider speed or acceleration to its
limit, whether a commanded pose left the soft box, and any fault (the guard) or brake of
the drives. The simulated clock's numbers are exact; the wall clock's depend on the host:
run it when ``uptime`` is lowest, and on a slowed host too (half a core with random
freezes: docs/clocks.md says what ``slow-host`` is).

Run: ``python -m benchmarks.bench_servo --clock sim`` (and ``--clock wall``).
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.proc import usage
from control import load_robot
from service.stack.servo_stream import commanded_poses, tracking_lag

ROBOT = load_robot()
HOME = np.array(ROBOT.home.position)
BOX_Y = 0.010  # [m] the soft box's half width in y


@dataclass
class Case:
    name: str
    times: np.ndarray  # [s] from the stream's start
    poses: np.ndarray  # (N, 6)
    jitter: float = 0.0
    drop: float = 0.0
    soft: bool = False


def sine(rate: float, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, seconds, 1.0 / rate)
    poses = np.zeros((len(t), 6))
    poses[:, :3] = HOME
    poses[:, 1] += 0.02 * np.sin(2 * np.pi * t)
    poses[:, 5] = math.radians(3) * np.sin(np.pi * t)
    return t, poses


def cases(seconds: float) -> list[Case]:
    out = [Case(f"sine@{hz:g}", *sine(hz, seconds)) for hz in (100.0, 250.0, 1000.0)]
    t = np.arange(0.0, 1.0, 1 / 250)
    step = np.tile([*HOME, 0.0, 0.0, 0.0], (len(t), 1))
    step[:, 1] += 0.030
    out.append(Case("step", t, step))
    out.append(Case("jitter", *sine(250.0, seconds), jitter=0.020, drop=0.10))
    out.append(Case("soft", *sine(250.0, seconds), soft=True))
    return out


def analyse(
    case: Case,
    stream: dict[str, np.ndarray],
    cmds: list[dict[str, Any]],
    sent: dict[int, float],
    t0: float,
    soft: list[float] | None,
) -> dict[str, Any]:
    """The case's numbers from the setpoints played (``stream``), the batches (``cmds``),
    the send times of the messages (``sent``: seq → clock) and the stream's start ``t0``."""
    t = stream["t"]
    k = (t >= t0) & (t <= t0 + case.times[-1] + 1.0)
    x = commanded_poses(ROBOT, stream["q"][k])
    tk = t[k] - t0
    sl = ROBOT.limits.slider
    out: dict[str, Any] = {
        "speed_ratio": float(np.abs(stream["qd"][k]).max() / sl.velocity),
        "accel_ratio": float(np.abs(stream["qdd"][k]).max() / sl.acceleration),
    }
    if case.name != "step":
        steady = tk >= 1.0
        lag, rms = tracking_lag(tk[steady], x[steady], case.times, case.poses)
        out |= {"lag_ms": lag * 1e3, "rms_mm": rms * 1e3}
    else:
        goal = ROBOT_GOAL_TOLERANCE
        err = np.linalg.norm(x[:, :3] - case.poses[-1, :3], axis=1)
        outside = np.flatnonzero(err > goal)
        out["settle_s"] = float(tk[outside[-1] + 1]) if len(outside) else 0.0
    firsts: dict[int, float] = {}
    for m in cmds:
        s = m.get("servo_seq")
        if isinstance(s, int) and s not in firsts:
            firsts[s] = float(m["samples"][0]["t"])
    answered = sorted(firsts)
    lat = []
    for seq, at in sent.items():  # the first batch answering it or a later message
        later = [firsts[s] for s in answered if s >= seq]
        if later:
            lat.append(min(later) - at)
    if lat:
        out |= {"latency_p50_ms": float(np.percentile(lat, 50) * 1e3),
                "latency_p99_ms": float(np.percentile(lat, 99) * 1e3)}  # fmt: skip
    if soft is not None:
        out["left_box_mm"] = float(max(0.0, (x[:, 1].max() - soft[1]) * 1e3))
    return out


ROBOT_GOAL_TOLERANCE = 1e-4  # [m] overwritten from the service's config


def run_sim(args: argparse.Namespace) -> list[tuple[str, dict[str, Any]]]:
    from service.stack.runner import SimRun

    rows = []
    with SimRun(Path(tempfile.mkdtemp(prefix="bench_servo_")), record=True) as run:
        global ROBOT_GOAL_TOLERANCE
        ROBOT_GOAL_TOLERANCE = float(run.client.config()["goal_tolerance"])
        for case in cases(args.seconds):
            if args.only and case.name not in args.only:
                continue
            run.reset_world()
            run.advance(0.05)
            box = _box(run, case)
            before = run.stack.count("cmd")
            t0 = run.t
            began = time.monotonic()
            run.servo_stream(case.times.tolist(), case.poses.tolist(), start={"timeout": 0.1},
                             jitter=case.jitter, drop=case.drop, seed=11)  # fmt: skip
            run.advance(0.5)
            wall = time.monotonic() - began
            # sim: a message is sent at its t and arrives (jitter aside) then
            sent = {i: t0 + float(case.times[i]) for i in range(len(case.times))}
            res = analyse(case, run.stack.stream(), run.stack.seen("cmd", before), sent, t0, box)
            res |= _faults(run.client.status(), run.new_events()) | {"wall_s": wall}
            if case.name == "step":
                res["ptp_s"] = _ptp_duration(run)
                res["settle_ratio"] = res["settle_s"] / res["ptp_s"]
            if box is not None:
                run.client.clear_soft_limits()
            rows.append((case.name, res))
            print(case.name, json.dumps(res), flush=True)
    return rows


def run_wall(args: argparse.Namespace) -> list[tuple[str, dict[str, Any]]]:
    from service.stack.launch import LocalStack

    rows = []
    stack = LocalStack(Path(tempfile.mkdtemp(prefix="bench_servo_wall_")), record=True)
    try:
        global ROBOT_GOAL_TOLERANCE
        ROBOT_GOAL_TOLERANCE = float(stack.client.config()["goal_tolerance"])
        serve = stack.procs["serve"].pid
        rng = np.random.default_rng(11)
        for case in cases(args.seconds):
            if args.only and case.name not in args.only:
                continue
            time.sleep(0.5)
            box = _box(stack, case)
            before = stack.count("cmd")
            events_before = len(stack.client.events())
            cpu0, w0 = usage(serve).cpu, time.monotonic()
            sent: dict[int, float] = {}
            with stack.client.servo(timeout=0.1) as servo:
                t0 = time.monotonic() + 0.05
                delay = rng.uniform(0, case.jitter, len(case.times)) if case.jitter else None
                lost = rng.random(len(case.times)) < case.drop
                order = np.argsort(case.times + (0 if delay is None else delay), kind="stable")
                for i in order:
                    due = t0 + case.times[i] + (0 if delay is None else delay[i])
                    wait = due - time.monotonic()
                    if wait > 0:
                        time.sleep(wait)
                    if lost[i]:
                        continue
                    p = case.poses[i]
                    servo.seq = int(i)  # seq = sending order, so an overtaken one is stale
                    seq = servo.send({"position": p[:3].tolist(), "rpy": p[3:].tolist()},
                                     t=float(t0 + case.times[i]))  # fmt: skip
                    sent[seq] = time.monotonic()
                time.sleep(0.5)
            cpu = (usage(serve).cpu - cpu0) / (time.monotonic() - w0)
            time.sleep(0.5)
            res = analyse(case, stack.stream(), stack.seen("cmd", before), sent, t0, box)
            res |= _faults(stack.client.status(), stack.client.events()[events_before:])
            res["service_cpu"] = cpu
            if case.name == "step":
                res["ptp_s"] = _ptp_duration(stack)
                res["settle_ratio"] = res["settle_s"] / res["ptp_s"]
            if box is not None:
                stack.client.clear_soft_limits()
            if res["fault"]:
                stack.client.reset()
            rows.append((case.name, res))
            print(case.name, json.dumps(res), flush=True)
    finally:
        stack.close()
    return rows


def _box(run: Any, case: Case) -> list[float] | None:
    if not case.soft:
        return None
    low = [*(HOME - [0.05, BOX_Y, 0.05]), -0.2, -0.2, -0.2]
    high = [*(HOME + [0.05, BOX_Y, 0.05]), 0.2, 0.2, 0.2]
    run.client.set_soft_limits(low, high)
    return [low[1], high[1]]


def _faults(status: dict[str, Any], events: list[dict[str, Any]]) -> dict[str, Any]:
    faults = [e["detail"].get("code") for e in events if e["event"] == "fault"]
    braked = [e for e in events if e["event"] == "stopped" and e["detail"].get("brake")]
    return {"fault": faults or None, "braked": bool(braked) or bool(status.get("brake"))}


def _ptp_duration(run: Any) -> float:
    """The duration ``check`` gives for the same 30 mm ptp from rest at home (planned here
    as the service's planner plans it: a check starts where the robot is)."""
    from planner.plan import plan
    from planner.request import parse_request
    from planner.trajectory import PlatformState

    target = (HOME + [0, 0.030, 0]).tolist()
    req = parse_request({"kind": "ptp", "target": {"position": target}})
    return float(plan(ROBOT, req, PlatformState.at_rest(ROBOT.home)).duration)


def table(rows: list[tuple[str, dict[str, Any]]]) -> str:
    cols = ("lag_ms", "rms_mm", "latency_p50_ms", "latency_p99_ms", "settle_ratio",
            "speed_ratio", "accel_ratio", "left_box_mm", "service_cpu", "fault",
            "braked")  # fmt: skip
    head = f"{'case':<10}" + "".join(f"{c:>16}" for c in cols)
    lines = [head, "-" * len(head)]
    for name, r in rows:
        cells = []
        for c in cols:
            v = r.get(c)
            cells.append(f"{v:>16.3f}" if isinstance(v, float) else f"{v!s:>16}")
        lines.append(f"{name:<10}" + "".join(cells))
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clock", choices=("sim", "wall"), default="sim")
    ap.add_argument("--seconds", type=float, default=3.0, help="length of each sine stream")
    ap.add_argument("--only", nargs="*", default=None, help="case names to run")
    args = ap.parse_args()
    rows = run_sim(args) if args.clock == "sim" else run_wall(args)
    print(table(rows))


if __name__ == "__main__":
    main()
