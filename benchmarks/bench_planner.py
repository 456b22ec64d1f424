"""Benchmark: jerk-limited waypoint paths against toppra and stop-and-go ruckig, and the
planners' speed.

On a fixed suite of 6-D waypoint paths (the paper's two cases as 2-waypoint paths):

(a) our jerk-limited duration against toppra's time-optimal duration *without* jerk limits
    under the same other limits (``info["toppra_duration"]``; target ≤ 1.2×). For a
    2-waypoint path the exact jerk-limited optimum of the straight line is known too
    (one ruckig move), so the table shows it as well: the ratio to toppra that no
    jerk-limited planner can beat;
(b) against one ruckig move per segment, stopping at every waypoint (``plan_ptp`` from rest
    at each waypoint to the next, durations summed; target: ours ≥ 25 % shorter on
    multi-waypoint paths);
(c) planning time (medians): the 10-waypoint path with force limits (target ≤ 100 ms, with
    a breakdown by stage) and a 2 s point-to-point move through ``plan_ptp``, mapping and
    checking every 1 ms sample included (target ≤ 10 ms).

Run: ``python -m benchmarks.bench_planner [--repeat N]``.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time

import numpy as np

from benchmarks.timing import median_time
from control import load_robot
from control.pose import Pose
from control.robot import Robot
from planner.path import TermTable, build_path, plan_path_detailed, sample_trajectory
from planner.ptp import plan_ptp
from planner.retime import QPStats, jerk_limited, planning_factors
from planner.toppra_profile import limit_bounds, toppra_profile
from planner.trajectory import PlatformState

DEG = np.pi / 180


def _poses(robot: Robot, offsets: list[list[float]]) -> list[Pose]:
    """Waypoints as offsets [dx, dy, dz (m), droll, dpitch, dyaw (deg)] from home."""
    home = np.array([*robot.home.position, *robot.home.rpy])
    scale = np.array([1, 1, 1, DEG, DEG, DEG])
    return [Pose.from_array(home + np.asarray(o) * scale) for o in offsets]


def suite(robot: Robot) -> dict[str, list[Pose]]:
    """The fixed suite of paths (offsets from home: mm and degrees in the names)."""
    rng = np.random.default_rng(7)
    rand = np.column_stack([rng.uniform(-0.03, 0.03, (6, 3)), rng.uniform(-5, 5, (6, 3))])
    y10 = np.linspace(-0.15, 0.15, 10)
    zigzag = [[0, y, 0.02 * (-1) ** k, 3 * (-1) ** k, 0, -3 * (-1) ** k] for k, y in enumerate(y10)]
    # Ten points of one smooth curve: a Y sweep with a Z wave and a roll/yaw wave.
    ph = np.linspace(0.0, 2 * np.pi, 10)
    wave = np.column_stack(
        [0 * ph, y10, 0.02 * np.sin(ph), 3 * np.sin(ph), 0 * ph, 3 * np.cos(ph) - 3]
    )
    weave = [[0, -0.15, 0, 0, 0, 0], [0, -0.075, 0.03, 0, 0, 0], [0, 0, 0, 0, 0, 0],
             [0, 0.075, -0.03, 0, 0, 0], [0, 0.15, 0, 0, 0, 0]]  # fmt: skip
    square = [[-0.025, -0.025, 0, 0, 0, 0], [0.025, -0.025, 0, 0, 0, 3],
              [0.025, 0.025, 0, 0, 0, 0], [-0.025, 0.025, 0, 0, 0, -3],
              [-0.025, -0.025, 0, 0, 0, 0]]  # fmt: skip
    turns = [[0, 0, 0, -5, 0, 0], [0, 0, 0, 5, 3, 0], [0, 0, 0, 0, -3, 5], [0, 0, 0, 0, 0, -5]]
    paths = {
        "paper 1: Y sweep -150 -> +150": [[0, -0.15, 0, 0, 0, 0], [0, 0.15, 0, 0, 0, 0]],
        "paper 2: Z lift 200 (from -100)": [[0, 0, -0.1, 0, 0, 0], [0, 0, 0.1, 0, 0, 0]],
        "line 30 + 5 deg": [[-0.015, 0, 0, 0, 0, -2.5], [0.015, 0, 0, 0, 0, 2.5]],
        "Y sweep weaving in Z (5 wp)": weave,
        "square 50 in XY with yaw (5 wp)": square,
        "random +-30 / +-5 deg (6 wp)": rand.tolist(),
        "rotations only +-5 deg (4 wp)": turns,
        "Y sweep, Z/roll/yaw wave (10 wp)": wave.tolist(),
        "Y sweep, Z/roll/yaw zigzag (10 wp)": zigzag,
    }
    return {name: _poses(robot, w) for name, w in paths.items()}


def stop_and_go(robot: Robot, wps: list[Pose]) -> float:
    """One ruckig move per segment, from rest at each waypoint to rest at the next."""
    legs = itertools.pairwise(wps)
    return sum(plan_ptp(robot, PlatformState.at_rest(a), b).duration for a, b in legs)


def stages(robot: Robot, wps: list[Pose], repeat: int) -> dict[str, float]:
    """Median time of each stage of ``plan_path`` (the same calls in the same order)."""
    out: dict[str, list[float]] = {
        k: []
        for k in (
            "geometry + dense check",
            "term table",
            "toppra",
            "jerk-limited QP",
            "sampling + limit check",
        )
    }
    for _ in range(repeat):
        t = [time.perf_counter()]
        path = build_path(robot, wps)
        t.append(time.perf_counter())
        table = TermTable(robot, path, "complete")
        t.append(time.perf_counter())
        b = limit_bounds(robot, 1.0)
        top = toppra_profile(table.grid, table.at(table.grid), b)
        t.append(time.perf_counter())
        pl = robot.limits.platform
        ramp = max(pl.acceleration / pl.jerk, pl.angular_acceleration / pl.angular_jerk)
        prof = jerk_limited(
            table.at, top, path.knots, b, planning_factors(b), ramp, 1e-3, QPStats()
        )
        t.append(time.perf_counter())
        sample_trajectory(robot, path, prof, 1e-3, "complete", {})
        t.append(time.perf_counter())
        for k, name in enumerate(out):
            out[name].append(t[k + 1] - t[k])
    return {k: statistics.median(v) for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    robot = load_robot()

    print("(a), (b): durations [s]; ratios; planning time median of", args.repeat)
    head = (
        f"{'path':<44} {'ours':>6} {'toppra':>6} {'ratio':>6} {'line':>6} {'stop&go':>7} "
        f"{'saving':>7} {'plan ms':>8}  binding"
    )
    print(head)
    print("-" * len(head))
    misses: list[str] = []
    for name, wps in suite(robot).items():
        plan = plan_path_detailed(robot, wps)
        traj = plan.trajectory
        t_top = float(traj.info["toppra_duration"])  # type: ignore[arg-type]
        ruckig = stop_and_go(robot, wps)
        ratio = traj.duration / t_top
        saving = 1.0 - traj.duration / ruckig
        line = f"{ruckig / t_top:6.3f}" if len(wps) == 2 else f"{'':6}"
        ms = median_time(lambda w=wps: plan_path_detailed(robot, w), args.repeat) * 1e3  # type: ignore[misc]
        print(
            f"{name:<44} {traj.duration:6.3f} {t_top:6.3f} {ratio:6.3f} {line} {ruckig:7.3f} "
            f"{100 * saving:6.1f}% {ms:8.1f}  {traj.binding_limit}"
        )
        assert traj.limits.ok, traj.limits.violations()
        if ratio > 1.2:
            misses.append(
                f"(a) {name}: {ratio:.3f}x toppra"
                + (f" (jerk-limited line optimum {ruckig / t_top:.3f}x)" if len(wps) == 2 else "")
            )
        if len(wps) > 2 and saving < 0.25:
            misses.append(f"(b) {name}: only {100 * saving:.1f}% shorter than stop-and-go")
    print("ratio = ours / toppra (target <= 1.2); line = the exact jerk-limited optimum of a")
    print("2-waypoint line (one ruckig move) / toppra; saving = 1 - ours / stop&go (target >= 25%)")

    print("\n(c) planning time, medians of", args.repeat)
    for name in ("Y sweep, Z/roll/yaw wave (10 wp)", "Y sweep, Z/roll/yaw zigzag (10 wp)"):
        ten = suite(robot)[name]
        t_ten = median_time(lambda w=ten: plan_path_detailed(robot, w), args.repeat)  # type: ignore[misc]
        n_ten = len(plan_path_detailed(robot, ten).trajectory.t)
        label = f"{name}, force limits, {n_ten} samples"
        print(f"{label:<72} {t_ten * 1e3:8.1f} ms  (target <= 100)")
        for stage, sec in stages(robot, ten, args.repeat).items():
            print(f"{'    ' + stage:<72} {sec * 1e3:8.1f} ms")
        if t_ten > 0.1:
            misses.append(f"(c) {name}: {t_ten * 1e3:.0f} ms")
    # A 2 s point-to-point move: the Y sweep at the speed scale that takes 2.0 s.
    a, b = _poses(robot, [[0, -0.15, 0, 0, 0, 0], [0, 0.15, 0, 0, 0, 0]])
    start = PlatformState.at_rest(a)
    lo, hi = 0.1, 1.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if plan_ptp(robot, start, b, speed=mid).duration > 2.0 else (lo, mid)
    ptp = plan_ptp(robot, start, b, speed=hi)
    t_ptp = median_time(lambda: plan_ptp(robot, start, b, speed=hi), max(args.repeat, 15))
    label = f"2 s point-to-point (plan_ptp, speed {hi:.3f}, {len(ptp.t)} samples mapped + checked)"
    print(f"{label:<72} {t_ptp * 1e3:8.1f} ms  (target <= 10)")
    if t_ptp > 0.01:
        misses.append(f"(c) 2 s point-to-point: {t_ptp * 1e3:.1f} ms")
    print("\ntargets missed:" if misses else "\nall targets met")
    for m in misses:
        print("  " + m)


if __name__ == "__main__":
    main()
