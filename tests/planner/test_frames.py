"""Tool and work frames: the pose algebra against 4×4 homogeneous matrices built here, the
rigid-body motion relations against finite differences, and point-to-point moves in frames
against the forward kinematics of the commanded sliders.

The geometry of the checks is the test's own (elementary rotations and 4×4 products in plain
numpy), not ``planner.frames``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control import UnreachableError
from control.pose import Pose
from control.screws import exp_so3
from planner.frames import (
    Frames,
    plan_ptp_in_frames,
    platform_motion,
    platforms_from_tools,
    relative_target,
    relative_targets,
    shift_motion,
    tool_pose,
    tool_state,
    tools_from_platforms,
)
from planner.limits import TOLERANCE
from planner.ptp import plan_ptp
from planner.trajectory import PlatformState
from tests.geometry import (
    angle_between,
    fk_hom,
    hom,
    hom_of,
    platform_of_tool,
    rot,
    rotvec_of,
    rpy_of,
)
from tests.planner.common import BRAKE_FIRST_START, BRAKE_FIRST_TARGET, HOME, ROBOT

# --- strategies --------------------------------------------------------------------------

small = st.floats(-0.3, 0.3)
angle = st.floats(-np.pi, np.pi)


@st.composite
def poses(draw: st.DrawFn, reach: float = 0.3, turn: float = np.pi) -> Pose:
    p = [draw(st.floats(-reach, reach)) for _ in range(3)]
    a = [draw(st.floats(-turn, turn)) for _ in range(2)]
    pitch = draw(st.floats(-1.4, 1.4))  # away from gimbal lock: rpy round trips
    return Pose((p[0], p[1], p[2]), (a[0], pitch, a[1]))


@st.composite
def frames(draw: st.DrawFn) -> Frames:
    return Frames(tool=draw(poses(0.2)), work=draw(poses(0.5)))


# --- pose algebra ------------------------------------------------------------------------


@settings(max_examples=100, deadline=None)
@given(frames(), st.lists(poses(), min_size=1, max_size=5))
def test_platform_poses_are_the_composed_transforms(fr: Frames, tools: list[Pose]) -> None:
    """platforms_from_tools = g_bw g_wt g_pt⁻¹, and tools_from_platforms undoes it."""
    p = np.array([t.position for t in tools])
    R = np.array([rot(t.rpy) for t in tools])
    pp, Rp = platforms_from_tools(fr, p, R)
    for k, t in enumerate(tools):
        g = platform_of_tool(fr.tool, fr.work, hom_of(t))
        np.testing.assert_allclose(pp[k], g[:3, 3], atol=1e-14)
        np.testing.assert_allclose(Rp[k], g[:3, :3], atol=1e-14)
    p2, R2 = tools_from_platforms(fr, pp, Rp)
    np.testing.assert_allclose(p2, p, atol=1e-14)
    np.testing.assert_allclose(R2, R, atol=1e-14)


@settings(max_examples=50, deadline=None)
@given(frames(), poses())
def test_tool_pose_of_a_platform_pose(fr: Frames, platform: Pose) -> None:
    """g_wt = g_bw⁻¹ g_bp g_pt, as a Pose."""
    g = np.linalg.inv(hom_of(fr.work)) @ hom_of(platform) @ hom_of(fr.tool)
    t = tool_pose(fr, platform)
    np.testing.assert_allclose(t.position, g[:3, 3], atol=1e-14)
    np.testing.assert_allclose(rot(t.rpy), g[:3, :3], atol=1e-13)


@settings(max_examples=50, deadline=None)
@given(poses(), poses(0.05, 0.2))
def test_relative_targets_add_in_work_axes(now: Pose, delta: Pose) -> None:
    """p = p_now + Δp, R = R(Δrpy) R_now."""
    p, R = relative_targets(now.position, rot(now.rpy), delta.as_array())
    np.testing.assert_allclose(p[0], np.add(now.position, delta.position), atol=1e-15)
    np.testing.assert_allclose(R[0], rot(delta.rpy) @ rot(now.rpy), atol=1e-14)


def test_identity_frames_change_nothing() -> None:
    fr = Frames()
    assert fr.is_identity
    p, R = np.array([[0.1, -0.2, 0.3]]), rot((0.1, 0.2, 0.3))[None]
    pp, Rp = platforms_from_tools(fr, p, R)
    np.testing.assert_array_equal(pp, p)
    np.testing.assert_allclose(Rp, R, atol=0)


# --- motion relations --------------------------------------------------------------------


def _derivatives(f: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First three derivatives at the middle of 7 samples f[k + 3] = f(t + kh), k = −3…3
    (central stencils of order 6, 6 and 4)."""
    d1 = (-f[0] + 9 * f[1] - 45 * f[2] + 45 * f[4] - 9 * f[5] + f[6]) / (60 * h)
    d2 = (2 * f[0] - 27 * f[1] + 270 * f[2] - 490 * f[3] + 270 * f[4] - 27 * f[5] + 2 * f[6]) / (
        180 * h * h
    )
    d3 = (f[0] - 8 * f[1] + 13 * f[2] - 13 * f[4] + 8 * f[5] - f[6]) / (8 * h**3)
    return d1, d2, d3


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=9, max_size=9),
    st.lists(st.floats(-0.5, 0.5), min_size=9, max_size=9),
    st.lists(small, min_size=3, max_size=3),
)
def test_shift_motion_against_finite_differences(
    c_phi: list[float], c_p: list[float], r_body: list[float]
) -> None:
    """A rigid motion R(t) = exp(φ(t)), p_A(t) with quadratic φ and p_A: the velocity,
    acceleration and jerk of B = p_A + R r_b by finite differences of p_B match
    shift_motion of A's motion, with ω, ω̇, ω̈ by finite differences of Ṙ Rᵀ."""
    a = np.array(c_phi).reshape(3, 3)
    b = np.array(c_p).reshape(3, 3)
    rb = np.array(r_body)
    h = 1e-3

    def at(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tt = t[:, None]
        phi = a[0] * tt + a[1] * tt**2 + a[2] * tt**3
        pA = b[0] * tt + b[1] * tt**2 + b[2] * tt**3
        return pA, exp_so3(phi)

    t0 = 0.3
    ks = np.arange(-3, 4)
    # ω(t) = vee(Ṙ Rᵀ) at t0 + jh (j = −3…3), each Ṙ by its own 7-point stencil
    ts = t0 + (ks[:, None] + ks[None, :] * 1e-1) * h  # inner spacing h/10 for Ṙ
    _, Rs = at(ts.ravel())
    Rs = Rs.reshape(7, 7, 3, 3)
    Rdot = _derivatives(np.moveaxis(Rs, 1, 0), h * 1e-1)[0]  # (7, 3, 3)
    W = Rdot @ np.transpose(Rs[:, 3], (0, 2, 1))
    omega = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1)  # (7, 3)
    w = omega[3]
    wd, wdd, _ = _derivatives(omega, h)
    pA, R = at(t0 + ks * h)
    vA, aA, jA = _derivatives(pA, h)
    pB = pA + R @ rb
    vB, aB, jB = _derivatives(pB, h)
    r = R[3] @ rb
    tw, ac, jk = shift_motion(
        r[None],
        np.concatenate([vA, w])[None],
        np.concatenate([aA, wd])[None],
        np.concatenate([jA, wdd])[None],
    )
    np.testing.assert_allclose(tw[0, :3], vB, atol=1e-7)
    np.testing.assert_allclose(ac[0, :3], aB, atol=1e-5)
    np.testing.assert_allclose(jk[0, :3], jB, atol=1e-3)
    np.testing.assert_array_equal(tw[0, 3:], w)


@settings(max_examples=50, deadline=None)
@given(
    frames(),
    poses(),
    *(st.lists(st.floats(-2.0, 2.0), min_size=6, max_size=6) for _ in range(2)),
)
def test_tool_state_and_platform_motion_are_inverse(
    fr: Frames, platform: Pose, twist: list[float], accel: list[float]
) -> None:
    """The platform's state → the tool's (tool_state) → the platform's (platform_motion)."""
    s = PlatformState(np.array(platform.position), rot(platform.rpy), np.array(twist),
                      np.array(accel))  # fmt: skip
    ts = tool_state(fr, s)
    g = hom_of(platform) @ hom_of(fr.tool)
    np.testing.assert_allclose(ts.position, g[:3, 3], atol=1e-14)
    np.testing.assert_allclose(ts.rotation, g[:3, :3], atol=1e-14)
    p, R, tw, ac, _ = platform_motion(
        fr, ts.position[None], ts.rotation[None], ts.twist[None], ts.accel[None], np.zeros((1, 6))
    )
    np.testing.assert_allclose(p[0], s.position, atol=1e-14)
    np.testing.assert_allclose(R[0], s.rotation, atol=1e-14)
    np.testing.assert_allclose(tw[0], s.twist, atol=1e-13)
    np.testing.assert_allclose(ac[0], s.accel, atol=1e-12)


# --- point-to-point moves in frames ------------------------------------------------------


def _tool_points_by_fk(traj, fr: Frames, every: int = 1) -> np.ndarray:
    """The tool origin in base coordinates from FK of the commanded sliders, g_bp · p_t."""
    pt = np.array([*fr.tool.position, 1.0])
    return np.array([(fk_hom(q) @ pt)[:3] for q in traj.q[::every]])


@pytest.mark.parametrize(
    ("tool", "turn"),
    [
        (Pose((0.1, 0.0, 0.0)), (0.0, 0.0, 0.08)),
        (Pose((0.0, 0.0, -0.1), (0.3, 0.0, 0.0)), (0.05, -0.04, 0.06)),
        (Pose((0.06, -0.06, 0.05)), (-0.06, 0.05, 0.0)),
    ],
)
def test_rotation_about_the_tool_point_keeps_it_fixed(tool: Pose, turn: tuple) -> None:
    """A rotation-only move about a tool point 0.1 m off the platform origin: FK of every
    commanded slider vector puts the tool point where it was, ≤ 1e-9 m."""
    fr = Frames(tool=tool)
    start = PlatformState.at_rest(ROBOT.home)
    g_bt0 = hom_of(ROBOT.home) @ hom_of(tool)  # work = base
    target_R = rot(turn) @ g_bt0[:3, :3]  # turned about base axes through the tool point
    target = Pose(tuple(g_bt0[:3, 3]), tuple(rpy_of(target_R)))
    traj = plan_ptp_in_frames(ROBOT, start, target, fr)
    assert traj.limits.ok and traj.duration > 0.1
    assert np.linalg.norm(np.diff(traj.position, axis=0), axis=1).sum() > 0.002  # it moved
    pts = _tool_points_by_fk(traj, fr)
    assert np.abs(pts - g_bt0[:3, 3]).max() <= 1e-9
    g_end = fk_hom(traj.q[-1]) @ hom_of(tool)
    assert angle_between(g_end[:3, :3], target_R) <= 1e-9
    # the rotation runs on the geodesic: every sample's R Rᵀ(start) about one fixed axis
    axis = rotvec_of(target_R @ g_bt0[:3, :3].T)
    for q in traj.q[:: max(1, len(traj.q) // 20)]:
        g = fk_hom(q) @ hom_of(tool)
        v = rotvec_of(g[:3, :3] @ g_bt0[:3, :3].T)
        assert np.linalg.norm(np.cross(v, axis)) <= 1e-9


FRAMES = Frames(
    tool=Pose((0.02, -0.05, -0.08), (0.2, -0.1, 0.5)),
    work=Pose((0.3, -0.1, 0.05), (0.01, -0.02, 1.2)),
)


def test_a_work_frame_target_lands_where_the_frame_says() -> None:
    """Target g_wt: FK of the last commanded sliders is g_bw g_wt g_pt⁻¹ (≤ 1e-9), and the
    tool origin runs on the straight line in base coordinates."""
    start = PlatformState.at_rest(ROBOT.home)
    g_wt0 = np.linalg.inv(hom_of(FRAMES.work)) @ hom_of(ROBOT.home) @ hom_of(FRAMES.tool)
    g_wt = g_wt0 @ hom((0.01, 0.02, -0.015), rot((0.03, -0.02, 0.04)))
    target = Pose(tuple(g_wt[:3, 3]), tuple(rpy_of(g_wt[:3, :3])))
    traj = plan_ptp_in_frames(ROBOT, start, target, FRAMES)
    assert traj.limits.ok
    g_bp = platform_of_tool(FRAMES.tool, FRAMES.work, g_wt)
    g_end = fk_hom(traj.q[-1])
    np.testing.assert_allclose(g_end[:3, 3], g_bp[:3, 3], atol=1e-9)
    assert angle_between(g_end[:3, :3], g_bp[:3, :3]) <= 1e-9
    pts = _tool_points_by_fk(traj, FRAMES, every=10)
    a, b = pts[0], (hom_of(FRAMES.work) @ g_wt)[:3, 3]
    u = (b - a) / np.linalg.norm(b - a)
    off = pts - a
    assert np.abs(off - np.outer(off @ u, u)).max() <= 1e-9
    assert np.abs(traj.twist[-1]).max() < 1e-12


def test_a_relative_move_adds_what_it_says() -> None:
    """From a commanded start g_wt,now: the end's tool pose in the work frame (FK of the
    sliders) is p_now + Δp, R(Δrpy) R_now."""
    start_pose = Pose.from_array(HOME + [0.01, -0.02, 0.01, 0.02, 0.0, -0.03])
    start = PlatformState.at_rest(start_pose)
    delta = Pose((-0.015, 0.01, 0.02), (0.0, 0.04, -0.05))
    target = relative_target(FRAMES, start, delta)
    traj = plan_ptp_in_frames(ROBOT, start, target, FRAMES)
    assert traj.limits.ok
    g_now = np.linalg.inv(hom_of(FRAMES.work)) @ hom_of(start_pose) @ hom_of(FRAMES.tool)
    g_end = np.linalg.inv(hom_of(FRAMES.work)) @ fk_hom(traj.q[-1]) @ hom_of(FRAMES.tool)
    np.testing.assert_allclose(g_end[:3, 3], g_now[:3, 3] + delta.position, atol=1e-9)
    assert angle_between(g_end[:3, :3], rot(delta.rpy) @ g_now[:3, :3]) <= 1e-9


def test_identity_frames_are_plan_ptp() -> None:
    start = PlatformState.at_rest(ROBOT.home)
    target = Pose.from_array(HOME + [0.02, 0.01, -0.01, 0.03, 0.0, 0.02])
    a = plan_ptp_in_frames(ROBOT, start, target, Frames())
    b = plan_ptp(ROBOT, start, target)
    np.testing.assert_array_equal(a.q, b.q)


def test_the_platform_limits_bind_the_platform_not_the_tool() -> None:
    """A roll about a pivot 1 m below the platform: the platform origin moves at ω × r,
    accelerates at ω̇ × r + ω × (ω × r), so the move is slowed until the platform's own
    translational limits hold (the tool's alone would allow more), and the pivot stays put."""
    fr = Frames(tool=Pose((0.0, 0.0, -1.0)))
    start = PlatformState.at_rest(ROBOT.home)
    t0 = tool_pose(fr, ROBOT.home)
    target = Pose(t0.position, (0.05, 0.0, 0.0))
    traj = plan_ptp_in_frames(ROBOT, start, target, fr)
    assert traj.limits.ok
    lim = ROBOT.limits.platform
    assert np.linalg.norm(traj.twist[:, :3], axis=1).max() <= lim.velocity * (1 + TOLERANCE)
    assert np.linalg.norm(traj.accel[:, :3], axis=1).max() <= lim.acceleration * (1 + TOLERANCE)
    assert float(traj.info["time_scale"]) < 1.0
    assert traj.binding_limit in ("platform_velocity", "platform_acceleration", "platform_jerk")
    pts = _tool_points_by_fk(traj, fr, every=25)
    assert np.abs(pts - np.array(t0.position)).max() <= 1e-9


def test_a_retarget_from_a_moving_state_is_continuous_and_arrives() -> None:
    """From the middle of a platform move, a tool-frame target: the new plan starts at the
    commanded state exactly and ends at rest on the target."""
    first = plan_ptp(
        ROBOT,
        PlatformState.at_rest(ROBOT.home),
        Pose.from_array(HOME + [0.03, 0.0, 0.0, 0.0, 0.0, 0.0]),
    )
    s = first.state(len(first.t) // 3)
    target = tool_pose(FRAMES, Pose.from_array(HOME + [-0.01, 0.02, 0.0, 0.0, 0.03, 0.0]))
    traj = plan_ptp_in_frames(ROBOT, s, target, FRAMES)
    assert traj.limits.ok
    np.testing.assert_allclose(traj.position[0], s.position, atol=1e-12)
    np.testing.assert_allclose(traj.twist[0], s.twist, atol=1e-9)
    np.testing.assert_allclose(traj.accel[0], s.accel, atol=1e-7)
    end = tool_pose(FRAMES, traj.state(len(traj.t) - 1).pose)
    np.testing.assert_allclose(end.position, target.position, atol=1e-9)
    assert np.abs(traj.twist[-1]).max() < 1e-12


def test_an_unreachable_tool_target_names_the_target() -> None:
    fr = Frames(tool=Pose((0.0, 0.0, -0.1)))
    t0 = tool_pose(fr, ROBOT.home)
    with pytest.raises(UnreachableError, match="target"):
        plan_ptp_in_frames(
            ROBOT, PlatformState.at_rest(ROBOT.home), Pose(t0.position, (0.0, 0.0, 1.2)), fr
        )


def test_a_retarget_no_time_scaling_can_fix_brakes_first_in_frames_too() -> None:
    """The state whose synchronized retarget breaks the platform acceleration norm for
    every time scale (``BRAKE_FIRST_START``, test_ptp's), with the pivot 50 mm below the
    platform: the platform brakes to rest first, then the tool moves; the plan starts in
    the state, keeps every limit and puts the tool on target."""
    start, platform_target = BRAKE_FIRST_START, BRAKE_FIRST_TARGET
    fr = Frames(tool=Pose((0.0, 0.0, -0.05)))
    traj = plan_ptp_in_frames(ROBOT, start, tool_pose(fr, platform_target), fr)
    assert float(traj.info["via_stop"]) > 0
    assert traj.limits.ok
    np.testing.assert_allclose(traj.twist[0], start.twist, atol=1e-12)
    g_end = fk_hom(traj.q[-1])
    np.testing.assert_allclose(g_end[:3, 3], platform_target.position, atol=1e-9)
    assert angle_between(g_end[:3, :3], rot(platform_target.rpy)) <= 1e-9
