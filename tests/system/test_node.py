"""The motion service end to end on the simulated clock: real `prrs serve` and `prrs sim`
processes over zenoh on loopback, the MuJoCo plant behind the simulated drives, no mocks.
The test hands out simulated time (:mod:`service.testing`), so "0.15 s into the move" is
exactly that on any host. The few wall-clock checks are in ``test_wall_clock.py``."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from control import UnreachableError, load_robot
from control.errors import InvalidRequestError
from control.pose import Pose
from control.screws import log_so3
from service.node.config import ServiceConfig
from service.testing import SimRobot, sim_robot

ROBOT = load_robot()
SL = ROBOT.limits.slider
DT = 1e-3


@pytest.fixture
def stack(prrs_robot: SimRobot) -> SimRobot:
    """The session's robot (the pytest plugin), in a new world for each test."""
    return prrs_robot


@pytest.fixture
def fresh(tmp_path: Path) -> Iterator[SimRobot]:
    with sim_robot(tmp_path, plant_args=("--sim-timeout", "1"),
                   serve_args=("--sim-timeout", "1")) as s:  # fmt: skip
        yield s


def _check_stream(st: dict[str, np.ndarray]) -> None:
    """Setpoints on the 1 ms grid, inside every slider limit, continuous sample to sample."""
    slack = 1 + 1e-6
    np.testing.assert_allclose(np.diff(st["t"]), DT, atol=1e-9)
    assert (st["q"] >= ROBOT.stroke[:, 0]).all() and (st["q"] <= ROBOT.stroke[:, 1]).all()
    assert np.abs(st["qd"]).max() <= SL.velocity * slack
    assert np.abs(st["qdd"]).max() <= SL.acceleration * slack
    assert np.abs(st["tau_ff"]).max() <= SL.force * slack
    assert np.abs(np.diff(st["q"], axis=0)).max() <= SL.velocity * DT * slack
    assert np.abs(np.diff(st["qd"], axis=0)).max() <= SL.acceleration * DT * slack
    assert np.abs(np.diff(st["qdd"], axis=0)).max() <= SL.jerk * DT * slack + 1e-9


def _at_target(stack: SimRobot, target: Pose, settle: float = 0.5) -> None:
    """The plant's true pose within 0.1 mm and 0.01° of the target after settling."""
    stack.advance(settle)
    p, R = stack.true_pose()
    assert np.abs(p - np.asarray(target.position)).max() < 1e-4
    assert np.degrees(np.linalg.norm(log_so3(R @ target.rotation.T))) < 0.01


def test_point_to_point_move_reaches_the_target(stack: SimRobot) -> None:
    """A ptp move executes in the plant and ends within 0.1 mm / 0.01°; the stream is clean."""
    target = Pose((0.02, 0.08, -0.11), (0.03, -0.02, 0.05))
    reply = stack.client.move(target.position, target.rpy, tag="t1")
    assert reply["ok"] and reply["tag"] == "t1" and reply["duration"] > 0
    end = stack.wait(reply["motion_id"])
    assert end["event"] == "motion_finished"
    # Finished means on target at rest, as the feedback shows it (goal tolerance 50 µm).
    assert end["detail"]["slider_error"] <= 50e-6 and end["detail"]["position_error"] < 1e-4
    assert end["t"] >= reply["starts_at"] + reply["duration"]
    _at_target(stack, target)
    _check_stream(stack.stream())
    status = stack.client.status()
    assert status["mode"] == "idle" and status["fault"] is None and status["clock"] == "sim"


def test_waypoint_path_reaches_the_last_waypoint(stack: SimRobot) -> None:
    """A 3-waypoint path executes and ends at its last waypoint within 0.1 mm / 0.01°."""
    home = np.array(ROBOT.home.position)
    here = stack.client.status()["pose"]
    wps = [
        here,
        {"position": (home + [0.02, -0.05, 0.01]).tolist(), "rpy": [0.0, 0.03, 0.0]},
        {"position": (home + [-0.01, -0.10, -0.02]).tolist(), "rpy": [0.02, 0.0, -0.04]},
    ]
    reply = stack.client.path(wps)
    end = stack.wait(reply["motion_id"])
    assert end["event"] == "motion_finished"
    _at_target(stack, Pose.from_dict(wps[-1]))
    _check_stream(stack.stream())


def test_replacement_mid_motion_is_continuous(stack: SimRobot) -> None:
    """A new move sent while one runs replaces it from a later sample: position, velocity and
    acceleration stay continuous, the old motion is reported replaced, the new one ends."""
    home = stack.client.move(ROBOT.home.position)
    stack.wait(home["motion_id"])
    first = stack.client.move([0.0, 0.12, -0.12])
    stack.run_until(first["starts_at"] + 0.15)
    second = stack.client.move([0.0, -0.05, -0.14], [0.0, 0.0, 0.04])
    replaced = stack.wait_event("motion_replaced", first["motion_id"])
    assert replaced["detail"]["by"] == second["motion_id"]
    assert second["starts_at"] < first["starts_at"] + first["duration"]  # really mid-motion
    assert stack.wait(second["motion_id"])["event"] == "motion_finished"
    _check_stream(stack.stream())
    _at_target(stack, Pose((0.0, -0.05, -0.14), (0.0, 0.0, 0.04)))


def test_stop_ends_at_rest_within_the_predicted_time(stack: SimRobot) -> None:
    """A stop mid-motion brings the setpoints to rest by its reply's end time."""
    home = stack.client.move(ROBOT.home.position)
    stack.wait(home["motion_id"])
    move = stack.client.move([0.02, 0.14, -0.10])
    stack.run_until(move["starts_at"] + 0.2)
    seq = stack.last_seq
    stop = stack.client.stop()
    # It takes effect right after the setpoints already sent (≤ the lookahead).
    cfg = ServiceConfig()
    assert stop["starts_at"] - (move["starts_at"] + 0.2) <= cfg.sim_lookahead + cfg.dt + 1e-9
    stopped = stack.wait_event("stopped", since_seq=seq)
    assert stopped["t"] >= stop["starts_at"] + stop["duration"] - 1e-9
    st = stack.stream()
    after = st["t"] >= stop["starts_at"] + stop["duration"] - 1e-9
    assert after.any()
    assert np.abs(st["qd"][after]).max() < 1e-12 and np.abs(st["qdd"][after]).max() < 1e-9
    _check_stream(st)
    stack.wait_event("motion_replaced", move["motion_id"])


BAD = [
    (b"{oops", "invalid_request"),
    (b'{"kind": "ptp", "target": {"position": [NaN, 0, 0]}}', "invalid_request"),
    (b'{"kind": "fly", "target": {"position": [0, 0, 0]}}', "invalid_request"),
    (b'{"kind": "ptp", "target": {"position": [0, 0, -0.12]}, "zoom": 2}', "invalid_request"),
    (b'{"kind": "ptp", "target": {"position": [0, 0, 0.4]}}', "unreachable"),
    (
        json.dumps({"kind": "path", "waypoints": [{"position": [0, 0, -0.12]}] * 500}).encode(),
        "invalid_request",
    ),
    (b" " * (70 * 1024), "invalid_request"),
]


def test_bad_requests_get_their_code_and_change_nothing(stack: SimRobot) -> None:
    """Each bad request gets one error reply with its code, on motion and on check, and
    the stream holds still meanwhile."""
    stack.advance(0.3)
    t0 = stack.t
    for body, code in BAD:
        for name in ("motion", "check"):
            with pytest.raises((InvalidRequestError, UnreachableError)) as err:
                stack.client.request(name, body)
            assert err.value.code == code, (body[:60], err.value.message)
    stack.advance(0.1)
    st = stack.stream()
    window = st["t"] >= t0
    assert window.sum() > 50
    assert np.abs(st["qd"][window]).max() == 0.0
    assert np.ptp(st["q"][window], axis=0).max() == 0.0
    assert stack.client.status()["mode"] == "idle"


def test_a_wildcard_query_moves_nothing(stack: SimRobot) -> None:
    """A motion body sent to prrs/<id>/* reaches every queryable at once: motion, check,
    reset and config answer invalid_request (only on their exact key), travel too (not a
    travel body), stop and status (always safe) answer as usual, no motion starts and the
    stream holds still."""
    stack.advance(0.3)
    t0 = stack.t
    stack.new_events()
    n_events = len(stack.events)
    target = np.add(ROBOT.home.position, [0.0, 0.05, 0.0]).tolist()
    body = json.dumps({"kind": "ptp", "target": {"position": target}}).encode()
    ns = stack.keys["status"].rsplit("/", 1)[0]
    replies = list(stack.session.get(f"{ns}/*", payload=body, timeout=5.0))
    answers = [json.loads(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]
    assert len(answers) == len(replies) == 7
    errors = [a["error"] for a in answers if not a["ok"]]
    assert len(errors) == 5 and {e["code"] for e in errors} == {"invalid_request"}
    assert sum(1 for a in answers if a["ok"] and "mode" in a) == 1  # the status reply
    assert sum(1 for a in answers if a["ok"] and "duration" in a) == 1  # the stop's
    stack.advance(0.3)
    stack.new_events()
    assert not [e for e in stack.events[n_events:] if e["event"] == "motion_started"]
    st = stack.stream()
    window = st["t"] >= t0
    assert np.abs(st["qd"][window]).max() == 0.0


def test_losing_feedback_mid_motion_stops_with_a_fault(fresh: SimRobot) -> None:
    """Killing the drives' node mid-motion: time cannot go on, and after the sim timeout
    (1 s of wall time here) the service latches feedback_lost and refuses motion."""
    move = fresh.client.move([0.0, 0.12, -0.12])
    fresh.run_until(move["starts_at"] + 0.15)
    fresh.stack.kill("sim")
    fault = fresh.stack.wait_event("fault", timeout=10)
    assert fault["detail"]["code"] == "feedback_lost"
    with pytest.raises(Exception) as err:
        fresh.client.move([0.0, 0.0, -0.12])
    assert getattr(err.value, "code", None) == "fault_active"
    assert fresh.client.status()["fault"]["code"] == "feedback_lost"


def test_killing_the_service_mid_motion_makes_the_drives_brake(fresh: SimRobot) -> None:
    """Without setpoints or any sign of the service for the sim timeout (1 s of wall
    time here), the drives brake where they stand and say so."""
    move = fresh.client.move([0.0, 0.14, -0.12])
    fresh.run_until(move["starts_at"] + 0.2)
    fresh.run_freely()  # only the missing setpoints hold time back now
    fresh.stack.kill("serve")
    deadline = time.monotonic() + 10.0
    while not fresh.drives()["braked"] and time.monotonic() < deadline:
        time.sleep(0.1)
    report = fresh.drives()
    assert report["braked"] and "no sign of the service" in report["brake_reason"]
