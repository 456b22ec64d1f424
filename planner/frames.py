"""Tool and work frames: motion requests in the user's frames, limits on the platform.

A request may name a **tool frame** T (a pose in platform coordinates, default the platform
frame; its origin is the pivot point) and a **work frame** W (a pose in base coordinates,
default the base frame). Its poses are then the tool frame's pose in the work frame,
g_wt, and the platform pose the robot takes follows from composing rigid transforms
(Murray, Li, Sastry (1994), §2.3.1, ``g_ac = g_ab g_bc``):

.. math::
    g_{bp} = g_{bw}\\, g_{wt}\\, g_{pt}^{-1}:\\qquad
    R_{bp} = R_w R\\, R_t^\\top,\\qquad p_{bp} = p_w + R_w p - R_{bp}\\, p_t

with (p, R) = g_wt, (p_w, R_w) = g_bw and (p_t, R_t) = g_pt. The inverse is
R = R_wᵀ R_bp R_t, p = R_wᵀ (p_bp + R_bp p_t − p_w).

Motion of two points of one rigid body (Murray, Li, Sastry §2.4; the same relation as
:func:`planner.limits.slider_jerk`): with r the vector from point A to point B, fixed in
the body, ṙ = ω × r, so

.. math::
    v_B = v_A + \\omega \\times r,\\qquad
    a_B = a_A + \\dot\\omega \\times r + \\omega \\times (\\omega \\times r),

    j_B = j_A + \\ddot\\omega \\times r + 2\\,\\dot\\omega \\times (\\omega \\times r)
          + \\omega \\times (\\dot\\omega \\times r)
          + \\omega \\times (\\omega \\times (\\omega \\times r)),

and ω, ω̇, ω̈ are the same for every point. Twists here are ``[v; ω]`` in base
coordinates, v the velocity of the named point (the platform origin or the tool origin),
like the rest of the planner.

A point-to-point move in frames carries the **tool origin** on a straight line and turns
the tool frame along a geodesic about it (:func:`plan_ptp_in_frames`): the ruckig move of
:mod:`planner.ptp` is planned for the tool frame in base coordinates and every sample is
mapped to the platform by the relations above before the inverse kinematics, the
feedforward and the check of every limit (which still apply to the platform and the
sliders). A straight line or a geodesic in the work frame is one in the base frame: g_bw
is constant.

Batches have the batch axis first: positions (N, 3), rotations (N, 3, 3), twists (N, 6).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np
from numpy.typing import ArrayLike, NDArray

from control.errors import InvalidRequestError
from control.kinematics import inverse_kinematics, require_reachable
from control.pose import Pose, matrix_from_rpy, rpy_from_matrix
from control.robot import Robot
from planner.ptp import MotionLimits, plan_frame_move, plan_or_brake_first, plan_ptp
from planner.trajectory import PlatformState, Trajectory

Array = NDArray[np.float64]

IDENTITY = Pose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@dataclass(frozen=True)
class Frames:
    """The tool frame in platform coordinates and the work frame in base coordinates.

    Both default to the identity: then a pose of the tool in the work frame is the
    platform pose in the base frame, as without frames.
    """

    tool: Pose = IDENTITY  # g_pt: tool frame in platform coordinates [m, rad]
    work: Pose = IDENTITY  # g_bw: work frame in base coordinates [m, rad]

    @property
    def is_identity(self) -> bool:
        return self.tool == IDENTITY and self.work == IDENTITY

    @property
    def tool_position(self) -> Array:
        """p_t (3,): the tool origin (pivot point) in platform coordinates [m]."""
        return np.array(self.tool.position, dtype=float)

    @property
    def tool_rotation(self) -> Array:
        """R_t (3, 3): the tool axes in platform coordinates."""
        return matrix_from_rpy(np.array(self.tool.rpy))

    @property
    def work_position(self) -> Array:
        """p_w (3,): the work frame's origin in base coordinates [m]."""
        return np.array(self.work.position, dtype=float)

    @property
    def work_rotation(self) -> Array:
        """R_w (3, 3): the work axes in base coordinates."""
        return matrix_from_rpy(np.array(self.work.rpy))


def _batch(position: ArrayLike, rotation: ArrayLike) -> tuple[Array, Array]:
    """Positions (N, 3) and rotations (N, 3, 3), a single pose becoming N = 1."""
    p = np.asarray(position, dtype=float)
    R = np.asarray(rotation, dtype=float)
    if p.ndim == 1:
        p, R = p[None], R[None]
    if p.ndim != 2 or p.shape[1] != 3 or R.shape != (len(p), 3, 3):
        raise InvalidRequestError(
            f"poses: expected positions (N, 3), rotations (N, 3, 3), got {p.shape}, {R.shape}"
        )
    return p, R


# --- poses ------------------------------------------------------------------------------


def tools_in_base(frames: Frames, position: ArrayLike, rotation: ArrayLike) -> tuple[Array, Array]:
    """Tool frame in base coordinates, g_bt = g_bw g_wt, from the tool in the work frame.

    p_bt = p_w + R_w p, R_bt = R_w R. Shapes (N, 3), (N, 3, 3) → the same.
    """
    p, R = _batch(position, rotation)
    Rw = frames.work_rotation
    return frames.work_position + p @ Rw.T, Rw @ R


def tools_in_work(frames: Frames, position: ArrayLike, rotation: ArrayLike) -> tuple[Array, Array]:
    """Inverse of :func:`tools_in_base`: g_wt = g_bw⁻¹ g_bt,
    p = R_wᵀ (p_bt − p_w), R = R_wᵀ R_bt."""
    p, R = _batch(position, rotation)
    Rw = frames.work_rotation
    return (p - frames.work_position) @ Rw, Rw.T @ R


def platforms_from_tools_in_base(
    frames: Frames, position: ArrayLike, rotation: ArrayLike
) -> tuple[Array, Array]:
    """Platform in base coordinates, g_bp = g_bt g_pt⁻¹, from the tool frame in base.

    R_bp = R_bt R_tᵀ, p_bp = p_bt − R_bp p_t.
    """
    p, R = _batch(position, rotation)
    Rp = R @ frames.tool_rotation.T
    return p - Rp @ frames.tool_position, Rp


def tools_in_base_from_platforms(
    frames: Frames, position: ArrayLike, rotation: ArrayLike
) -> tuple[Array, Array]:
    """Inverse of :func:`platforms_from_tools_in_base`: g_bt = g_bp g_pt,
    p_bt = p_bp + R_bp p_t, R_bt = R_bp R_t."""
    p, R = _batch(position, rotation)
    return p + R @ frames.tool_position, R @ frames.tool_rotation


def platforms_from_tools(
    frames: Frames, position: ArrayLike, rotation: ArrayLike
) -> tuple[Array, Array]:
    """Platform poses in the base frame (N, 3), (N, 3, 3) from tool poses in the work frame.

    .. math:: g_{bp} = g_{bw}\\, g_{wt}\\, g_{pt}^{-1}
    """
    return platforms_from_tools_in_base(frames, *tools_in_base(frames, position, rotation))


def tools_from_platforms(
    frames: Frames, position: ArrayLike, rotation: ArrayLike
) -> tuple[Array, Array]:
    """Tool poses in the work frame (N, 3), (N, 3, 3) from platform poses in the base frame.

    .. math:: g_{wt} = g_{bw}^{-1}\\, g_{bp}\\, g_{pt}
    """
    return tools_in_work(frames, *tools_in_base_from_platforms(frames, position, rotation))


def platform_pose(frames: Frames, tool_in_work: Pose) -> Pose:
    """The platform pose in the base frame of one tool pose in the work frame."""
    p, R = platforms_from_tools(frames, tool_in_work.position, tool_in_work.rotation)
    return Pose.from_array([*p[0], *rpy_from_matrix(R[0])])


def tool_pose(frames: Frames, platform: Pose) -> Pose:
    """The tool pose in the work frame of one platform pose in the base frame."""
    p, R = tools_from_platforms(frames, platform.position, platform.rotation)
    return Pose.from_array([*p[0], *rpy_from_matrix(R[0])])


# --- relative targets ------------------------------------------------------------------


def relative_targets(
    position: ArrayLike, rotation: ArrayLike, delta: ArrayLike
) -> tuple[Array, Array]:
    """Targets of relative moves: p = p_now + Δp, R = R(Δrpy) · R_now.

    ``position`` (N, 3) and ``rotation`` (N, 3, 3) are the tool frame's commanded poses in
    the work frame at the moves' start; ``delta`` (N, 6) = [Δx, Δy, Δz, Δroll, Δpitch,
    Δyaw] are displacements in work axes (R(Δrpy) = Rz(Δyaw) Ry(Δpitch) Rx(Δroll),
    pre-multiplied: the rotation turns the tool about work axes through the tool origin,
    which stays where it is when Δp = 0).
    """
    p, R = _batch(position, rotation)
    d = np.asarray(delta, dtype=float).reshape(-1, 6)
    if len(d) != len(p):
        raise InvalidRequestError(f"delta: expected shape ({len(p)}, 6), got {d.shape}")
    return p + d[:, :3], matrix_from_rpy(d[:, 3:]) @ R


def relative_target(frames: Frames, start: PlatformState, delta: Pose) -> Pose:
    """The tool-in-work target of a relative move from the commanded platform ``start``.

    ``delta`` is read as the displacement (Δp, Δrpy) of :func:`relative_targets`; the result
    is an absolute target for :func:`plan_ptp_in_frames` with the same ``frames``.
    """
    p_now, R_now = tools_from_platforms(frames, start.position, start.rotation)
    p, R = relative_targets(p_now, R_now, delta.as_array()[None])
    return Pose.from_array([*p[0], *rpy_from_matrix(R[0])])


# --- motion ----------------------------------------------------------------------------


def shift_motion(
    offset: ArrayLike, twist: ArrayLike, accel: ArrayLike, jerk: ArrayLike
) -> tuple[Array, Array, Array]:
    """Twist, acceleration and jerk (N, 6) of the body-fixed point B = A + r, from A's.

    ``offset`` (N, 3) is r = p_B − p_A in base coordinates; ``twist`` = [v_A; ω],
    ``accel`` = [a_A; ω̇], ``jerk`` = [j_A; ω̈] (N, 6). Relations (module docstring):
    v_B = v_A + ω × r, a_B = a_A + ω̇ × r + ω × (ω × r),
    j_B = j_A + ω̈ × r + 2 ω̇ × (ω × r) + ω × (ω̇ × r) + ω × (ω × (ω × r)).
    """
    r = np.asarray(offset, dtype=float)
    tw, ac, jk = (np.asarray(x, dtype=float) for x in (twist, accel, jerk))
    w, wd, wdd = tw[:, 3:], ac[:, 3:], jk[:, 3:]
    wxr = np.cross(w, r)
    wdxr = np.cross(wd, r)
    v = tw[:, :3] + wxr
    a = ac[:, :3] + wdxr + np.cross(w, wxr)
    j = (
        jk[:, :3]
        + np.cross(wdd, r)
        + 2 * np.cross(wd, wxr)
        + np.cross(w, wdxr)
        + np.cross(w, np.cross(w, wxr))
    )
    return (
        np.concatenate([v, w], axis=1),
        np.concatenate([a, wd], axis=1),
        np.concatenate([j, wdd], axis=1),
    )


def platform_motion(
    frames: Frames,
    position: ArrayLike,
    rotation: ArrayLike,
    twist: ArrayLike,
    accel: ArrayLike,
    jerk: ArrayLike,
) -> tuple[Array, Array, Array, Array, Array]:
    """Platform samples from tool-frame samples, both in base coordinates.

    ``position`` (N, 3), ``rotation`` (N, 3, 3): g_bt; ``twist``, ``accel``, ``jerk``
    (N, 6) of the tool origin. Returns the platform's position, rotation, twist,
    acceleration and jerk (g_bp = g_bt g_pt⁻¹ and :func:`shift_motion` with
    r = p_bp − p_bt = −R_bp p_t).
    """
    p_bp, R_bp = platforms_from_tools_in_base(frames, position, rotation)
    r = -(R_bp @ frames.tool_position)
    return (p_bp, R_bp, *shift_motion(r, twist, accel, jerk))


def tool_state(frames: Frames, state: PlatformState) -> PlatformState:
    """The tool frame's state in base coordinates (position, rotation g_bt, twist and
    acceleration of the tool origin) from the platform's: g_bt = g_bp g_pt and
    :func:`shift_motion` with r = p_bt − p_bp = R_bp p_t."""
    p, R = tools_in_base_from_platforms(frames, state.position, state.rotation)
    r = state.rotation @ frames.tool_position
    tw, ac, _ = shift_motion(r[None], state.twist[None], state.accel[None], np.zeros((1, 6)))
    return PlatformState(p[0], R[0], tw[0], ac[0])


# --- point-to-point moves --------------------------------------------------------------


def plan_ptp_in_frames(
    robot: Robot,
    start_state: PlatformState,
    target_tool_in_work: Pose,
    frames: Frames | None = None,
    *,
    speed: float = 1.0,
    dt: float = 1e-3,
    model: str = "complete",
) -> Trajectory:
    """A jerk-limited move from ``start_state`` (the platform's commanded state, any) to
    rest with the tool frame at ``target_tool_in_work`` (g_wt).

    The tool origin runs on the straight line to its target and the tool frame turns about
    it along the geodesic (ruckig's phase-synchronized move in the tool's coordinates
    [p_bt; φ], R_bt = exp(φ) R_bt0, exactly as :func:`planner.ptp.plan_ptp` does for the
    platform origin); a rotation-only move keeps the tool origin fixed in space. Each
    sample goes to the platform by :func:`platform_motion` and then through the inverse
    kinematics, the feedforward and the check of every limit: the platform limits bind the
    platform's own motion (v_p = v_t + ω × r), not the tool's. When a limit is broken the
    move is slowed by a uniform time scaling and replanned, as in :mod:`planner.ptp`; from
    a moving start that cannot be retargeted within the limits the platform first stops
    (:func:`planner.ptp.plan_stop`, which does not follow the frames) and the tool move
    starts from rest there.

    With identity frames this is :func:`planner.ptp.plan_ptp`. Raises
    :class:`UnreachableError` / :class:`SingularError` (target or a sample on the way,
    naming the time), :class:`LimitViolationError`, :class:`PlanningFailedError`.
    """
    frames = frames or Frames()
    if frames.is_identity:
        return plan_ptp(robot, start_state, target_tool_in_work, speed=speed, dt=dt, model=model)
    p_bt, R_bt = tools_in_base(frames, target_tool_in_work.position, target_tool_in_work.rotation)
    p_bp, R_bp = platforms_from_tools_in_base(frames, p_bt, R_bt)
    require_reachable(inverse_kinematics(robot, p_bp, R_bp), what="target")
    return plan_or_brake_first(
        robot,
        start_state,
        lambda s: _tool_move(robot, s, p_bt[0], R_bt[0], frames, speed, dt, model),
        dt=dt,
        model=model,
    )


def _tool_move(
    robot: Robot,
    start: PlatformState,
    p_target: Array,
    R_target: Array,
    frames: Frames,
    speed: float,
    dt: float,
    model: str,
) -> Trajectory:
    """ptp's move with the ruckig coordinates those of the tool frame in base,
    [p_bt; φ] with R_bt = exp(φ) R_bt0, and every sample mapped to the platform; the tool
    origin's distance from the platform's lengthens the longest move it may plan
    (:func:`planner.ptp.max_duration`)."""
    return plan_frame_move(
        robot,
        tool_state(frames, start),
        (p_target, R_target),
        MotionLimits.of(robot, speed),
        what="tool's straight line",
        to_platform=partial(platform_motion, frames),
        lever=float(np.linalg.norm(frames.tool_position)),
        dt=dt,
        model=model,
    )


__all__ = [
    "IDENTITY",
    "Frames",
    "plan_ptp_in_frames",
    "platform_motion",
    "platform_pose",
    "platforms_from_tools",
    "platforms_from_tools_in_base",
    "relative_target",
    "relative_targets",
    "shift_motion",
    "tool_pose",
    "tool_state",
    "tools_from_platforms",
    "tools_in_base",
    "tools_in_base_from_platforms",
    "tools_in_work",
]
