"""The service's setpoints and brake as the drive cycle takes them
(service/drives/canopen/setpoint_inbox.py)."""

from __future__ import annotations

import numpy as np

from control.plant import DriveSamples
from service.drives.canopen.setpoint_inbox import SetpointInbox
from service.drives.cia402.cycle import CycleTiming

HERE = np.linspace(-0.4, 0.4, 6)


def batch(t0: float, n: int, q: np.ndarray, moving: bool = False) -> DriveSamples:
    t = t0 + 1e-3 * np.arange(n)
    qs = np.tile(q, (n, 1)) + (1e-4 * np.arange(n)[:, None] if moving else 0.0)
    qd = np.full((n, 6), 0.1 if moving else 0.0)
    return DriveSamples(t=t, q=qs, qd=qd, qdd=np.zeros((n, 6)), tau_ff=np.ones((n, 6)))


def test_setpoints_at_the_sync_instants() -> None:
    box = SetpointInbox(CycleTiming())
    box.put(batch(0.0, 10, HERE, moving=True), brake=False)
    got = box.setpoints(1)  # the target for SYNC 1 is the position at 8 ms
    assert got is not None and np.allclose(got[0], HERE + 8e-4) and np.allclose(got[1], 1.0)
    assert box.setpoints(2) is None  # 12 ms is not covered yet


def test_the_brake_is_in_force_from_the_sync_at_or_after_its_batch() -> None:
    box = SetpointInbox(CycleTiming())
    box.put(batch(0.009, 10, HERE), brake=True)
    assert box.switch(2, HERE) is None  # SYNC 2 at 8 ms is before the batch
    assert box.switch(3, HERE) is True and box.braked
    assert box.switch(4, HERE) is None


def test_a_hold_releases_the_brake_only_where_the_drives_stand() -> None:
    box = SetpointInbox(CycleTiming())
    box.put(batch(0.0, 4, HERE), brake=True)
    assert box.switch(0, HERE) is True
    box.put(batch(0.004, 4, HERE + 0.01), brake=False)  # 10 mm away: no
    assert box.switch(1, HERE) is None and box.braked
    box.put(batch(0.008, 4, HERE, moving=True), brake=False)  # moving: no
    assert box.switch(2, HERE) is None and box.braked
    box.put(batch(0.012, 4, HERE + 1e-4), brake=False)  # a hold where they stand: yes
    assert box.switch(3, HERE) is False and not box.braked


def test_a_hold_without_a_brake_changes_nothing() -> None:
    box = SetpointInbox(CycleTiming())
    box.put(batch(0.0, 4, HERE), brake=False)
    assert box.switch(0, HERE) is None and not box.braked


def test_a_batch_that_starts_at_rest_releases_the_brake_whatever_follows() -> None:
    box = SetpointInbox(CycleTiming())
    box.put(batch(0.0, 4, HERE), brake=True)
    assert box.switch(0, HERE) is True
    start = batch(0.004, 8, HERE, moving=True)
    start.qd[0] = 0.0  # the hold where they stand, then a move in the same batch
    box.put(start, brake=False)
    assert box.switch(1, HERE) is False and not box.braked


def test_a_batch_supersedes_the_switches_of_what_it_replaces() -> None:
    box = SetpointInbox(CycleTiming())
    box.put(batch(0.0, 4, HERE), brake=True)
    assert box.switch(0, HERE) is True
    box.put(batch(0.004, 6, HERE), brake=True)  # braked batches sent ahead, to 15 ms
    box.put(batch(0.010, 6, HERE), brake=True)
    box.put(batch(0.006, 12, HERE), brake=False)  # the reset's hold replaces them from 6 ms
    assert box.switch(2, HERE) is False  # released at 8 ms
    assert box.switch(3, HERE) is None and not box.braked  # no stale brake at 12 ms


def test_targets_are_still_over_a_hold_and_before_any_setpoint() -> None:
    box = SetpointInbox(CycleTiming())
    assert box.still(0, 5)  # nothing buffered yet: the cycle holds its targets
    box.put(batch(0.0, 100, HERE), brake=False)
    assert box.still(2, 5)  # a hold: SYNC 2's target to SYNC 7's are one position
    assert not box.still(2, 50)  # past the batch's end: not known to be still
    box.put(batch(0.05, 50, HERE, moving=True), brake=False)
    assert not box.still(2, 15)  # the move from 50 ms on
