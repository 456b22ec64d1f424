"""Benchmark: jerk-limited waypoint paths against toppra and stop-and-go ruckig, and the
planners' speed as ratios to baselines measured in the same process.

On a fixed suite of 6-D waypoint paths (the paper's two cases as 2-waypoint paths):

(a) our jerk-limited duration against toppra's time-optimal duration *without* jerk limits
    under the same other limits (``info["toppra_duration"]``; target ≤ 1.2×, or, where
    that was already over, no longer than before the planner was made faster). For a
    2-waypoint path the exact jerk-limited optimum of the straight line is known too (one
    ruckig move): the ratio to toppra that no jerk-limited planner can beat;
(b) against one ruckig move per segment, stopping at every waypoint (target: ours ≥ 25 %
    shorter on multi-waypoint paths);
(c) planning time, each as a ratio to a baseline timed alternately with it (medians):
    - a path against **toppra alone** on the same waypoints: ``toppra.SplineInterpolator``
      through [p; φ] at the same chord-length knots, plain per-coordinate velocity and
      acceleration bounds, ``compute_trajectory`` (targets: the smooth 10-waypoint wave
      ≤ 5×, the zig-zag ≤ 10×), with a breakdown by stage;
    - a 2 s point-to-point move through ``plan_ptp`` (ruckig, mapping and checking every
      1 ms sample) against **plain numpy sliders and Jacobian** of as many poses, written
      here independently of ``control/`` (target ≤ 3×).
(d) the check planner under the load it must bear (50 clients, each a ptp check every
    0.5 s), in process and without zenoh (the service's own 50-client run is
    ``benchmarks.bench_load``): reply p99 and ``busy`` refusals (see ``service.node.planning``).
(e) paths the planner was not tuned on: per seed, 20 random smooth 10-waypoint paths
    (:func:`random_paths`: two sinusoids per coordinate filling x ±20 mm, y ±140 mm,
    z ±25 mm and ±3° about home, every pose of the dense check reachable with a condition
    number ≤ 25). Per path its duration against toppra's time-optimal one under the same
    slider and platform limits without jerk, and its planning time against toppra alone;
    per seed the median and the worst (targets: planning ≤ 5× median and ≤ 10× worst,
    every duration ≤ 1.2× toppra's).
Every sample of every plan keeps every limit (asserted).

Run: ``python -m benchmarks.bench_planner [--repeat N] [--no-checks] [--seed N ...]
[--paths N] [--random-only]``.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import threading
import time
from collections.abc import Callable

import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint

from control import PlanningFailedError, inverse_kinematics, load_robot
from control.errors import SingularError, UnreachableError
from control.pose import Pose
from control.robot import Robot
from control.screws import log_so3
from planner.path import (
    TermTable,
    build_path,
    dense_positions,
    plan_path_detailed,
    sample_trajectory,
)
from planner.ptp import plan_ptp
from planner.request import parse_request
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


#: Bounds of the random paths' offsets from home: x, y, z [m], roll, pitch, yaw [rad].
RANDOM_BOUNDS = np.array([0.02, 0.14, 0.025, 3 * DEG, 3 * DEG, 3 * DEG])
RANDOM_WAYPOINTS = 10
RANDOM_MAX_CONDITION = 25.0


def random_path_offsets(rng: np.random.Generator) -> np.ndarray:
    """One random smooth path's waypoints (10, 6) as offsets from home [m, rad].

    Each coordinate is c(θ) = a₁ sin(θ + φ₁) + a₂ sin(2θ + φ₂) sampled at the 10 phases
    θ_k = 2πk/10 of one period, amplitudes a uniform in [0, 1]² and phases φ uniform, then
    scaled so that its largest sample is the coordinate's bound (RANDOM_BOUNDS): every path
    spans the whole box in every coordinate, as the wave of the fixed suite does in Y.
    """
    th = 2 * np.pi * np.arange(RANDOM_WAYPOINTS) / RANDOM_WAYPOINTS
    amp = rng.uniform(0.0, 1.0, (2, 6))
    phase = rng.uniform(0.0, 2 * np.pi, (2, 6))
    c = amp[0] * np.sin(th[:, None] + phase[0]) + amp[1] * np.sin(2 * th[:, None] + phase[1])
    out: np.ndarray = RANDOM_BOUNDS * c / np.abs(c).max(axis=0)
    return out


def path_is_conditioned(robot: Robot, wps: list[Pose]) -> bool:
    """Whether every pose of the path's dense reachability grid (``dense_positions``: ≥ 20
    a segment, ≤ 1 mm and 0.1° apart) is reachable with a Jacobian condition number ≤ 25."""
    try:
        path = build_path(robot, wps)
    except (UnreachableError, SingularError):
        return False
    plat = path.platform(dense_positions(path))
    ik = inverse_kinematics(robot, plat.position, plat.rotation)
    return bool(ik.reachable.all() and ik.condition.max() <= RANDOM_MAX_CONDITION)


def random_paths(robot: Robot, seed: int, count: int = 20) -> list[list[Pose]]:
    """``count`` random smooth 10-waypoint paths (:func:`random_path_offsets`) from the
    generator seeded with ``seed``, each kept only if :func:`path_is_conditioned`."""
    rng = np.random.default_rng(seed)
    out: list[list[Pose]] = []
    while len(out) < count:
        wps = _poses(robot, (random_path_offsets(rng) / [1, 1, 1, DEG, DEG, DEG]).tolist())
        if path_is_conditioned(robot, wps):
            out.append(wps)
    return out


#: Durations [s] the planner gave before it was made faster: where 1.2× toppra was already
#: over then, a faster planner may not make the path any longer than this.
BEFORE = {
    "paper 1: Y sweep -150 -> +150": 0.952,
    "paper 2: Z lift 200 (from -100)": 0.752,
    "line 30 + 5 deg": 0.413,
    "Y sweep weaving in Z (5 wp)": 1.114,
    "square 50 in XY with yaw (5 wp)": 1.153,
    "random +-30 / +-5 deg (6 wp)": 1.649,
    "rotations only +-5 deg (4 wp)": 1.356,
    "Y sweep, Z/roll/yaw wave (10 wp)": 1.092,
    "Y sweep, Z/roll/yaw zigzag (10 wp)": 3.757,
}
WAVE, ZIGZAG = "Y sweep, Z/roll/yaw wave (10 wp)", "Y sweep, Z/roll/yaw zigzag (10 wp)"


def toppra_alone(robot: Robot, wps: list[Pose]) -> Callable[[], object]:
    """The path baseline: toppra by itself on a cubic spline through the same waypoints
    ([p; φ], φ the rotation vector from the first orientation, chord-length knots as in
    ``planner.path``) under per-coordinate velocity and acceleration bounds (the platform
    norm limits / √3), with toppra's own gridpoints and constraints."""
    P = np.array([w.position for w in wps])
    R = np.stack([w.rotation for w in wps])
    phi = log_so3(R @ R[0].T)
    L = robot.characteristic_length
    chord = np.sqrt(
        np.sum(np.diff(P, axis=0) ** 2, 1) + L**2 * np.sum(np.diff(phi, axis=0) ** 2, 1)
    )
    knots = np.concatenate([[0.0], np.cumsum(chord)])
    x = np.concatenate([P, phi], axis=1)
    pl = robot.limits.platform
    v = np.array([pl.velocity] * 3 + [pl.angular_velocity] * 3) / np.sqrt(3)
    a = np.array([pl.acceleration] * 3 + [pl.angular_acceleration] * 3) / np.sqrt(3)

    def run() -> object:
        path = toppra.SplineInterpolator(knots, x, bc_type="natural")
        algo = toppra.algorithm.TOPPRA(
            [
                toppra.constraint.JointVelocityConstraint(np.column_stack([-v, v])),
                toppra.constraint.JointAccelerationConstraint(np.column_stack([-a, a])),
            ],
            path,
            parametrizer="ParametrizeConstAccel",
        )
        traj = algo.compute_trajectory()
        assert traj is not None
        return traj

    return run


def plain_sliders_and_jacobian(robot: Robot, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ptp baseline: slider positions (N, 6) and Jacobians (N, 6, 6) of N poses
    [x, y, z, roll, pitch, yaw] in plain vectorized numpy, independent of ``control/``:
    R = Rz Ry Rx, arms r_i = R a_i, the rod quadratic q_i = A_ix − σ_i √(l² − Δy² − Δz²),
    rows [n/n_x, r × n/n_x]."""
    cr, sr = np.cos(x[:, 3]), np.sin(x[:, 3])
    cp, sp = np.cos(x[:, 4]), np.sin(x[:, 4])
    cy, sy = np.cos(x[:, 5]), np.sin(x[:, 5])
    R = np.empty((len(x), 3, 3))
    R[:, 0] = np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1)
    R[:, 1] = np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1)
    R[:, 2] = np.stack([-sp, cp * sr, cp * cr], -1)
    arm = np.einsum("nij,kj->nki", R, robot.platform_joints)
    A = x[:, None, :3] + arm
    dy = A[..., 1] - robot.rail_y
    dz = A[..., 2] - robot.rail_z
    nx = robot.assembly * np.sqrt(robot.rod_length**2 - dy**2 - dz**2)
    q = A[..., 0] - nx
    n = np.stack([nx, dy, dz], -1) / nx[..., None]
    return q, np.concatenate([n, np.cross(arm, n)], -1)


def paired(
    fn: Callable[[], object], base: Callable[[], object], repeat: int
) -> tuple[float, float]:
    """Medians [s] of ``fn`` and ``base``, run alternately (a shared machine's load then
    weighs on both alike, and the ratio keeps)."""
    a, b, _ = paired_cpu(fn, base, repeat)
    return a, b


def paired_cpu(
    fn: Callable[[], object], base: Callable[[], object], repeat: int
) -> tuple[float, float, float]:
    """:func:`paired`, and the ratio of the medians of this process's CPU time (the work
    done, which other jobs on a shared machine do not stretch as they do wall time)."""
    a, b, ca, cb = [], [], [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        t1, c1 = time.perf_counter(), time.process_time()
        base()
        t2, c2 = time.perf_counter(), time.process_time()
        a.append(t1 - t0)
        b.append(t2 - t1)
        ca.append(c1 - c0)
        cb.append(c2 - c1)
    return statistics.median(a), statistics.median(b), statistics.median(ca) / statistics.median(cb)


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


def checks_under_load(robot: Robot, clients: int = 50, queries: int = 10) -> list[str]:
    """(d) The check planner under the load it must bear, without zenoh: ``clients`` threads
    each sending ``queries`` ptp checks (five targets) every 0.5 s to one
    ``service.node.planning.PlannerProcess``, from rest (identical checks: shared and cached)
    and from a moving state (every start state different: all planned, the queue bounded).
    Reply latency p50 / p99 / max and the ``busy`` refusals (target p99 <= 200 ms)."""
    from service.node.planning import PlannerProcess

    proc = PlannerProcess(robot, dt=1e-3, model="complete", nice=5)
    home = np.asarray(robot.home.position)
    misses: list[str] = []
    print(f"\n(d) checks under load: {clients} clients x {queries} ptp checks, one every 0.5 s")
    lock = threading.Lock()
    try:
        for label, moving in (("from rest", False), ("from a moving state", True)):
            lat: list[float] = []
            answered: list[bool] = []

            def client(
                i: int,
                moving: bool = moving,
                lat: list[float] = lat,
                answered: list[bool] = answered,
            ) -> None:
                rng = np.random.default_rng(i)
                for k in range(queries):
                    target = {"position": (home + [0, 0.01 * (k % 5), 0]).tolist()}
                    req = parse_request({"kind": "ptp", "target": target})
                    twist = np.zeros(6)
                    if moving:  # the commanded state of a running motion: new every query
                        twist[:3] = rng.normal(0.0, 0.01, 3)
                    start = PlatformState(
                        home.copy(), robot.home.rotation, twist, np.zeros(6)
                    )  # fmt: skip
                    t0 = time.perf_counter()
                    ok = True
                    try:
                        proc.summary(req, start)
                    except PlanningFailedError as e:
                        if e.details.get("status") != "busy":
                            raise
                        ok = False
                    with lock:
                        lat.append(time.perf_counter() - t0)
                        answered.append(ok)
                    time.sleep(max(0.0, 0.5 - (time.perf_counter() - t0)))

            threads = [threading.Thread(target=client, args=(i,)) for i in range(clients)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            ms = np.array(lat) * 1e3
            planned = ms[np.array(answered)]
            p50, p99 = np.percentile(ms, 50), np.percentile(ms, 99)
            print(
                f"    {label:<20} replies {len(ms)}: p50 {p50:5.1f} ms, p99 {p99:5.1f} ms, max "
                f"{ms.max():5.1f} ms; busy {len(ms) - len(planned)}; the planned ones' p99 "
                f"{np.percentile(planned, 99):5.1f} ms"
            )
            if p99 > 200.0:
                misses.append(f"(d) checks {label}: p99 {p99:.0f} ms")
        print(f"    plans {proc.planned}, shared {proc.shared}, cached {proc.hits}")
    finally:
        proc.close()
    return misses


def random_suite(robot: Robot, seed: int, count: int, repeat: int) -> list[str]:
    """(e) The planner on ``count`` random smooth paths of ``seed`` (:func:`random_paths`):
    each path's duration against toppra's time-optimal one under the same slider and
    platform limits without jerk, and its planning time against toppra alone (medians of
    ``repeat``, alternately; the ratio of CPU times too, which other jobs on a shared
    machine stretch less); per seed the median and the worst of both ratios (targets:
    planning median ≤ 5×, worst ≤ 10× toppra alone; every duration ≤ 1.2× toppra)."""
    print(f"\n(e) random smooth 10-waypoint paths, seed {seed}: {count} paths, planning time")
    print(f"    median of {repeat} vs toppra alone")
    head = (
        f"{'seed':>4} {'#':>3} {'length':>6} {'ours':>6} {'toppra':>6} {'ratio':>6} "
        f"{'plan ms':>8} {'alone ms':>8} {'x':>5} {'CPU x':>5} {'ADMM':>5} {'QPs':>4}  binding"
    )
    print(head)
    print("-" * len(head))
    xs: list[float] = []
    cpus: list[float] = []
    ratios: list[float] = []
    for i, wps in enumerate(random_paths(robot, seed, count)):
        plan = plan_path_detailed(robot, wps)
        traj = plan.trajectory
        assert traj.limits.ok, (seed, i, traj.limits.violations())
        t_top = float(traj.info["toppra_duration"])  # type: ignore[arg-type]
        ms, base, cpu = paired_cpu(
            lambda w=wps: plan_path_detailed(robot, w),  # type: ignore[misc]
            toppra_alone(robot, wps),
            repeat,
        )
        xs.append(ms / base)
        cpus.append(cpu)
        ratios.append(traj.duration / t_top)
        print(
            f"{seed:>4} {i:>3} {plan.path.length:6.3f} {traj.duration:6.3f} {t_top:6.3f} "
            f"{ratios[-1]:6.3f} {ms * 1e3:8.1f} {base * 1e3:8.1f} {xs[-1]:5.1f} {cpu:5.1f} "
            f"{traj.info['qp_iterations']:>5} {traj.info['qp_solves']:>4}  {traj.binding_limit}"
        )
    med, worst = statistics.median(xs), max(xs)
    print(
        f"seed {seed}: planning {med:.1f}x median, {worst:.1f}x worst (targets <= 5x, <= 10x; "
        f"CPU time {statistics.median(cpus):.1f}x, {max(cpus):.1f}x); duration "
        f"{statistics.median(ratios):.3f}x toppra median, {max(ratios):.3f}x worst (target <= 1.2x)"
    )
    misses = []
    if med > 5.0:
        misses.append(f"(e) seed {seed}: planning median {med:.1f}x toppra alone")
    if worst > 10.0:
        misses.append(f"(e) seed {seed}: planning worst {worst:.1f}x toppra alone")
    misses += [
        f"(e) seed {seed} path {i}: {r:.3f}x toppra's duration"
        for i, r in enumerate(ratios)
        if r > 1.2
    ]
    return misses


def fixed_suite(robot: Robot, repeat: int) -> list[str]:
    """(a), (b), (c) on the fixed suite; the targets it misses."""
    paths = suite(robot)
    print("(a), (b): durations [s]; planning time median of", repeat, "vs toppra alone")
    head = (
        f"{'path':<36} {'ours':>6} {'toppra':>6} {'ratio':>6} {'line':>6} {'before':>6} "
        f"{'stop&go':>7} {'saving':>7} {'plan ms':>8} {'alone ms':>8} {'x':>5}  binding"
    )
    print(head)
    print("-" * len(head))
    misses: list[str] = []
    for name, wps in paths.items():
        plan = plan_path_detailed(robot, wps)
        traj = plan.trajectory
        assert traj.limits.ok, (name, traj.limits.violations())
        t_top = float(traj.info["toppra_duration"])  # type: ignore[arg-type]
        ruckig = stop_and_go(robot, wps)
        ratio = traj.duration / t_top
        saving = 1.0 - traj.duration / ruckig
        line = f"{ruckig / t_top:6.3f}" if len(wps) == 2 else f"{'':6}"
        ms, base = paired(
            lambda w=wps: plan_path_detailed(robot, w),  # type: ignore[misc]
            toppra_alone(robot, wps),
            repeat,
        )
        print(
            f"{name[:36]:<36} {traj.duration:6.3f} {t_top:6.3f} {ratio:6.3f} {line} "
            f"{BEFORE[name]:6.3f} {ruckig:7.3f} {100 * saving:6.1f}% {ms * 1e3:8.1f} "
            f"{base * 1e3:8.1f} {ms / base:5.1f}  {traj.binding_limit}"
        )
        if ratio > 1.2 and traj.duration > BEFORE[name] + 1e-3:
            misses.append(f"(a) {name}: {ratio:.3f}x toppra, longer than before")
        if len(wps) > 2 and saving < 0.25:
            misses.append(f"(b) {name}: only {100 * saving:.1f}% shorter than stop-and-go")
    print("ratio = ours / toppra (target <= 1.2, or no worse than 'before'); line = the exact")
    print("jerk-limited optimum of a 2-waypoint line (one ruckig move) / toppra; saving = 1 -")
    print("ours / stop&go (target >= 25%); x = plan ms / toppra alone on the same waypoints")

    print(f"\n(c) planning time, medians of {repeat}, ratios to in-process baselines")
    for name, target in ((WAVE, 5.0), (ZIGZAG, 10.0)):
        wps = paths[name]
        alone = toppra_alone(robot, wps)
        t_plan, t_alone, cpu = paired_cpu(
            lambda w=wps: plan_path_detailed(robot, w),  # type: ignore[misc]
            alone,
            repeat,
        )
        n = len(plan_path_detailed(robot, wps).trajectory.t)
        print(f"{name}, force limits, {n} samples")
        print(f"    {'toppra alone (baseline)':<52} {t_alone * 1e3:8.1f} ms   1.0x")
        print(
            f"    {'plan_path':<52} {t_plan * 1e3:8.1f} ms {t_plan / t_alone:5.1f}x "
            f"(target <= {target:g}x; CPU time {cpu:.1f}x)"
        )
        for stage, sec in stages(robot, wps, repeat).items():
            print(f"    {'  ' + stage:<52} {sec * 1e3:8.1f} ms {sec / t_alone:5.1f}x")
        if t_plan / t_alone > target:
            misses.append(f"(c) {name}: {t_plan / t_alone:.1f}x toppra alone")
    # A 2 s point-to-point move: the Y sweep at the speed scale that takes 2.0 s.
    a, b = _poses(robot, [[0, -0.15, 0, 0, 0, 0], [0, 0.15, 0, 0, 0, 0]])
    start = PlatformState.at_rest(a)
    lo, hi = 0.1, 1.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if plan_ptp(robot, start, b, speed=mid).duration > 2.0 else (lo, mid)
    ptp = plan_ptp(robot, start, b, speed=hi)
    assert ptp.limits.ok
    x = np.column_stack([ptp.position, ptp.rpy])
    t_ptp, t_np, cpu = paired_cpu(
        lambda: plan_ptp(robot, start, b, speed=hi),
        lambda: plain_sliders_and_jacobian(robot, x),
        max(repeat, 31),
    )
    print(f"2 s point-to-point (speed {hi:.3f}), {len(ptp.t)} samples")
    print(f"    {'plain numpy sliders + Jacobian (baseline)':<52} {t_np * 1e3:8.1f} ms   1.0x")
    print(
        f"    {'plan_ptp: ruckig, map and check every sample':<52} {t_ptp * 1e3:8.1f} ms "
        f"{t_ptp / t_np:5.1f}x (target <= 3x; CPU time {cpu:.1f}x)"
    )
    if t_ptp / t_np > 3.0:
        misses.append(f"(c) 2 s point-to-point: {t_ptp / t_np:.1f}x plain numpy")
    return misses


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--no-checks", action="store_true", help="skip (d), checks under load")
    ap.add_argument(
        "--seed", type=int, nargs="+", default=[0, 1, 2], help="seeds of the random paths (e)"
    )
    ap.add_argument("--paths", type=int, default=20, help="random paths per seed")
    ap.add_argument("--random-only", action="store_true", help="only (e), the random paths")
    args = ap.parse_args()
    robot = load_robot()
    toppra.setup_logging("WARNING")
    misses: list[str] = []
    if not args.random_only:
        misses += fixed_suite(robot, args.repeat)
        if not args.no_checks:
            misses += checks_under_load(robot)
    for seed in args.seed:
        misses += random_suite(robot, seed, args.paths, args.repeat)
    print("\ntargets missed:" if misses else "\nall targets met")
    for m in misses:
        print("  " + m)


if __name__ == "__main__":
    main()
