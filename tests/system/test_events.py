"""Events are numbered, kept and not lost: a late joiner reads the last ones from
``{ns}/events/recent``, and a slow subscriber still gets every event, the fault among
them (real processes on the simulated clock)."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from control import load_robot
from service.network import make_config
from service.node.events import RECENT
from service.testing import sim_robot

ROBOT = load_robot()
HOME = list(ROBOT.home.position)


def test_a_late_joiner_reads_the_history_and_a_slow_subscriber_loses_nothing(
    tmp_path: Path,
) -> None:
    """A subscriber that takes 20 ms per event gets all of them in order, including the
    fault at the end; a session that joins afterwards reads the same events, oldest
    first, from {ns}/events/recent."""
    with sim_robot(tmp_path) as robot:
        got: list[dict[str, Any]] = []
        lock = threading.Lock()

        def slow(sample: zenoh.Sample) -> None:
            time.sleep(0.02)
            with lock:
                got.append(json.loads(sample.payload.to_bytes()))

        sub = robot.session.declare_subscriber(robot.keys["events"], slow)
        for k in range(12):
            reply = robot.client.move([HOME[0], HOME[1] + 0.01 * (-1) ** k, HOME[2]])
            assert robot.wait(reply["motion_id"])["event"] == "motion_finished"
        pub = robot.session.declare_publisher(robot.keys["feedback"])
        pub.put(b'{"t": 99.0, "q": [NaN, 0, 0, 0, 0, 0], "qd": [0, 0, 0, 0, 0, 0]}')
        robot.advance(0.05)  # the fault trips at the next feedback processed
        fault = robot.wait_event("fault")
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            with lock:
                if any(e["seq"] == fault["seq"] for e in got):
                    break
            time.sleep(0.05)
        sub.undeclare()
        with lock:
            seqs = [e["seq"] for e in got]
        assert seqs == list(range(len(seqs)))  # from the first, in order, none missing
        assert fault["seq"] in seqs and len(seqs) >= 25

        late = zenoh.open(make_config(connect=[robot.stack.endpoint]))
        try:
            replies = list(late.get(robot.keys["recent"], payload=b"{}", timeout=10.0))
            history = json.loads(replies[0].ok.payload.to_bytes())["events"]
        finally:
            late.close()
        assert [e["seq"] for e in history] == list(range(len(history)))
        assert history[-1]["event"] in ("fault", "stopped")
        assert any(e["event"] == "fault" for e in history) and len(history) <= RECENT
        names = [e["event"] for e in history]
        assert names.count("motion_finished") == 12 and names[0] == "motion_started"
