"""Workspace queries: travel ranges end exactly where the robot stops being reachable,
and slices agree with pointwise reachability."""

from __future__ import annotations

import numpy as np
import pytest

from control import InvalidRequestError, inverse_kinematics
from control.screws import exp_so3
from control.workspace import slice_grid, travel_range
from tests.control.default_robot import HOME_P, HOME_R, ROBOT


@pytest.mark.parametrize(
    "direction",
    [
        [0, 1, 0, 0, 0, 0],
        [0, 0, -1, 0, 0, 0],
        [1, 0, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, 1],
        [1, 1, 1, 0.2, 0, 0],
    ],
)
def test_travel_range_stops_at_the_first_unreachable_pose(direction: list[float]) -> None:
    """Every pose up to the travel distance is reachable; just past it, the named chain fails."""
    t = travel_range(ROBOT, HOME_P, HOME_R, direction)
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    s = np.linspace(0.0, t.distance, 300)
    inside = inverse_kinematics(
        ROBOT, HOME_P + s[:, None] * d[:3], exp_so3(s[:, None] * d[3:]) @ HOME_R
    )
    assert inside.reachable.all()
    past = t.distance + 1e-6
    out = inverse_kinematics(ROBOT, HOME_P + past * d[:3], exp_so3(past * d[3:]) @ HOME_R)
    assert not out.reachable[0]
    assert t.limiting_chain is not None
    assert f"chain {t.limiting_chain}" in t.reason


def test_travel_range_refuses_a_zero_direction() -> None:
    """A direction of zero length is an invalid request."""
    with pytest.raises(InvalidRequestError):
        travel_range(ROBOT, HOME_P, HOME_R, [0, 0, 0, 0, 0, 0])


def test_slice_marks_exactly_the_unreachable_points() -> None:
    """NaN in the slice where and only where the IK says unreachable, condition elsewhere."""
    u, v, cond = slice_grid(ROBOT, "yz", extent=((-0.25, 0.25), (-0.2, 0.2)), n=21)
    U, V = np.meshgrid(u, v)
    P = np.tile(HOME_P, (U.size, 1))
    P[:, 1], P[:, 2] = U.ravel(), V.ravel()
    res = inverse_kinematics(ROBOT, P, np.broadcast_to(HOME_R, (len(P), 3, 3)))
    np.testing.assert_array_equal(np.isnan(cond.ravel()), ~res.reachable)
    assert np.nanmax(cond) <= ROBOT.limits.joints.max_condition
