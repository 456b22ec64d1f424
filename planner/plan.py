"""One entry point from a validated motion request to a trajectory."""

from __future__ import annotations

import numpy as np

from control.robot import Robot
from planner.frames import Frames, plan_ptp_in_frames, platform_pose, relative_target
from planner.ptp import plan_stop
from planner.request import MotionRequest
from planner.trajectory import PlatformState, Trajectory

#: Below this distance [m] and angle [rad] a path's first waypoint counts as the start.
_SAME_POSE = (1e-6, 1e-6)


def frames_of(request: MotionRequest) -> Frames:
    """The request's tool and work frames (identity where it names none)."""
    f = Frames()
    return Frames(tool=request.tool or f.tool, work=request.work or f.work)


def plan(
    robot: Robot,
    request: MotionRequest,
    start: PlatformState | None = None,
    *,
    dt: float = 1e-3,
    model: str = "complete",
) -> Trajectory:
    """Plan ``request`` from ``start`` (default: at rest at the request's start, or home).

    Poses are the tool frame's in the work frame (:mod:`planner.frames`; identity frames
    when the request names none). A point-to-point move starts from any state; the tool
    origin runs on a straight line and the tool turns about it along a geodesic
    (:func:`planner.frames.plan_ptp_in_frames`); a relative move's target is
    :func:`planner.frames.relative_target` of the commanded ``start``. A path starts at
    rest: from a moving state the caller first stops (:func:`planner.ptp.plan_stop`) and
    plans the path from where the stop ends; each waypoint is mapped to its platform pose
    (:func:`planner.frames.platform_pose`) and the path interpolates the platform poses
    between them, so it follows the tool frame exactly only with the identity tool frame;
    a path whose first waypoint is not the start pose gets the start pose prepended. A
    timed trajectory is :func:`planner.timed.plan_timed` (never rescaled).

    With ``request.soft_limits`` set, a sample whose platform pose leaves the box is a
    :class:`~control.errors.LimitViolationError` (``limit`` "soft_limits", ``axis``,
    ``time``).
    """
    if start is None:
        start = PlatformState.at_rest(request.start or robot.home)
    traj = _plan(robot, request, start, dt, model)
    if request.soft_limits is not None:
        err = request.soft_limits.violation(
            traj.t, traj.position, traj.rotation, what=f"the {request.kind} motion"
        )
        if err is not None:
            raise err
    return traj


def _plan(
    robot: Robot, request: MotionRequest, start: PlatformState, dt: float, model: str
) -> Trajectory:
    frames = frames_of(request)
    if request.kind == "ptp":
        assert request.target is not None
        target = request.target
        if request.relative:
            target = relative_target(frames, start, target)
        return plan_ptp_in_frames(
            robot, start, target, frames, speed=request.speed, dt=dt, model=model
        )
    if request.kind == "trajectory":
        from planner.timed import plan_timed  # scipy loads only when a trajectory is planned

        return plan_timed(robot, start, request.times, request.poses, frames, dt=dt, model=model)
    from planner.path import plan_path  # toppra and osqp load only when a path is planned

    waypoints = [w if frames.is_identity else platform_pose(frames, w) for w in request.waypoints]
    first = waypoints[0]
    dp = np.linalg.norm(np.asarray(first.position) - start.position)
    dR = np.linalg.norm(first.rotation - start.rotation)
    if dp > _SAME_POSE[0] or dR > _SAME_POSE[1]:
        waypoints.insert(0, start.pose)
    return plan_path(robot, waypoints, speed=request.speed, dt=dt, model=model)


__all__ = ["frames_of", "plan", "plan_stop"]
