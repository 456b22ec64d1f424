"""Faults the service survives (real processes on loopback): for each, what the robot does
(it ends at rest inside its limits) and the events a person sees. The service's own logic
runs on the simulated clock paced to real time (tests.system.stack); what only the wall
clock shows (a stalled service or a dropped link makes the drives brake) on the wall
clock."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from control import load_robot
from service.stack.launch import LocalStack
from tests.system.stack import Stack

ROBOT = load_robot()
SL = ROBOT.limits.slider
#: The simulated-clock tests here wait for events and for the service's clock, never for
#: wall time: they may run three times faster than real time.
PACE = 3.0


def _let_time_pass(stack: LocalStack, seconds: float) -> None:
    """Wait until ``seconds`` have passed on the service's clock (simulated or wall)."""
    t0 = stack.client.status()["t"]
    deadline = time.monotonic() + 20 * seconds + 10
    while stack.client.status()["t"] < t0 + seconds and time.monotonic() < deadline:
        time.sleep(0.05)


def _ends_at_rest_inside_limits(stack: LocalStack, settle: float = 0.8) -> None:
    _let_time_pass(stack, settle)
    time.sleep(0.1)  # the feedback that shows it reaches the test's recorder
    st = stack.stream()
    assert (st["q"] >= ROBOT.stroke[:, 0]).all() and (st["q"] <= ROBOT.stroke[:, 1]).all()
    assert np.abs(st["qd"]).max() <= SL.velocity * (1 + 1e-6)
    assert np.abs(st["tau_ff"]).max() <= SL.force * (1 + 1e-6)
    assert np.abs(st["qd"][-50:]).max() < 1e-12  # the setpoints hold still
    with stack._lock:
        fb = stack.feedback[-20:]
    assert np.abs(np.array([f["qd"] for f in fb])).max() < 2e-3  # so does the robot


def test_a_sudden_external_force_trips_following_error_and_stops(tmp_path: Path) -> None:
    """A 600 N push on the platform, switched on while the robot moves, against a 1 mm
    following-error limit: the drives fall behind, the service reports following_error,
    stops, and refuses motion until reset."""
    s = Stack(
        tmp_path,
        pace=PACE,
        serve_args=("--following-error-limit", "0.001"),
        sim_args=("--disturbance", "0", "-600", "0", "0", "0", "0", "--disturbance-after", "6"),
    )
    try:
        fault = None
        for k in range(40):  # go back and forth until the push comes (bounded)
            try:
                r = s.client.move([0.0, 0.08 * (-1) ** k, -0.12])
                s.client.wait(r["motion_id"], timeout=10)
            except Exception:  # the fault may land while a move is being planned
                pass
            with s._lock:
                faults = [e for e in s.events if e["event"] == "fault"]
            if faults:
                fault = faults[0]
                break
        assert fault is not None
        end = fault
        assert end["detail"]["code"] == "following_error"
        s.wait_event("stopped")
        _ends_at_rest_inside_limits(s, settle=1.5)
        with pytest.raises(Exception) as err:
            s.client.move(list(ROBOT.home.position))
        assert getattr(err.value, "code", None) == "fault_active"
        assert s.client.reset()["cleared"]["code"] == "following_error"
        s.wait_event("fault_cleared")
    finally:
        s.close()


def _max_following_error(stack: LocalStack, since: int) -> float:
    with stack._lock:
        errs = [np.abs(m["following_error"]).max() for m in stack.states[since:]
                if m["following_error"]]  # fmt: skip
    return float(max(errs))


def test_an_unknown_15_kg_payload_is_carried_with_a_larger_following_error(
    tmp_path: Path,
) -> None:
    """15 kg on the platform that the feedforward model does not know: the drives' loops
    carry it; the move finishes, the following error grows (measured 0.37-0.38 mm against
    ~1 µm without) but stays under the 5 mm limit, and the platform ends within 0.3 mm of
    the target (the drives' stiffness against the unmodelled weight)."""
    s = Stack(tmp_path, pace=PACE, sim_args=("--payload", "15"))
    try:
        n0 = len(s.states)
        target = np.add(ROBOT.home.position, [0.0, 0.1, 0.02])
        r = s.client.move(target.tolist())
        assert s.client.wait(r["motion_id"], timeout=10)["event"] == "motion_finished"
        time.sleep(0.8)
        assert s.client.status()["fault"] is None
        assert 0.25e-3 < _max_following_error(s, n0) < 5e-3
        p, _ = s.true_pose()
        assert np.linalg.norm(p - target) < 3e-4
        _ends_at_rest_inside_limits(s, settle=1.5)  # the drives' integral creeps back
    finally:
        s.close()


def test_an_unknown_15_kg_payload_trips_a_tight_following_error_limit(tmp_path: Path) -> None:
    """The same 15 kg against a 0.2 mm following-error limit (the move without payload
    stays within ~1 µm): the service reports following_error and stops, the robot ends at
    rest inside its limits, and motion is refused until reset. (From 20 kg on, the drives'
    loops, tuned for the robot without payload, ring for seconds after the stop: see the
    README.)"""
    s = Stack(tmp_path, pace=PACE, sim_args=("--payload", "15"),
                   serve_args=("--following-error-limit", "0.0002"))  # fmt: skip
    try:
        try:
            r = s.client.move(np.add(ROBOT.home.position, [0.0, 0.1, 0.02]).tolist())
            s.client.wait(r["motion_id"], timeout=10)
        except Exception:  # the fault may land before the reply
            pass
        fault = s.wait_event("fault", timeout=10)
        assert fault["detail"]["code"] == "following_error"
        s.wait_event("stopped", timeout=10)
        _ends_at_rest_inside_limits(s, settle=2.0)
        with pytest.raises(Exception) as err:
            s.client.move(list(ROBOT.home.position))
        assert getattr(err.value, "code", None) == "fault_active"
    finally:
        s.close()


def test_saturating_drives_trip_and_stop(tmp_path: Path) -> None:
    """Drives limited to 45 N: holding at home takes ~33 N, at the target ~71 N. On the way
    the drives saturate, fall behind and brake (their overload protection, a mechanical
    brake); the service sees the fault, stops, and the robot ends at rest."""
    s = Stack(tmp_path, pace=PACE, sim_args=("--force-limit", "45"))
    try:
        r = s.client.move([0.0, 0.15, -0.0802])
        end = s.client.wait(r["motion_id"], timeout=10)
        assert end["event"] == "fault"
        assert end["detail"]["code"] in ("following_error", "drives_braked")
        s.wait_event("stopped")
        _ends_at_rest_inside_limits(s, settle=1.5)
    finally:
        s.close()


def test_garbage_feedback_trips_a_fault(tmp_path: Path) -> None:
    """Feedback with NaN (a broken sensor) is a feedback_invalid fault and a stop."""
    s = Stack(tmp_path, pace=PACE)
    try:
        pub = s.session.declare_publisher(s.keys["feedback"])
        pub.put(b'{"t": 1.0, "q": [NaN, 0, 0, 0, 0, 0], "qd": [0, 0, 0, 0, 0, 0]}')
        fault = s.wait_event("fault", timeout=5)
        assert fault["detail"]["code"] == "feedback_invalid"
        s.wait_event("stopped", timeout=5)
    finally:
        s.close()


def test_a_jump_in_feedback_trips_following_error(tmp_path: Path) -> None:
    """One feedback sample whose slider 3 jumps 10 mm (a glitching encoder) among the
    drives' good ones: the service checks every sample, so it reports following_error on
    slider 3 and stops."""
    s = Stack(tmp_path, pace=PACE)
    try:
        # A sample the service has a setpoint for: the first feedback (t = 0, before any
        # setpoint) is not checked against anything, and under load it can still be the
        # newest one seen here when the stack is ready (a flaky "no fault event").
        # (The stack is ready once the service has feedback; this process's recorder may
        # not have any yet.)
        deadline = time.monotonic() + 10
        while True:
            with s._lock:
                fb = dict(s.feedback[-1]) if s.feedback else {"t": -math.inf}
                first_cmd = s.cmd[0]["samples"][0]["t"] if s.cmd else math.inf
            if fb["t"] >= first_cmd or time.monotonic() > deadline:
                break
            time.sleep(0.01)
        q = list(fb["q"])
        q[2] += 0.010
        pub = s.session.declare_publisher(s.keys["feedback"])
        pub.put(json.dumps({"t": fb["t"], "q": q, "qd": fb["qd"], "braked": False}).encode())
        fault = s.wait_event("fault", timeout=5)
        assert fault["detail"]["code"] == "following_error"
        assert fault["detail"]["slider"] == 3
        assert abs(fault["detail"]["error"] - 0.010) < 1e-3
        s.wait_event("stopped", timeout=5)
    finally:
        s.close()


def test_service_restart_after_a_kill_starts_safe_and_moves_only_after_reset(
    tmp_path: Path,
) -> None:
    """Kill the service mid-motion: the drives brake; a new service finds them braked,
    holds where they stand and refuses motion until reset; after reset it moves."""
    s = LocalStack(tmp_path)
    try:
        s.client.move([0.0, 0.12, -0.12])
        time.sleep(0.25)
        s.kill("serve")
        time.sleep(0.5)
        with s._lock:
            assert s.feedback[-1]["braked"]
        s.start("serve")
        status = s.wait_ready()
        assert status["fault"]["code"] == "drives_braked"
        with pytest.raises(Exception) as err:
            s.client.move(list(ROBOT.home.position))
        assert getattr(err.value, "code", None) == "fault_active"
        s.client.reset()
        time.sleep(0.5)
        with s._lock:
            assert not s.feedback[-1]["braked"]  # the drives took the hold and re-enabled
        r = s.client.move(list(ROBOT.home.position))
        assert s.client.wait(r["motion_id"], timeout=10)["event"] == "motion_finished"
    finally:
        s.close()


CLIENT = """
import json, sys, zenoh
from service.network import make_config
s = zenoh.open(make_config(connect=[sys.argv[1]]))
body = json.dumps({"kind": "path", "waypoints": [{"position": [0.0, 0.1, -0.12]},
                                                  {"position": [0.02, -0.1, -0.11]}]})
for r in s.get(sys.argv[2], payload=body.encode(), timeout=10):
    print("got a reply", flush=True)
"""


def test_a_client_that_dies_mid_request_harms_nothing(tmp_path: Path) -> None:
    """A client killed while its (slow, path) request is being planned: the service
    replies into the void, keeps streaming and serves the next client."""
    s = Stack(tmp_path, pace=PACE)
    try:
        p = subprocess.Popen([sys.executable, "-c", CLIENT, s.endpoint, s.keys["motion"]])
        time.sleep(1.5)  # the request is in, its path is being planned
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=10)
        time.sleep(1.0)
        t_sent = s.stream()["t"][-1]
        _let_time_pass(s, 0.5)
        time.sleep(0.1)
        assert s.stream()["t"][-1] > t_sent + 0.4  # still streaming
        assert s.client.status()["ok"]
        with s._lock:
            started = [e for e in s.events if e["event"] == "motion_started"]
        for e in started:  # the dead client's motion may have started: it was asked for
            s.client.wait(e["motion_id"], timeout=10)
        r = s.client.move(list(ROBOT.home.position))
        assert s.client.wait(r["motion_id"], timeout=10)["event"] == "motion_finished"
    finally:
        s.close()


def _moves_home(stack: LocalStack) -> None:
    r = stack.client.move(list(ROBOT.home.position))
    assert stack.client.wait(r["motion_id"], timeout=10)["event"] == "motion_finished"
    time.sleep(0.5)  # settled, and the feedback that shows it has come
    p, _ = stack.true_pose()
    assert np.linalg.norm(p - ROBOT.home.position) < 1e-4


def _freeze(stack: LocalStack, which: str, seconds: float) -> None:
    """Stop a process of the stack for a while (SIGSTOP … SIGCONT): a stalled process."""
    p = stack.procs[which]
    p.send_signal(signal.SIGSTOP)
    time.sleep(seconds)
    p.send_signal(signal.SIGCONT)


def test_drives_braked_mid_motion_are_taken_over_where_they_stand_on_reset(
    tmp_path: Path,
) -> None:
    """The service stalls for 1 s mid-motion (SIGSTOP): its setpoints stop, the drives play
    what their buffer holds (the 0.3 s lookahead) and then brake on the underrun, wherever
    the robot is. The service sees the braked drives (fault drives_braked) and stops; the
    motion ends motion_failed, never motion_finished. Reset takes over from where the
    drives stand (they re-enable on a hold there) and the next motion runs."""
    s = LocalStack(tmp_path)
    try:
        move = s.client.move([0.0, 0.15, -0.12])
        time.sleep(0.1)
        _freeze(s, "serve", 1.0)
        fault = s.wait_event("fault", timeout=5)
        assert fault["detail"]["code"] in ("drives_braked", "feedback_lost")
        s.wait_event("stopped", timeout=5)
        # The drives braked on the way: the motion did not arrive, and nobody is told so.
        with s._lock:
            ends = [e["event"] for e in s.events if e["motion_id"] == move["motion_id"]]
        assert "motion_finished" not in ends
        assert {"motion_failed", "motion_replaced"} & set(ends), ends
        with s._lock:
            fb = s.feedback[-1]
        assert fb["braked"]
        assert abs(fb["true_position"][1] - 0.15) > 0.01  # braked on the way, not at the end
        time.sleep(0.5)
        assert s.client.reset()["cleared"] is not None
        time.sleep(0.5)
        with s._lock:
            assert not s.feedback[-1]["braked"]  # the drives took the hold and re-enabled
        status = s.client.status()
        assert np.abs(np.subtract(status["q"], status["q_cmd"])).max() < 1e-3
        _moves_home(s)
    finally:
        s.close()


def test_link_drop_through_a_router_brakes_and_recovers_after_reset(tmp_path: Path) -> None:
    """Service, drives and clients all connect through a router process. The router dies
    mid-motion: the drives get no setpoints and brake, the service gets no feedback and
    faults (feedback_lost). A router comes back on the same endpoint: everyone reconnects,
    status shows the latched fault, reset takes over from where the drives stand, and the
    robot moves again."""
    s = LocalStack(tmp_path, router=True)
    try:
        s.client.move([0.0, 0.15, -0.12])
        time.sleep(0.3)
        s.kill("router")
        time.sleep(1.0)
        s.start("router")
        deadline = time.monotonic() + 30
        status: dict[str, object] = {}
        while time.monotonic() < deadline:  # the sessions reconnect on their own
            try:
                status = s.client.status()
                break
            except Exception:
                time.sleep(0.5)
        assert status.get("fault") is not None, status
        assert status["fault"]["code"] in ("feedback_lost", "drives_braked")  # type: ignore[index]
        time.sleep(1.0)  # feedback flows again
        with s._lock:
            fb = s.feedback[-1]
        assert fb["braked"] and time.monotonic() - fb["_received"] < 0.5
        s.client.reset()
        time.sleep(0.5)
        with s._lock:
            assert not s.feedback[-1]["braked"]
        _moves_home(s)
    finally:
        s.close()
