"""The planner process's checks under load: identical checks share one plan and its cached
outcome (errors too), a check that would queue too long is refused as ``busy`` at once,
and motions are never refused. One real worker process; no zenoh."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from control import PlanningFailedError, UnreachableError, load_robot
from planner.request import parse_request
from planner.trajectory import PlatformState
from service.node.planning import PlannerProcess, admit, check_key

ROBOT = load_robot()
HOME = PlatformState.at_rest(ROBOT.home)
P0 = list(ROBOT.home.position)


def _ptp(dy: float, tag: str | None = None) -> object:
    body: dict[str, object] = {"kind": "ptp", "target": {"position": [P0[0], P0[1] + dy, P0[2]]}}
    if tag is not None:
        body["tag"] = tag
    return parse_request(body)


def _slow_path(k: int) -> object:
    """A path that takes tens of milliseconds to plan (ten waypoints, slow)."""
    wps = [
        {"position": [P0[0], P0[1] + y, P0[2] + 0.02 * (-1) ** i + 1e-4 * k], "rpy": [0, 0, 0]}
        for i, y in enumerate(np.linspace(-0.1, 0.1, 10))
    ]
    return parse_request({"kind": "path", "waypoints": wps, "speed": 0.2})


@pytest.fixture(scope="module")
def proc() -> Iterator[PlannerProcess]:
    p = PlannerProcess(ROBOT, dt=1e-3, model="complete")
    yield p
    p.close()


def test_admit_bounds_the_expected_wait() -> None:
    assert admit(0, 10.0, 0.0)  # an idle planner takes anything
    assert admit(2, 0.04, 0.15)  # answered after three checks: 0.12 s
    assert not admit(3, 0.04, 0.15)


def test_the_key_ignores_the_tag_not_the_start() -> None:
    moving = PlatformState(HOME.position, HOME.rotation, np.full(6, 1e-3), np.zeros(6))
    assert check_key(_ptp(0.01, "a"), HOME) == check_key(_ptp(0.01, "b"), HOME)  # type: ignore[arg-type]
    assert check_key(_ptp(0.01), HOME) != check_key(_ptp(0.01), moving)  # type: ignore[arg-type]
    assert check_key(_ptp(0.01), HOME) != check_key(_ptp(0.02), HOME)  # type: ignore[arg-type]


def test_identical_checks_are_planned_once(proc: PlannerProcess) -> None:
    before = proc.planned, proc.hits
    a = proc.summary(_ptp(0.011, "first"), HOME)  # type: ignore[arg-type]
    b = proc.summary(_ptp(0.011, "second"), HOME)  # type: ignore[arg-type]
    assert a == b and a["kind"] == "ptp"
    assert (proc.planned, proc.hits) == (before[0] + 1, before[1] + 1)
    b["duration"] = -1.0  # a caller's copy: the cache keeps its own
    assert proc.summary(_ptp(0.011), HOME)["duration"] == a["duration"]  # type: ignore[arg-type]


def test_errors_are_cached_like_summaries(proc: PlannerProcess) -> None:
    before = proc.planned
    for _ in range(2):
        with pytest.raises(UnreachableError):
            proc.summary(_ptp(5.0), HOME)  # type: ignore[arg-type]
    assert proc.planned == before + 1


def test_concurrent_identical_checks_share_one_plan(proc: PlannerProcess) -> None:
    before = proc.planned
    gate = threading.Barrier(8)
    out: list[dict[str, object]] = []

    def client() -> None:
        gate.wait()
        out.append(proc.summary(_slow_path(1), HOME))  # type: ignore[arg-type]

    threads = [threading.Thread(target=client) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(out) == 8 and all(o == out[0] for o in out)
    assert proc.planned == before + 1


def test_a_check_that_would_wait_too_long_is_refused_busy(proc: PlannerProcess) -> None:
    old = proc.max_wait
    proc.max_wait = 0.0  # nothing may queue behind a running check
    try:
        for k in range(2, 8):  # a fresh slow check each round, until one is caught running
            first: list[object] = []
            t = threading.Thread(
                target=lambda k=k, first=first: first.append(proc.summary(_slow_path(k), HOME))
            )  # type: ignore[misc, arg-type]
            t.start()
            deadline = time.monotonic() + 10.0
            while not proc._inflight and t.is_alive() and time.monotonic() < deadline:
                time.sleep(1e-4)
            try:
                proc.summary(_ptp(0.003 * k), HOME)  # type: ignore[arg-type]
                refused = None
            except PlanningFailedError as e:
                refused = e
            # A motion is never refused, however long the check queue.
            assert proc.plan(_ptp(0.004 * k), HOME).kind == "ptp"  # type: ignore[arg-type]
            t.join()
            assert first and first[0]["kind"] == "path"  # type: ignore[index]
            if refused is not None:
                break
        assert refused is not None, "no check was ever refused behind a running one"
        assert refused.code == "planning_failed"
        assert refused.details["status"] == "busy" and refused.details["queued"] == 1
        assert "busy" in refused.message
    finally:
        proc.max_wait = old
    # Not cached: once the planner is free the same check is planned.
    assert proc.summary(_ptp(0.003 * k), HOME)["kind"] == "ptp"  # type: ignore[arg-type]


_FORKED = """
import json, multiprocessing, os, signal, sys
import numpy as np
from control import PlanningFailedError, load_robot
from planner.plan import plan
from planner.request import parse_request
from planner.trajectory import PlatformState
from service.node.config import ServiceConfig
from service.node.planning import prepare

robot = load_robot()
home = PlatformState.at_rest(robot.home)
req = parse_request({"kind": "ptp", "target": {"position": [0.0, 0.05, -0.1282]}})
motions, checks = prepare(robot, ServiceConfig(clock="sim"), fork=True)
local = plan(robot, req, home)
forked = motions.plan(req, home)
out = {"numba": "numba" in sys.modules, "same": bool(np.array_equal(forked.q, local.q)),
       "check": checks.summary(req, home) == local.summary()}
for child in multiprocessing.active_children():  # both workers die
    os.kill(child.pid, signal.SIGKILL)
    child.join()
try:
    again = motions.plan(req, home)
except PlanningFailedError:  # it died under this plan: restarted, the next one is planned
    again = motions.plan(req, home)
out["respawned_same"] = bool(np.array_equal(again.q, local.q))
motions.close()
checks.close()
print(json.dumps(out))
"""


def test_forked_workers_plan_like_the_service_and_a_dead_one_comes_back() -> None:
    """``prrs serve``'s start: on the simulated clock the service and its forked workers plan
    with the numpy kernels (numba never imported), to the bit alike; a worker killed is
    started again (spawned: a process with zenoh's threads must not fork) and plans alike.
    In a fresh interpreter: this one may have threads, and a fork needs none."""
    root = Path(__file__).resolve().parents[3]
    done = subprocess.run(
        [sys.executable, "-c", _FORKED], cwd=root, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out == {"numba": False, "same": True, "check": True, "respawned_same": True}
