"""The README's example of `service.testing`, as written there: a user's own execution
test on the simulated clock."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from service.testing import SimRobot, sim_robot


@pytest.fixture
def robot(tmp_path: Path) -> Iterator[SimRobot]:
    with sim_robot(tmp_path) as r:
        yield r


def test_a_move_arrives(robot: SimRobot) -> None:
    """The README's example: exact times, the end event, the true pose, the feedback."""
    reply = robot.client.move([0.0, 0.1, -0.1282])
    robot.run_until(reply["starts_at"] + 0.2)  # exactly 0.2 s into the move
    assert abs(robot.t - (reply["starts_at"] + 0.2)) < 1e-9
    end = robot.wait(reply["motion_id"])
    assert end["event"] == "motion_finished"
    assert end["detail"]["position_error"] < 1e-6
    robot.advance(0.5)
    p, _ = robot.true_pose()
    fb = robot.feedback()
    assert abs(p[1] - 0.1) < 1e-5 and fb["t"][-1] == robot.t
    # The feedback is every 1 ms sample from 0 on, and its true pose ends where p is.
    assert fb["t"][0] == 0.0
    np.testing.assert_allclose(np.diff(fb["t"]), 1e-3, atol=1e-9)
    np.testing.assert_allclose(fb["true_position"][-1], p, atol=1e-12)


def test_a_new_world_forgets_the_old_one(tmp_path: Path) -> None:
    """reset_world: whatever the last test left (a fault, the brakes, soft limits, a pose
    far from home, events, recorded feedback), the next one starts where a fresh stack
    does, and the same moves measure the same, noise included (it is reseeded)."""

    def a_move(robot: SimRobot) -> dict[str, np.ndarray]:
        reply = robot.client.move([0.0, 0.1, -0.1282])
        assert robot.wait(reply["motion_id"])["event"] == "motion_finished"
        robot.advance(0.1)
        fb = robot.feedback()
        after = fb["t"] > robot.t0  # from the world's first step on
        return {"t": fb["t"][after] - robot.t0, "q": fb["q"][after], "qd": fb["qd"][after]}

    with sim_robot(tmp_path, plant_args=("--noise", "1e-6", "1e-5")) as robot:
        first = a_move(robot)
        box = {"min": [-0.05, -0.2, -0.2, -0.1, -0.1, -0.1], "max": [0.05, 0.2, 0.0, 0.1, 0.1, 0.1]}
        robot.client.request("config", {"soft_limits": box})
        pub = robot.session.declare_publisher(robot.keys["feedback"])
        pub.put(b'{"t": 0.1, "q": [NaN, 0, 0, 0, 0, 0], "qd": [0, 0, 0, 0, 0, 0]}')
        robot.advance(0.01)
        robot.wait_event("stopped")
        robot.advance(0.2)
        assert robot.client.status()["brake"] is True  # the old world ends on the brakes
        old_t = robot.t

        robot.reset_world()
        assert robot.t0 == robot.t == np.floor(old_t) + 1.0
        assert robot.events == [] and len(robot.feedback()["t"]) == 1
        assert len(robot.stream()["t"]) == 0 or robot.stream()["t"][0] >= robot.t0
        status = robot.client.status()
        assert status["fault"] is None and status["brake"] is False
        assert robot.client.request("config_read", {})["soft_limits"] is None
        drives = robot.drives()
        assert drives["origin"] == robot.t0 and drives["steps"] == 0 and not drives["braked"]
        np.testing.assert_allclose(drives["true_position"], [0.0, 0.0, -0.1282], atol=1e-12)
        again = a_move(robot)
    np.testing.assert_allclose(again["t"], first["t"], atol=1e-9)
    np.testing.assert_allclose(again["q"], first["q"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(again["qd"], first["qd"], rtol=0, atol=1e-9)


PLUGIN_TESTS = """
import os, signal
import pytest

HOME = [0.0, 0.0, -0.1282]

def test_leaves_a_mess(prrs_robot):
    box = {"min": [-0.01, -0.01, -0.14, -0.1, -0.1, -0.1],
           "max": [0.01, 0.01, -0.12, 0.1, 0.1, 0.1]}
    prrs_robot.client.request("config", {"soft_limits": box})
    reply = prrs_robot.client.move([0.0, 0.005, -0.1282])
    prrs_robot.run_until(reply["starts_at"] + 0.05)  # ends mid-move

def test_starts_clean(prrs_robot):
    assert prrs_robot.t0 == prrs_robot.t and prrs_robot.events == []
    assert prrs_robot.client.request("config_read", {})["soft_limits"] is None
    reply = prrs_robot.client.move([0.0, 0.1, -0.1282])  # outside the old soft limits
    end = prrs_robot.wait(reply["motion_id"])
    assert end["event"] == "motion_finished", end

def test_the_stack_dies(prrs_robot):
    prrs_robot.stack.procs["serve"].send_signal(signal.SIGKILL)
    prrs_robot.stack.procs["serve"].wait()

def test_gets_a_new_stack(prrs_robot):
    assert not prrs_robot.dead()
    reply = prrs_robot.client.move([0.0, -0.05, -0.1282])
    assert prrs_robot.wait(reply["motion_id"])["event"] == "motion_finished"
"""


def test_the_pytest_plugin_serves_a_session(pytester: pytest.Pytester) -> None:
    """A user's suite on ``prrs_robot``: one stack, a clean world per test, and a stack
    that dies fails its test with a clear error and is replaced for the next."""
    pytester.makepyfile(test_user_suite=PLUGIN_TESTS)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-q")
    result.assert_outcomes(passed=4, errors=1)
    result.stdout.fnmatch_lines(["*the prrs_robot stack died during this test: serve (exit*"])
