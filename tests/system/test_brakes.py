"""Brakes after a fault stop: once the fault's stop has ended, the service
commands the drives onto their brakes (``"brake": true`` on every setpoint batch), the
drives obey, and reset releases them on a hold where they stand. Real processes, on the
simulated clock."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from control import load_robot
from service.node.config import ServiceConfig
from service.testing import sim_robot

ROBOT = load_robot()
HOME = list(ROBOT.home.position)
AHEAD = ServiceConfig().sim_lookahead + ServiceConfig().dt


def test_a_fault_stop_ends_on_the_brakes_and_reset_releases_them(tmp_path: Path) -> None:
    with sim_robot(tmp_path) as robot:
        move = robot.client.move([HOME[0], HOME[1] + 0.1, HOME[2]])
        robot.run_until(move["starts_at"] + 0.2)
        seq = robot.last_seq
        pub = robot.session.declare_publisher(robot.keys["feedback"])
        pub.put(b'{"t": 0.1, "q": [NaN, 0, 0, 0, 0, 0], "qd": [0, 0, 0, 0, 0, 0]}')
        robot.advance(0.01)
        fault = robot.wait_event("fault", since_seq=seq)
        assert fault["detail"]["code"] == "feedback_invalid"
        stopped = robot.wait_event("stopped", since_seq=seq)
        assert stopped["detail"]["brake"] is True
        robot.advance(0.2)
        # Every batch from the stop's end on carries the brake flag (those sent before it
        # reach a lookahead past it); none before the fault.
        with robot.stack._lock:
            cmds = list(robot.stack.cmd)
        after = [m for m in cmds if m["samples"][0]["t"] > stopped["detail"]["at"] + AHEAD]
        before = [m for m in cmds if m["samples"][-1]["t"] < fault["t"]]
        assert after and all(m.get("brake") is True for m in after)
        assert before and not any(m.get("brake") for m in before)
        drives = robot.drives()
        assert drives["braked"] and "commanded by the service" in drives["brake_reason"]
        status = robot.client.status()
        assert status["brake"] is True and status["fault"]["code"] == "feedback_invalid"
        # On the brakes the platform stands still, wherever the stop left it.
        fb = robot.feedback()
        assert np.abs(fb["qd"][-50:]).max() < 1e-3
        assert robot.client.reset()["cleared"]["code"] == "feedback_invalid"
        robot.advance(0.1)
        assert not robot.drives()["braked"]  # the hold where they stand re-enabled them
        with robot.stack._lock:
            last = robot.stack.cmd[-1]
        assert "brake" not in last and robot.client.status()["brake"] is False
        home = robot.client.move(HOME)
        assert robot.wait(home["motion_id"])["event"] == "motion_finished"
        # A move sent right after the reset: its first batch holds where the drives stand,
        # which re-enables them, and the move plays on from there.
        seq = robot.last_seq
        pub.put(b'{"t": 0.1, "q": [NaN, 0, 0, 0, 0, 0], "qd": [0, 0, 0, 0, 0, 0]}')
        robot.advance(0.01)
        assert robot.wait_event("stopped", since_seq=seq)["detail"]["brake"] is True
        robot.advance(0.1)
        assert robot.drives()["braked"]
        robot.client.reset()
        out = robot.client.move([HOME[0], HOME[1] + 0.05, HOME[2]])
        assert robot.wait(out["motion_id"])["event"] == "motion_finished"
