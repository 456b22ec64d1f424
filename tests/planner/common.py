"""What several planner test modules share: the robot they plan for, its home pose, the
control period, one hard retarget found by search, a robot with other limits, and the
continuity check of a trajectory's slider commands."""

from __future__ import annotations

import dataclasses

import numpy as np

from control import load_robot
from control.pose import Pose
from control.robot import Robot
from control.screws import exp_so3
from planner.limits import TOLERANCE
from planner.trajectory import PlatformState, Trajectory

ROBOT = load_robot()
#: The home pose as [x, y, z, roll, pitch, yaw] [m, rad].
HOME = np.array([*ROBOT.home.position, *ROBOT.home.rpy])
#: The control period [s].
DT = 1e-3

#: A state found by random search (26 of 1232 random retargets were refused before braking
#: first was planned): moving at 0.5 m/s along y while rotating. Its synchronized retarget
#: to :data:`BRAKE_FIRST_TARGET` (down and back in y) breaks the platform acceleration norm
#: for every time scale, because the start's own acceleration fills y's share.
BRAKE_FIRST_START = PlatformState(
    np.array([-0.009921878944173011, -0.012748549718512275, -0.15049809999252972]),
    exp_so3(np.array([-0.05819769450472964, -0.008987066964791394, 0.00239000272906034])),
    np.array([-0.0684352643956915, 0.49177286390193176, -0.051640304189498304,
              -0.033670571403234796, 0.3285575190199173, 0.37925434084320353]),
    np.array([-0.024676671390100796, 0.1773254983119601, -0.018620675001722126,
              -0.012141074245442099, 0.11847263251183904, 0.13675310272997532]),
)  # fmt: skip
BRAKE_FIRST_TARGET = Pose(
    (-0.02562225674026245, -0.08754537948240647, -0.16364762054361748),
    (-0.06434906741583855, -0.0031127493632762404, -0.07105315507115384),
)


def with_limits(robot: Robot, group: str, **values: float) -> Robot:
    """``robot`` with the named fields of ``robot.limits.<group>`` ("slider" or
    "platform") replaced [SI]."""
    lim = robot.limits
    changed = dataclasses.replace(getattr(lim, group), **values)
    return dataclasses.replace(robot, limits=dataclasses.replace(lim, **{group: changed}))


def assert_continuous(traj: Trajectory, robot: Robot = ROBOT) -> None:
    """No sample-to-sample step in q, q̇, q̈ beyond the next derivative's slider limit × dt
    (within ``TOLERANCE``); a move of zero length is one sample at rest."""
    if len(traj.t) < 2:
        return
    sl = robot.limits.slider
    grow = DT * (1 + TOLERANCE)
    assert np.abs(np.diff(traj.q, axis=0)).max() <= sl.velocity * grow
    assert np.abs(np.diff(traj.qd, axis=0)).max() <= sl.acceleration * grow
    assert np.abs(np.diff(traj.qdd, axis=0)).max() <= sl.jerk * grow
