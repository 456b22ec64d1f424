"""toppra's rows: the slider rows left out cannot bind, and the ones that can are kept."""

from __future__ import annotations

import numpy as np

from control.pose import Pose
from planner.path import TermTable, build_path
from planner.toppra_profile import limit_bounds, speed_cap, toppra_profile, toppra_rows
from tests.planner.common import HOME, ROBOT

DEG = np.pi / 180


def _table(offsets: list[list[float]]) -> TermTable:
    scale = np.array([1, 1, 1, DEG, DEG, DEG])
    wps = [Pose.from_array(HOME + np.asarray(o) * scale) for o in offsets]
    return TermTable(ROBOT, build_path(ROBOT, wps), "complete")


_PHASE = np.linspace(0, 2 * np.pi, 6)
WAVE = [
    [0.0, y, 0.02 * np.sin(p), 3 * np.sin(p), 0.0, 3 * np.cos(p) - 3]
    for y, p in zip(np.linspace(-0.12, 0.12, 6), _PHASE, strict=True)
]


def test_the_rows_left_out_do_not_change_the_profile() -> None:
    table = _table(WAVE)
    d = table.at(table.grid)
    b = limit_bounds(ROBOT, 1.0)
    rows = toppra_rows(d, b, np.minimum(speed_cap(d, b), 1e6) ** 2)[3]
    every = toppra_rows(d, b, np.minimum(speed_cap(d, b), 1e6) ** 2, prune=False)[3]
    assert len(rows) < len(every) == 24 + 64  # some slider rows are left out here
    pruned = toppra_profile(table.grid, d, b)
    full = toppra_profile(table.grid, d, b, prune=False)
    np.testing.assert_allclose(pruned.sd, full.sd, rtol=1e-12, atol=1e-12)
    assert pruned.duration == full.duration


def test_a_slider_limit_that_binds_keeps_its_rows() -> None:
    table = _table(WAVE)
    d = table.at(table.grid)
    b = limit_bounds(ROBOT, 1.0)
    free = toppra_profile(table.grid, d, b)
    # A slider acceleration limit a tenth of the largest the free profile reaches binds.
    x = free.sd**2
    u = np.concatenate([np.diff(x) / (2 * np.diff(table.grid)), [0.0]])
    reached = float(np.max(np.abs(d.q1 * u[:, None] + d.q2 * x[:, None])))
    tight = {**b, "slider_acceleration": 0.1 * reached}
    F = toppra_rows(d, tight, np.minimum(speed_cap(d, tight), 1e6) ** 2)[3]
    assert np.any(F[:, 0:6] != 0.0)  # slider acceleration rows kept
    slow = toppra_profile(table.grid, d, tight)
    full = toppra_profile(table.grid, d, tight, prune=False)
    assert slow.duration > 1.5 * free.duration
    np.testing.assert_allclose(slow.sd, full.sd, rtol=1e-12, atol=1e-12)
