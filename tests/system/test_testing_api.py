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
    np.testing.assert_allclose(np.diff(fb["t"]), 1e-3, atol=1e-9)
    np.testing.assert_allclose(fb["true_position"][-1], p, atol=1e-12)
