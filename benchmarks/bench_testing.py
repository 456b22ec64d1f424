"""What headless execution tests cost in wall time: the start-up of ``prrs run``, of
:func:`service.testing.sim_robot` and of a world reset, and a 20-test suite on the
``prrs_robot`` fixture, each beside two baselines timed in the same run.

    python -m benchmarks.bench_testing [--repeat 5]

Rows (medians over ``--repeat`` runs, wall seconds):

- ``python -c pass`` and ``python -c "import numpy, zenoh, mujoco, toppra"``: an empty
  interpreter and the imports any stack pays once per process, the floor to compare with;
- ``prrs run`` of a one-move script, from the command to its exit;
- ``sim_robot()``: entering the block (the stack up and ready), and leaving it;
- ``reset_world()`` on a running stack (:meth:`service.stack.runner.SimRun.reset_world`);
- the 20-test suite: a pytest run of twenty tests on ``prrs_robot`` (moves, paths, stops,
  a fault and its reset), timed from its stack being up to the end of its last test, and
  as the whole pytest command.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from service.testing import sim_robot

ONE_MOVE = {"steps": [{"request": {"kind": "ptp", "target": {"position": [0.0, 0.05, -0.1282]}}}]}

# Twenty tests of the kinds a user writes; every one asserts its outcome.
SUITE = """
import pytest

HOME = [0.0, 0.0, -0.1282]


@pytest.mark.parametrize("y", [-0.12, -0.08, -0.04, 0.04, 0.08, 0.12])
@pytest.mark.parametrize("z", [-0.14, -0.12])
def test_a_move_arrives(prrs_robot, y, z):
    reply = prrs_robot.client.move([0.0, y, z])
    end = prrs_robot.wait(reply["motion_id"], end=reply["starts_at"] + reply["duration"])
    assert end["event"] == "motion_finished", end
    assert end["detail"]["position_error"] < 1e-5


@pytest.mark.parametrize("dy", [0.03, -0.03, 0.06])
def test_a_path_arrives(prrs_robot, dy):
    waypoints = [{"position": [0.0, k * dy, -0.1282 + 0.005 * k]} for k in range(3)]
    reply = prrs_robot.client.request("motion", {"kind": "path", "waypoints": waypoints})
    end = prrs_robot.wait(reply["motion_id"], end=reply["starts_at"] + reply["duration"])
    assert end["event"] == "motion_finished", end


@pytest.mark.parametrize("after", [0.05, 0.15])
def test_a_stop_ends_a_move(prrs_robot, after):
    move = prrs_robot.client.move([0.0, 0.12, -0.13])
    prrs_robot.run_until(move["starts_at"] + after)
    prrs_robot.client.stop()
    assert prrs_robot.wait(move["motion_id"])["detail"]["by"] == "stop"


def test_a_fault_and_its_reset(prrs_robot):
    pub = prrs_robot.session.declare_publisher(prrs_robot.keys["feedback"])
    pub.put(b'{"t": 0.1, "q": [NaN, 0, 0, 0, 0, 0], "qd": [0, 0, 0, 0, 0, 0]}')
    pub.undeclare()
    prrs_robot.advance(0.05)
    assert prrs_robot.client.status()["fault"]["code"] == "feedback_invalid"
    prrs_robot.advance(0.5)
    assert prrs_robot.client.reset()["cleared"]["code"] == "feedback_invalid"
    reply = prrs_robot.client.move([0.0, 0.05, -0.1282])
    assert prrs_robot.wait(reply["motion_id"])["event"] == "motion_finished"


def test_a_check_plans_nothing(prrs_robot):
    body = {"kind": "ptp", "target": {"position": [0.0, 0.1, -0.12]}}
    summary = prrs_robot.client.request("check", body)
    assert summary["ok"] and summary["duration"] > 0
    assert prrs_robot.client.status()["mode"] == "idle"


def test_the_world_starts_at_home(prrs_robot):
    p, _ = prrs_robot.true_pose()
    assert abs(p - HOME).max() < 1e-9 and prrs_robot.t == prrs_robot.t0
"""

# Records when the session's stack was up and when the last test ended.
TIMER = """
import json, os, time
import pytest

MARKS = {}

@pytest.hookimpl(hookwrapper=True)
def pytest_fixture_setup(fixturedef, request):
    yield
    if fixturedef.argname == "prrs_robot" and "up" not in MARKS:
        MARKS["up"] = time.monotonic()

def pytest_runtest_logfinish(nodeid, location):
    MARKS["last"] = time.monotonic()

def pytest_sessionfinish(session, exitstatus):
    with open(os.environ["BENCH_TESTING_OUT"], "w") as f:
        json.dump({**MARKS, "exit": int(exitstatus)}, f)
"""


def wall(cmd: list[str], **kw: object) -> float:
    began = time.monotonic()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, **kw)  # type: ignore[call-overload]
    return time.monotonic() - began


def suite(folder: Path) -> tuple[float, float, int]:
    """(suite after its stack is up, the whole pytest command, pytest's exit status)."""
    folder.mkdir()
    (folder / "test_user_suite.py").write_text(SUITE)
    (folder / "conftest.py").write_text(TIMER)
    out = folder / "marks.json"
    env = {**os.environ, "BENCH_TESTING_OUT": str(out)}
    began = time.monotonic()
    subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                    "--rootdir", str(folder), str(folder)], cwd=folder, env=env,
                   stdout=subprocess.DEVNULL, check=False)  # fmt: skip
    whole = time.monotonic() - began
    marks = json.loads(out.read_text())
    return marks["last"] - marks["up"], whole, marks["exit"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_testing_"))
    script = tmp / "one.json"
    script.write_text(json.dumps(ONE_MOVE))
    py = sys.executable
    rows: dict[str, list[float]] = {}

    def add(name: str, seconds: float) -> None:
        rows.setdefault(name, []).append(seconds)

    statuses = []
    for k in range(args.repeat):
        add("python -c pass", wall([py, "-c", "pass"]))
        add("python -c 'import numpy, zenoh, mujoco, toppra'",
            wall([py, "-c", "import numpy, zenoh, mujoco, toppra"]))  # fmt: skip
        add("prrs run (one move), command to exit",
            wall([py, "-m", "service.cli", "run", str(script)], cwd=tmp))  # fmt: skip
        began = time.monotonic()
        with sim_robot(tmp / f"robot{k}") as robot:
            add("sim_robot(): up and ready", time.monotonic() - began)
            reply = robot.client.move([0.0, 0.05, -0.1282])
            robot.wait(reply["motion_id"])
            for _ in range(3):
                began = time.monotonic()
                robot.reset_world()
                add("reset_world()", time.monotonic() - began)
            began = time.monotonic()
        add("sim_robot(): close", time.monotonic() - began)
        after_up, whole, status = suite(tmp / f"suite{k}")
        statuses.append(status)
        add("20 tests on prrs_robot, after its stack is up", after_up)
        add("20 tests on prrs_robot, the whole pytest command", whole)
        print(f"round {k + 1} of {args.repeat} done", flush=True)
    empty = statistics.median(rows["python -c pass"])
    imports = statistics.median(rows["python -c 'import numpy, zenoh, mujoco, toppra'"])
    head = f"{'':<52} {'median s':>9} {'min s':>7} {'max s':>7} {'/ imports':>10}"
    print("\n" + head + "\n" + "-" * len(head))
    for name, xs in rows.items():
        med = statistics.median(xs)
        print(f"{name:<52} {med:>9.3f} {min(xs):>7.3f} {max(xs):>7.3f} {med / imports:>10.2f}")
    print(f"\nthe imports alone take {imports:.3f} s, an empty interpreter {empty:.3f} s; the "
          f"suite's pytest exit statuses: {statuses} (0: all 20 passed)")  # fmt: skip


if __name__ == "__main__":
    main()
