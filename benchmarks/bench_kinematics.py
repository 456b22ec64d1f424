"""Benchmark: batch complete inverse kinematics + Jacobian, and forward kinematics.

Prints a table of medians with the ratio against a baseline run in the same process: the
same four-step algorithm written per pose and per chain in a Python loop with 4×4 matrix
exponentials and the scalar subproblem solvers. Run: ``python benchmarks/bench_kinematics.py``.
Targets: IK + Jacobian ≤ 5 ms for 10,000 poses and ≥ 200× the baseline; FK ≤ 100 µs
per solve.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from benchmarks.reference import loop_ik
from benchmarks.timing import median_time
from control import forward_kinematics, inverse_kinematics, load_robot, matrix_from_rpy
from control.kinematics import jacobian_condition
from control.robot import Robot


def random_poses(robot: Robot, n: int, rng: np.random.Generator) -> np.ndarray:
    """Uniform in the ±30 mm / ±5° volume around home; a quarter on the Y sweep (±150 mm)
    and a quarter on the Z lift (±100 mm)."""
    home = np.array([*robot.home.position, *robot.home.rpy])
    x = home + rng.uniform(-1, 1, (n, 6)) * [0.03, 0.03, 0.03, 0.0873, 0.0873, 0.0873]
    q = n // 4
    x[:q] = home
    x[:q, 1] += rng.uniform(-0.15, 0.15, q)
    x[q : 2 * q] = home
    x[q : 2 * q, 2] += rng.uniform(-0.10, 0.10, q)
    return x


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=10_000)
    ap.add_argument("--baseline-poses", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=30)
    args = ap.parse_args()
    robot = load_robot()
    rng = np.random.default_rng(7)
    x = random_poses(robot, args.poses, rng)
    p, R = x[:, :3], matrix_from_rpy(x[:, 3:])

    res = inverse_kinematics(robot, p, R)
    assert res.reachable.all(), "benchmark poses must be reachable"
    nb = args.baseline_poses
    ref = [loop_ik(robot, xi) for xi in x[:nb]]
    err_j = max(np.abs(res.joints[k] - ref[k][0]).max() for k in range(nb))
    err_J = max(np.abs(res.jacobian[k] - ref[k][1]).max() for k in range(nb))

    t_batch = median_time(lambda: inverse_kinematics(robot, p, R), args.repeat)
    t_cond = median_time(lambda: jacobian_condition(res.jacobian, robot.characteristic_length), 10)
    t_loop = median_time(lambda: [loop_ik(robot, xi) for xi in x[:nb]], 3) / nb

    guesses = x[:200] + rng.uniform(-1, 1, (200, 6)) * [1e-3, 1e-3, 1e-3, 1.7e-3, 1.7e-3, 1.7e-3]
    Rg = matrix_from_rpy(guesses[:, 3:])
    fk_times, iters = [], []
    for k in range(200):
        t0 = time.perf_counter()
        fk = forward_kinematics(robot, res.sliders[k], (guesses[k, :3], Rg[k]))
        fk_times.append(time.perf_counter() - t0)
        iters.append(fk.iterations)

    per_pose = t_batch / args.poses
    rows = [
        ("batch IK, all joints + Jacobian", f"{args.poses} poses", t_batch * 1e3, "ms", "≤ 5"),
        ("  per pose", "", per_pose * 1e6, "µs", "≤ 0.5"),
        ("loop IK, 4×4 exponentials (baseline)", "per pose", t_loop * 1e6, "µs", ""),
        ("  speed-up batch / loop", "", t_loop / per_pose, "×", "≥ 200"),
        ("condition numbers (SVD)", f"{args.poses} poses", t_cond * 1e3, "ms", ""),
        (
            "forward kinematics, nearby guess",
            "per solve",
            statistics.median(fk_times) * 1e6,
            "µs",
            "≤ 100",
        ),
        ("  Newton iterations (median / max)", "", statistics.median(iters), f"/ {max(iters)}", ""),
    ]
    print(f"{'what':<40} {'size':<14} {'median':>10} {'unit':<6} target")
    for what, size, val, unit, target in rows:
        print(f"{what:<40} {size:<14} {val:>10.3f} {unit:<6} {target}")
    print(f"batch vs loop on {nb} poses: max |Δθ| {err_j:.1e}, max |ΔJ| {err_J:.1e}")


if __name__ == "__main__":
    main()
