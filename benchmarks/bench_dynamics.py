"""Benchmark: complete-model inverse dynamics of 10,000 samples against MuJoCo's.

Both compute the six slider forces of the same samples (random smooth 6-D motion around
home); MuJoCo's per sample (``mj_inverse`` plus the constraint solve, the only way it
gives actuator forces with closed loops). Prints medians and the ratio. Target: the
complete model in ≤ 20 ms for 10,000 samples. Run: ``python -m benchmarks.bench_dynamics``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np

from control import inverse_kinematics, load_robot
from control.dynamics import complete_inverse_dynamics, paper_inverse_dynamics
from control.pose import matrix_from_rpy
from control.rates import chain_rates
from control.sim.mujoco_model import load_mujoco, solve_inverse_dynamics


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=10_000)
    ap.add_argument("--mujoco-samples", type=int, default=1_000)
    ap.add_argument("--repeat", type=int, default=15)
    args = ap.parse_args()
    robot = load_robot()
    rng = np.random.default_rng(3)
    n = args.samples
    home = np.array([*robot.home.position, *robot.home.rpy])
    x = home + rng.uniform(-1, 1, (n, 6)) * [0.03, 0.03, 0.03, 0.0873, 0.0873, 0.0873]
    p, R = x[:, :3], matrix_from_rpy(x[:, 3:])
    tw = rng.normal(0, 1, (n, 6)) * [0.2, 0.2, 0.2, 0.5, 0.5, 0.5]
    ac = rng.normal(0, 1, (n, 6)) * [2.0, 2.0, 2.0, 5.0, 5.0, 5.0]

    def ours() -> np.ndarray:
        ik = inverse_kinematics(robot, p, R)
        return complete_inverse_dynamics(robot, ik, tw, ac)

    ik = inverse_kinematics(robot, p, R)
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        tau = ours()
        times.append(time.perf_counter() - t0)
    t_ours = statistics.median(times)
    t_dyn = statistics.median(
        _timed(lambda: complete_inverse_dynamics(robot, ik, tw, ac)) for _ in range(args.repeat)
    )
    t_paper = statistics.median(
        _timed(lambda: paper_inverse_dynamics(robot, ik, tw, ac)) for _ in range(args.repeat)
    )

    m = args.mujoco_samples
    mr = load_mujoco(robot)
    data = mujoco.MjData(mr.model)
    rt = chain_rates(robot, ik, tw, ac)
    jr, ja = np.zeros((n, 6, 6)), np.zeros((n, 6, 6))
    jr[..., :3], ja[..., :3] = rt.joint_rates, rt.joint_accels
    per = []
    forces = np.empty((m, 6))
    for k in range(m):
        t0 = time.perf_counter()
        sol = solve_inverse_dynamics(
            mr, p[k : k + 1], R[k : k + 1], tw[k : k + 1], ac[k : k + 1],
            ik.joints[k : k + 1], jr[k : k + 1], ja[k : k + 1], data=data,
        )  # fmt: skip
        per.append(time.perf_counter() - t0)
        forces[k] = sol.forces[0]
    t_mj = statistics.median(per)
    err = np.abs(forces - tau[:m]).max() / np.abs(forces).max()

    print(f"{'what':<52} {'median':>10} {'unit':<5} target")
    label = f"complete model, IK + rates + dynamics, {n} samples"
    print(f"{label:<52} {t_ours * 1e3:>10.2f} ms    ≤ 20")
    print(f"{'  of which dynamics alone (IK given)':<52} {t_dyn * 1e3:>10.2f} ms")
    print(f"{'  per sample':<52} {t_ours / n * 1e6:>10.3f} µs")
    print(f"{'paper model (IK given), ' + str(n) + ' samples':<52} {t_paper * 1e3:>10.2f} ms")
    print(f"{'MuJoCo mj_inverse + constraint solve, per sample':<52} {t_mj * 1e6:>10.2f} µs")
    print(f"{'  ratio MuJoCo per sample / ours per sample':<52} {t_mj / (t_ours / n):>10.1f} ×")
    print(f"max |τ_ours − τ_MuJoCo| / peak on {m} samples: {err:.1e}")


def _timed(fn) -> float:  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
