"""Simulated seconds per wall second of the demo's motions on the simulated clock, and
what each process costs (CPU from /proc, resident memory).

    python -m benchmarks.bench_sim_clock [--runs 3] [--rerun] [--minutes M]

Each run starts a fresh stack (`prrs serve --clock sim`, `prrs sim --clock sim`) through
:class:`service.stack.runner.SimRun`, warms it up with one short path (the planner loads
toppra with its first path: start-up, which ``bench_testing`` measures, not throughput),
starts the world over (``reset_world``), plays the demo's five motions (``--minutes M``:
back and forth for M simulated minutes instead) and prints per run: simulated time, wall time,
their ratio (target ≥ 3 on this 2-vCPU machine, ≥ 1 under ``slow-host --cpus 0.5``), CPU
seconds per simulated second of the service tree (with its planner processes) and of the
drives, resident memory of the service and the drives processes (not their planner children) at
the start and at the end, and the feedback hash (equal in
every run: the determinism witness). The baseline row is the plant alone in this process:
MuJoCo and the drive model stepping the same simulated time with no network at all.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.proc import usage
from control import load_robot
from control.sim.plant import MujocoPlant
from service.stack.demo import demo_motions
from service.stack.runner import SimRun, run_script
from service.stack.script import parse_script


def _steps(minutes: float | None, robot_home: list[float]) -> list[dict[str, object]]:
    if minutes is None:
        return [{"request": body} for _, body, _ in demo_motions(load_robot())]
    x, y, z = robot_home
    n = max(1, round(minutes * 60 / 0.75))  # each 0.1 m move takes ~0.75 s with settling
    return [
        {"request": {"kind": "ptp", "target": {"position": [x, y + 0.05 * (-1) ** k, z]}}}
        for k in range(n)
    ]


_HOME = load_robot().home.position
#: One short path, played before the timed steps.
_NEAR = [_HOME[0], _HOME[1] + 0.01, _HOME[2]]
WARM_UP = parse_script(
    {
        "steps": [
            {
                "request": {
                    "kind": "path",
                    "waypoints": [{"position": list(_HOME)}, {"position": _NEAR}],
                }
            }
        ]
    }
)


def plant_alone(sim_time: float) -> float:
    """Wall seconds the plant needs for ``sim_time`` of holding still, in this process."""
    plant = MujocoPlant(load_robot())
    began = time.perf_counter()
    steps = round(sim_time / 1e-3)
    for _ in range(0, steps, 10):  # as the lockstep drives step: 10 at a time
        plant.advance(plant.now + 10e-3)
        plant.clear_history()
    return time.perf_counter() - began


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--rerun", action="store_true", help="with the rerun recording on")
    ap.add_argument("--minutes", type=float, help="back and forth this long (simulated)")
    args = ap.parse_args()
    robot = load_robot()
    steps = parse_script({"steps": _steps(args.minutes, list(robot.home.position))})
    rows = []
    for k in range(args.runs):
        tmp = Path(tempfile.mkdtemp(prefix="bench_sim_clock_"))
        serve = ("--rerun-save", str(tmp / "run.rrd")) if args.rerun else ()
        with SimRun(tmp, serve_args=serve) as run:
            run_script(run, WARM_UP, robot)
            run.reset_world()
            pids = {w: p.pid for w, p in run.stack.procs.items()}
            before = {w: usage(pid) for w, pid in pids.items()}
            report = run_script(run, steps, robot)
            after = {w: usage(pid) for w, pid in pids.items()}
        cpu = {w: (after[w].cpu - before[w].cpu) / report.sim_time for w in pids}
        rows.append((k, report, cpu, before, after))
        print(
            f"run {k + 1}: {report.sim_time:.2f} s simulated in {report.wall_time:.2f} s",
            flush=True,
        )
    sim = float(np.median([r[1].sim_time for r in rows]))
    base = plant_alone(sim)
    head = (f"{'run':<8} {'sim s':>7} {'wall s':>7} {'sim/wall':>9} {'vs plant':>9} "
            f"{'service cpu/sim s':>17} {'drives cpu/sim s':>16} {'service MB':>13} "
            f"{'drives MB':>11}  feedback sha256")  # fmt: skip
    print("\n" + head + "\n" + "-" * len(head))
    for k, rep, cpu, before, after in rows:
        mb = 1 / 2**20
        print(f"{k + 1:<8} {rep.sim_time:>7.2f} {rep.wall_time:>7.2f} "
              f"{rep.sim_time / rep.wall_time:>9.2f} {base / rep.wall_time:>9.2f} "
              f"{cpu['serve']:>17.3f} {cpu['sim']:>16.3f} "
              f"{before['serve'].rss_main * mb:>5.0f}→{after['serve'].rss_main * mb:<5.0f}   "
              f"{before['sim'].rss_main * mb:>4.0f}→{after['sim'].rss_main * mb:<4.0f}  "
              f"{rep.feedback_sha256[:16]}")  # fmt: skip
    ratios = [r[1].sim_time / r[1].wall_time for r in rows]
    print(f"{'plant':<8} {sim:>7.2f} {base:>7.2f} {sim / base:>9.2f} {1.0:>9.2f}"
          "   (the plant alone, in this process: the ceiling)")  # fmt: skip
    print(f"\nmedian: {np.median(ratios):.2f} simulated seconds per wall second "
          f"({'with' if args.rerun else 'without'} the rerun recording); the plant alone "
          f"{sim / base:.2f}; {len({r[1].feedback_sha256 for r in rows})} distinct feedback "
          "hash(es) over the runs")  # fmt: skip


if __name__ == "__main__":
    main()
