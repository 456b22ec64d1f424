"""The host-stall witness and the rule that tells a setpoint made late by a host stall
from one the service sent late (service/stalls.py)."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from service.drives.stalls import StallWitness, late_by_stall, merged

RULE = {"window": 0.020, "recovery": 0.030, "grace": 0.010}

intervals = st.lists(
    st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 0.2)).map(lambda p: (p[0], p[0] + p[1])),
    max_size=12,
).map(lambda xs: np.asarray(xs, dtype=float).reshape(-1, 2))


@given(intervals)
def test_merged_is_the_disjoint_sorted_union(s: np.ndarray) -> None:
    """merged() returns sorted, disjoint intervals that cover exactly the points the input
    covers (checked on a fine grid)."""
    m = merged(s)
    assert (np.diff(m[:, 0]) > 0).all() and (m[1:, 0] > m[:-1, 1]).all()
    grid = np.linspace(-0.1, 1.3, 2801)[:, None]

    def inside(iv: np.ndarray) -> np.ndarray:
        return ((grid >= iv[None, :, 0]) & (grid <= iv[None, :, 1])).any(axis=1)

    assert (inside(s) == inside(m)).all()


@given(st.floats(1e-4, 0.5), st.floats(0.0, 0.5))
def test_without_stalls_every_late_setpoint_is_the_services(late: float, due: float) -> None:
    """No stall seen: however little a setpoint is late, the rule blames the stream."""
    none = np.zeros((0, 2))
    assert not late_by_stall(np.array([due]), np.array([due + late]), none, **RULE).any()


@given(st.floats(0.001, 0.3), st.floats(0.0, 0.05), st.floats(-0.04, 0.0))
def test_a_stall_covers_at_most_its_length_plus_one_grace(
    length: float, extra: float, start: float
) -> None:
    """One stall [a, a + length] inside the setpoint's window: a setpoint late by up to the
    stall's length (plus one grace) is the host's; later than that, the stream's."""
    due = 1.0
    stall = np.array([[due + start, due + start + length]])
    arrived = due + length + RULE["grace"] - 1e-9
    assert late_by_stall(np.array([due]), np.array([arrived]), stall, **RULE).all()
    too_late = due + length + RULE["grace"] + 1e-6 + extra
    assert not late_by_stall(np.array([due]), np.array([too_late]), stall, **RULE).any()


def test_a_stall_long_before_the_window_explains_nothing() -> None:
    """A stall that ended before due − window − recovery cannot have delayed the setpoint."""
    due = 1.0
    stall = np.array([[0.5, 0.9]])
    assert not late_by_stall(np.array([due]), np.array([due + 0.002]), stall, **RULE).any()


def test_the_witness_sees_a_process_freeze() -> None:
    """Freezing a witness process for 80 ms (SIGSTOP, SIGCONT) shows as a stall of about
    that length: the witness reports the gaps of its own 1 ms loop."""
    w = StallWitness()
    try:
        time.sleep(2.0)  # spawned and looping
        before = len(w.stalls())
        proc = w._procs[0]
        assert proc.pid is not None
        t0 = time.monotonic()
        os.kill(proc.pid, signal.SIGSTOP)
        time.sleep(0.08)
        os.kill(proc.pid, signal.SIGCONT)
        time.sleep(0.2)
        s = w.stalls()[before:]
        hit = s[(s[:, 0] <= t0 + 0.01) & (s[:, 1] >= t0 + 0.08)]
        assert len(hit) >= 1, s
        assert 0.07 <= (hit[:, 1] - hit[:, 0]).max() <= 0.5
    finally:
        w.close()
