"""The wall clock, as a real robot runs: only what holds on any machine, however slow or
noisy (a move finishes, a stop stops, a killed service makes the drives brake). How well
the stream keeps time is measured by the benchmarks, not asserted here."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from control import load_robot
from tests.system.stack import Stack

ROBOT = load_robot()


@pytest.fixture
def stack(tmp_path: Path) -> Iterator[Stack]:
    s = Stack(tmp_path, clock="wall")
    yield s
    s.close()


def test_a_move_finishes_and_a_stop_stops_on_the_wall_clock(stack: Stack) -> None:
    """On the wall clock a move ends motion_finished on target, and a stop mid-move ends
    at rest."""
    status = stack.client.status()
    assert status["clock"] == "wall"
    move = stack.client.move(np.add(ROBOT.home.position, [0.0, 0.05, 0.0]).tolist())
    end = stack.client.wait(move["motion_id"], timeout=30)
    assert end["event"] == "motion_finished", end
    assert end["detail"]["slider_error"] <= 50e-6
    move = stack.client.move(np.add(ROBOT.home.position, [0.0, -0.12, 0.0]).tolist())
    time.sleep(0.1)
    stop = stack.client.stop()
    stack.wait_event("stopped", timeout=30)
    st = stack.stream()
    after = st["t"] >= stop["starts_at"] + stop["duration"] - 1e-9
    assert after.any() and np.abs(st["qd"][after]).max() < 1e-12


def test_killing_the_service_mid_motion_makes_the_drives_brake(stack: Stack) -> None:
    """Without setpoints the simulated drives' watchdog brakes, and they come to rest."""
    stack.client.move([0.0, 0.14, -0.12])
    time.sleep(0.2)
    stack.kill("serve")
    # The watchdog, plus whatever time the drives' own loop stood still (a frozen host
    # does not count against the service): poll, bounded.
    deadline = time.monotonic() + 10.0
    while True:
        time.sleep(0.1)
        with stack._lock:
            last = stack.feedback[-50:]
        if all(fb["braked"] for fb in last) or time.monotonic() > deadline:
            break
    assert all(fb["braked"] for fb in last)
    time.sleep(0.5)
    with stack._lock:
        assert np.abs(np.asarray(stack.feedback[-1]["qd"])).max() < 1e-3
