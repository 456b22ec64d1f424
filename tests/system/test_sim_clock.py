"""The simulated clock: a script gives bit-identical feedback on every run, a stalled
service changes nothing, and bad scripts are refused before anything starts. Real
processes (`prrs run`), no mocks."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from control import load_robot
from control.errors import InvalidRequestError, PrrsError
from service.stack.runner import SimRun, run_script
from service.stack.script import parse_script

ROBOT = load_robot()
HOME = list(ROBOT.home.position)


def _at(dy: float, dz: float = 0.0) -> dict[str, Any]:
    return {"position": [HOME[0], HOME[1] + dy, HOME[2] + dz]}


#: A retarget mid-move, a path, a stop mid-move and a return.
SCRIPT = {
    "steps": [
        {"request": {"kind": "ptp", "target": _at(0.10), "tag": "out"}},
        {"request": {"kind": "ptp", "target": _at(-0.08), "tag": "retarget"}, "after": 0.25},
        {"request": {"kind": "path", "waypoints": [_at(-0.08), _at(0.0, 0.03), _at(0.05)]}},
        {"request": {"kind": "ptp", "target": _at(0.12), "tag": "to be stopped"}},
        {"stop": {}, "after": 0.2},
        {"request": {"kind": "ptp", "target": _at(0.0), "tag": "home"}},
    ]
}


def _prrs_run(tmp: Path, script: dict[str, Any] | str) -> tuple[int, dict[str, Any] | str]:
    path = tmp / "script.json"
    path.write_text(script if isinstance(script, str) else json.dumps(script))
    out = subprocess.run([sys.executable, "-m", "service.cli", "run", str(path), "--json"],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    try:
        return out.returncode, json.loads(out.stdout)
    except json.JSONDecodeError:
        return out.returncode, out.stdout + out.stderr


@pytest.fixture(scope="module")
def first_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The report of one undisturbed `prrs run --json` of SCRIPT, for the runs to compare."""
    code, report = _prrs_run(tmp_path_factory.mktemp("first_run"), SCRIPT)
    assert code == 0, report
    assert isinstance(report, dict)
    return report


def test_a_script_gives_the_same_feedback_hash_every_run(
    tmp_path: Path, first_run: dict[str, Any]
) -> None:
    """`prrs run --json` twice: every step as expected, exit 0, and the same SHA-256 of the
    drives' feedback stream (t, q, q̇ as float64) both times."""
    code, b = _prrs_run(tmp_path, SCRIPT)
    assert code == 0, b
    assert isinstance(b, dict)
    a = first_run
    outcomes = [m["outcome"] for m in a["motions"]]
    assert outcomes == ["replaced", "finished", "finished", "stopped", "finished", "finished"]
    assert a["ok"] and a["clock"] == "sim" and a["sim_time"] > 2.0
    assert a["feedback_sha256"] == b["feedback_sha256"]
    assert [m["duration"] for m in a["motions"]] == [m["duration"] for m in b["motions"]]
    home = a["motions"][-1]
    assert home["final_position_error"] < 1e-5 and home["max_following_error"] < 1e-4


def test_a_service_stalled_for_2_s_mid_motion_changes_nothing(
    tmp_path: Path, first_run: dict[str, Any]
) -> None:
    """SIGSTOP of the service for 2 s mid-motion: simulated time waits for it, no fault,
    and the feedback hash equals an undisturbed run's (`prrs run` plays scripts on the same
    runner)."""
    with SimRun(tmp_path) as run:
        proc = run.stack.procs["serve"]

        def freeze() -> None:
            time.sleep(0.3)  # the first motion is running by then
            proc.send_signal(signal.SIGSTOP)
            time.sleep(2.0)
            proc.send_signal(signal.SIGCONT)

        th = threading.Thread(target=freeze)
        th.start()
        report = run_script(run, parse_script(SCRIPT), ROBOT)
        th.join()
    assert report.ok and report.fault is None, report.to_dict()
    assert report.feedback_sha256 == first_run["feedback_sha256"]


@pytest.mark.parametrize(
    ("script", "named"),
    [
        ("{not json", "not valid JSON"),
        ({"steps": [{"request": {"kind": "ptp"}, "wait": 1}]}, "step 1: unknown field"),
        ({"steps": [{"stop": {}, "at": -1}]}, "step 1: at is negative"),
        ({"steps": [{"stop": {}, "at": 2}, {"stop": {}, "at": 1}]}, "step 2: at 1 s is before"),
        ({"steps": [{"request": {}, "stop": {}}]}, "step 1: expected exactly one"),
        ({"steps": [{"stop": {}, "after": 1, "at": 1}]}, "step 1: give after or at"),
        ({"steps": []}, "steps: expected a list of 1"),
        ({"steps": [{"stop": {}}], "extra": 1}, "script: expected"),
    ],
)
def test_a_bad_script_is_refused_before_anything_starts(
    tmp_path: Path, script: dict[str, Any] | str, named: str
) -> None:
    """Bad JSON, an unknown step field, a negative or decreasing at: exit 2 with an error
    naming the step, and no stack was started (it answers at once)."""
    began = time.monotonic()
    code, out = _prrs_run(tmp_path, script)
    assert code == 2
    assert isinstance(out, dict) and named in out["error"]["message"], out
    assert time.monotonic() - began < 20  # far less than a stack's start-up plus a run
    if not isinstance(script, str):
        with pytest.raises(InvalidRequestError):
            parse_script(script)


def test_a_refused_request_is_reported_in_its_row_with_exit_1(tmp_path: Path) -> None:
    """An unreachable target: the step's row says refused with the service's code, the
    others still run, exit status 1."""
    script = {"steps": [{"request": {"kind": "ptp", "target": {"position": [0, 0, 0.5]}}},
                        {"request": {"kind": "ptp", "target": _at(0.02)}}]}  # fmt: skip
    code, report = _prrs_run(tmp_path, script)
    assert code == 1 and isinstance(report, dict)
    first, second = report["motions"]
    assert first["outcome"] == "refused" and first["error"]["code"] == "unreachable"
    assert second["outcome"] == "finished" and not report["ok"]


def _until_time_stands_still(run: SimRun, polls: int = 10, still: float = 0.02) -> None:
    """Wait until the freely running drives' time has not moved over ``polls`` looks in a
    row, ``still`` seconds of wall time at least: the service holds its stream while it
    plans. (Looks in a row, not only seconds: a host freeze stops the drives and this
    process alike, and would pass for time standing still within one look.)"""
    last, since, same = -1.0, time.monotonic(), 0
    deadline = since + 10.0
    while time.monotonic() < deadline:
        t = run.drives()["t"]
        if t != last:
            last, since, same = t, time.monotonic(), 0
        else:
            same += 1
            if same >= polls and time.monotonic() - since >= still:
                return
        time.sleep(0.002)
    raise AssertionError("simulated time never stood still for the plan")


def _until_reset(run: SimRun) -> None:
    """Clear the latched fault (the drives run freely: wait until the stop has settled)."""
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        try:
            run.client.reset()
            return
        except PrrsError:  # still stopping: reset refuses until the stop is done
            time.sleep(0.05)
    raise AssertionError("the fault could not be reset")


def test_a_fault_while_a_motion_is_planned_does_not_stop_time(tmp_path: Path) -> None:
    """Drives running freely, a fault while the stream is held for a plan (NaN feedback
    during a path's planning): the drives use up what was sent and wait; the plan is
    refused, the fault's stop goes out once the hold ends, and time goes on. (It once
    stood still for good: the stop could not be sent while held, nothing sent it later.)"""
    wps = [_at(0.01 * (-1) ** k, 0.002 * k) for k in range(12)]
    with SimRun(tmp_path, wall_timeout=20.0) as run:
        run.advance(0.1)
        run.run_freely()
        pub = run.session.declare_publisher(run.keys["feedback"])
        for attempt in range(3):
            result: dict[str, Any] = {}

            def ask(result: dict[str, Any] = result) -> None:
                try:
                    result["reply"] = run.client.request("motion", {"kind": "path",
                                                                    "waypoints": wps})  # fmt: skip
                except Exception as exc:
                    result["error"] = exc

            th = threading.Thread(target=ask)
            th.start()
            # The NaN must come while the path is planned: when simulated time stands still
            # (the stream is held for the plan), not after a fixed sleep. A busy host can
            # stall the stream too, and the request then reaches the service after the NaN
            # (refused as fault_active): not the case under test, so clear it and try again.
            _until_time_stands_still(run)
            pub.put(b'{"t": 0.05, "q": [NaN, 0, 0, 0, 0, 0], "qd": [0, 0, 0, 0, 0, 0]}')
            th.join(timeout=60)
            if getattr(result.get("error"), "code", None) != "fault_active" or attempt == 2:
                break
            _until_reset(run)
        assert getattr(result.get("error"), "code", None) == "planning_failed", result
        t0 = run.drives()["t"]
        deadline = time.monotonic() + 10
        while run.drives()["t"] < t0 + 0.5 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert run.drives()["t"] >= t0 + 0.5  # time goes on
        assert run.client.status()["fault"]["code"] == "feedback_invalid"
