"""The commanded timeline and the last-line guard, without zenoh: any sequence of splices
(before, during and after earlier motions, inside the already-sent window) yields one
continuous stream of setpoints that the guard accepts; a corrupted one it refuses."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from control import Pose, PrrsError, load_robot
from planner.ptp import plan_ptp, plan_stop
from planner.trajectory import PlatformState
from service.node.guard import Guard
from service.node.timeline import Segment, Timeline

ROBOT = load_robot()
HOME = np.asarray(ROBOT.home.position)
DT = 1e-3

targets = st.tuples(
    st.floats(-0.02, 0.02), st.floats(-0.12, 0.12), st.floats(-0.03, 0.03), st.floats(-0.05, 0.05)
).map(lambda v: Pose((HOME[0] + v[0], HOME[1] + v[1], HOME[2] + v[2]), (0.0, 0.0, v[3])))
steps = st.lists(
    st.tuples(st.integers(1, 400), st.integers(0, 40), targets, st.booleans()),
    min_size=1,
    max_size=6,
)


@settings(max_examples=30, deadline=None)
@given(steps)
def test_any_sequence_of_splices_streams_continuously(plan_steps: list) -> None:
    """Send in ticks; at each step wait, then splice a move (or a stop) starting `ahead`
    ms from now (possibly inside what was sent): the guard accepts every run."""
    tl = Timeline(ROBOT, PlatformState.at_rest(ROBOT.home), DT)
    guard = Guard(ROBOT, DT)
    now, sent = 0.0, -DT
    sent_q: list[tuple[float, tuple]] = []

    def send_until(t_to: float) -> None:
        nonlocal sent
        for run in tl.samples(sent, t_to):
            assert guard.check(run) is None, guard.check(run)
            for k in range(len(run.t)):
                sent_q.append((float(run.t[k]), (run.q[k], run.qd[k], run.qdd[k])))
            sent = float(run.t[-1])

    for wait_ms, ahead_ms, target, stop in plan_steps:
        for _ in range(wait_ms // 4):
            now += 0.004
            send_until(now + 0.020)
        t0 = tl.grid(now + ahead_ms * DT)
        state = tl.state_at(t0)
        try:
            traj = plan_stop(ROBOT, state) if stop else plan_ptp(ROBOT, state, target)
        except PrrsError:  # a refused plan (typed error) is not spliced: nothing to check
            continue
        tl.splice([Segment(traj, t0, None if stop else "m")])
        if t0 <= sent + 1e-9:  # the node's rewind: drop what the splice replaced
            sent = t0 - DT
            while sent_q and sent_q[-1][0] > sent + 1e-9:
                sent_q.pop()
            guard.rewind(sent_q[-1][1] if sent_q else None)
    for _ in range(600):
        now += 0.004
        send_until(now + 0.020)
    ts = np.array([t for t, _ in sent_q])
    np.testing.assert_allclose(np.diff(ts), DT, atol=1e-9)
    assert np.abs(sent_q[-1][1][1]).max() < 1e-12  # at rest in the end


def test_guard_refuses_a_jump_and_an_out_of_stroke_sample() -> None:
    """After an accepted run, a next run 1 mm away is a position jump; a slider past its
    stroke is refused on its own."""
    tl = Timeline(ROBOT, PlatformState.at_rest(ROBOT.home), DT)
    (run,) = tl.samples(-DT, 0.010)
    guard = Guard(ROBOT, DT)
    assert guard.check(run) is None
    later = dataclasses.replace(run, t=run.t + 0.011, q=run.q + 1e-3)
    assert "position jump" in (guard.check(later) or "")
    far = run.q.copy()
    far[:, 2] = ROBOT.stroke[2, 1] + 0.01
    assert "stroke" in (Guard(ROBOT, DT).check(dataclasses.replace(run, q=far)) or "")
