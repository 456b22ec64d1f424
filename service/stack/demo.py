"""``prrs demo``: the whole product on one machine, start to finish.

Starts the motion service and the simulated drives (MuJoCo) as real processes, in zenoh
peer mode on loopback, with the service writing a rerun recording; runs the paper's two
cases and a 6-D waypoint path through the client; prints a table (motion, duration, peak
slider force, max following error, final pose error) and shuts everything down.

On the simulated clock (the default) the demo hands out time itself (:mod:`service.stack.runner`):
the same table on any machine, as fast as the machine goes. ``--clock wall`` shows the
real-time stream instead.
"""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from control.pose import Pose
from control.robot import Robot
from control.screws import log_so3
from service.protocol import DEFAULT_ENDPOINT
from service.stack.launch import LocalStack
from service.stack.runner import SimRun


@dataclass(frozen=True)
class MotionResult:
    name: str
    motion_id: str
    duration: float  # planned [s]
    binding_limit: str
    peak_force: float  # max |τ_ff| over the sliders [N]
    max_following_error: float  # [m], measured against commanded, over the motion
    final_position_error: float  # [m], true platform pose vs target after settling
    final_angle_error: float  # [rad]
    ended: str  # the event that ended it


def _endpoint_free(endpoint: str) -> bool:
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    with socket.socket() as s:
        return s.connect_ex((host, int(port))) != 0


def demo_motions(robot: Robot) -> list[tuple[str, dict[str, Any], Pose]]:
    """The demo's motions: (name, request body, target pose)."""
    home = np.asarray(robot.home.position)

    def pose(d: tuple[float, ...], rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Pose:
        return Pose.from_array([*(home + np.asarray(d)), *rpy])

    def ptp(p: Pose) -> dict[str, Any]:
        return {"kind": "ptp", "target": p.to_dict()}

    sweep0, sweep1 = pose((0.0, -0.15, 0.0)), pose((0.0, 0.15, 0.0))
    lift0, lift1 = pose((0.0, 0.0, -0.10)), pose((0.0, 0.0, 0.10))
    wps = [
        lift1,
        pose((0.02, 0.06, 0.03), (0.04, 0.0, 0.05)),
        pose((-0.02, 0.10, -0.02), (0.0, -0.05, 0.0)),
        pose((0.03, -0.05, -0.03), (-0.03, 0.03, -0.06)),
        robot.home,
    ]
    return [
        ("to the Y-sweep start", ptp(sweep0), sweep0),
        ("paper case 1: Y sweep 300 mm", {**ptp(sweep1), "tag": "case1"}, sweep1),
        ("to the Z-lift start", ptp(lift0), lift0),
        ("paper case 2: Z lift 200 mm", {**ptp(lift1), "tag": "case2"}, lift1),
        (
            "6-D path, 5 waypoints",
            {"kind": "path", "waypoints": [w.to_dict() for w in wps], "tag": "path"},
            wps[-1],
        ),
    ]


def _measure(stack: LocalStack, reply: dict[str, Any], t_end: float) -> tuple[float, float]:
    """Peak |τ_ff| of the motion's setpoints, and the largest following error the service
    reported (its state messages: measured minus commanded at the feedback's time)."""
    st = stack.stream()
    t0 = reply["starts_at"]
    win = (st["t"] >= t0) & (st["t"] <= t_end)
    peak = float(np.abs(st["tau_ff"][win]).max()) if win.any() else 0.0
    errs = [s["following_error"] for s in stack.seen("state")
            if t0 <= s["t"] <= t_end and s["following_error"] is not None]  # fmt: skip
    return peak, float(np.abs(np.asarray(errs)).max()) if errs else 0.0


@dataclass(frozen=True)
class DemoRun:
    results: list[MotionResult]
    clock: str
    sim_time: float  # [s] the motions took on the service clock, settling included
    wall_time: float  # [s] they took in wall time

    @property
    def speed(self) -> float:
        """Simulated seconds per wall second."""
        return self.sim_time / self.wall_time if self.wall_time > 0 else float("inf")


def run_demo(
    robot: Robot,
    out: Path,
    *,
    clock: str = "sim",
    settle: float = 0.5,
    drives: str = "sim",
    drives_config: str | None = None,
) -> DemoRun:
    """Run the demo on the clock named ``clock`` ("sim" or "wall"), with the drive node
    ``drives`` ("sim", or "canopen": the CiA 402 master over CANopen with simulated CiA 402
    drives, ``drives_config`` its DRIVES.toml); the recording goes to ``out / "demo.rrd"``."""
    return _DEMOS[clock](robot, out, settle, {"drives": drives, "drives_config": drives_config})


def _result(
    name: str,
    reply: dict[str, Any],
    end: dict[str, Any],
    target: Pose,
    true_pose: tuple[np.ndarray, np.ndarray],
    peak_force: float,
    max_following_error: float,
) -> MotionResult:
    """One row of the table (and a line of progress)."""
    p, R = true_pose
    print(f"  {name}: {end['event']} ({reply['duration']:.3f} s)", flush=True)
    return MotionResult(
        name=name,
        motion_id=reply["motion_id"],
        duration=reply["duration"],
        binding_limit=reply["binding_limit"],
        peak_force=peak_force,
        max_following_error=max_following_error,
        final_position_error=float(np.linalg.norm(p - np.asarray(target.position))),
        final_angle_error=float(np.linalg.norm(log_so3(R @ target.rotation.T))),
        ended=end["event"],
    )


def _run_on_sim_clock(robot: Robot, out: Path, settle: float, drives: dict[str, Any]) -> DemoRun:
    out.mkdir(parents=True, exist_ok=True)
    rrd = out / "demo.rrd"
    results = []
    with SimRun(out / "logs", serve_args=("--rerun-save", str(rrd.resolve())), **drives) as run:
        print(f"service and simulated drives on the simulated clock, robot id "
              f"{run.stack.robot_id}; recording to {rrd}")  # fmt: skip
        run.advance(settle)  # the drives come off their brakes and settle, as at power-up
        began, t0 = time.monotonic(), run.t
        for name, body, target in demo_motions(robot):
            reply = run.client.request("motion", body)
            end = run.wait(reply["motion_id"], end=reply["starts_at"] + reply["duration"])
            run.advance(settle)
            ratio = reply.get("limit_ratios", {}).get("slider_force", 0.0)
            peak = float(ratio) * robot.limits.slider.force
            err = float(end["detail"].get("max_following_error") or 0.0)
            results.append(_result(name, reply, end, target, run.true_pose(), peak, err))
            if end["event"] != "motion_finished":
                break
        sim, wall = run.t - t0, time.monotonic() - began
    return DemoRun(results, "sim", sim, wall)


def _run_on_wall_clock(robot: Robot, out: Path, settle: float, drives: dict[str, Any]) -> DemoRun:
    began = time.monotonic()
    out.mkdir(parents=True, exist_ok=True)
    endpoint = DEFAULT_ENDPOINT if _endpoint_free(DEFAULT_ENDPOINT) else None
    if endpoint is None:
        print(f"{DEFAULT_ENDPOINT} is busy (another prrs service?); using a free port")
    rrd = out / "demo.rrd"
    stack = LocalStack(out / "logs", serve_args=("--rerun-save", str(rrd)), endpoint=endpoint,
                       **drives)  # fmt: skip
    results = []
    try:
        print(f"service on {stack.endpoint}, robot id {stack.robot_id}; recording to {rrd}")
        for name, body, target in demo_motions(robot):
            reply = stack.client.request("motion", body)
            end = stack.client.wait(reply["motion_id"], timeout=60)
            time.sleep(settle)
            peak, err = _measure(stack, reply, reply["starts_at"] + reply["duration"])
            results.append(_result(name, reply, end, target, stack.true_pose(), peak, err))
            if end["event"] != "motion_finished":
                break
    finally:
        stack.close()
    wall = time.monotonic() - began
    return DemoRun(results, "wall", wall, wall)


#: The demo on each clock: the same motions, time handed out or real.
_DEMOS = {"sim": _run_on_sim_clock, "wall": _run_on_wall_clock}


def format_table(results: list[MotionResult]) -> str:
    head = (f"{'motion':<30} {'duration':>9} {'binding limit':<24} {'peak force':>10} "
            f"{'max follow err':>14} {'final pose error':>22}")  # fmt: skip
    lines = [head, "-" * len(head)]
    for r in results:
        lines.append(
            f"{r.name:<30} {r.duration:>7.3f} s {r.binding_limit:<24} {r.peak_force:>8.1f} N "
            f"{r.max_following_error * 1e6:>11.1f} µm {r.final_position_error * 1e6:>8.1f} µm "
            f"{np.degrees(r.final_angle_error):>8.5f}°"
        )
    return "\n".join(lines)
