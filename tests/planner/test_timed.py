"""Timed trajectories: the given poses at the given times, C² and at rest at the end, every
limit checked on every sample and named with its time when broken, bad input refused.

The checks compose frames with the test's own numpy (``tests/geometry.py``) and use the
inverse and forward kinematics of ``control`` as the reference.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control import (
    InvalidRequestError,
    LimitViolationError,
    UnreachableError,
    inverse_kinematics,
)
from control.pose import Pose
from planner.frames import Frames
from planner.limits import TOLERANCE
from planner.ptp import plan_ptp
from planner.timed import MAX_POSES, grid_indices, interpolate, limit_violation, plan_timed
from planner.trajectory import PlatformState
from tests.geometry import (
    angle_between,
    exp_rotvec,
    fk_hom,
    hom,
    platform_of_tool,
    rpy_of,
    tool_of_platform,
)
from tests.planner.common import DT, HOME, ROBOT, assert_continuous, with_limits

FRAMES = Frames(
    tool=Pose((0.03, 0.02, -0.06), (0.1, 0.0, -0.4)),
    work=Pose((-0.2, 0.1, 0.0), (0.0, 0.02, 0.7)),
)
START = PlatformState.at_rest(ROBOT.home)


def pose_rows(gs: list[np.ndarray]) -> np.ndarray:
    return np.array([[*g[:3, 3], *rpy_of(g[:3, :3])] for g in gs])


def start_tool(fr: Frames, start: PlatformState = START) -> np.ndarray:
    return tool_of_platform(fr.tool, fr.work, hom(start.position, start.rotation))


def timed_poses(
    fr: Frames, offsets: np.ndarray, start: PlatformState = START
) -> tuple[np.ndarray, np.ndarray]:
    """Tool poses (K, 6) in the work frame: the start's, displaced by ``offsets`` (K, 6)
    [dx, dy, dz in work axes; rotation vector in work axes, pre-multiplied], and the
    matching platform poses g_bp (K, 4, 4), all by the test's own composition."""
    g0 = start_tool(fr, start)
    gs = []
    for o in offsets:
        R = exp_rotvec(o[3:]) @ g0[:3, :3]
        gs.append(hom(g0[:3, 3] + o[:3], R))
    return pose_rows(gs), np.array([platform_of_tool(fr.tool, fr.work, g) for g in gs])


@st.composite
def timed_inputs(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    """Grid times (0 first, gaps 0.4–0.8 s) and displacements from the start of up to 8 mm
    and 0.015 rad per axis: gentle enough for every limit (worst ratio 0.61 in 400 seeded
    draws)."""
    k = draw(st.integers(2, 7))
    gaps = [draw(st.integers(400, 800)) for _ in range(k - 1)]
    times = np.concatenate([[0.0], np.cumsum(gaps) * DT])
    offs = np.zeros((k, 6))
    for i in range(1, k):
        offs[i, :3] = [draw(st.floats(-0.008, 0.008)) for _ in range(3)]
        offs[i, 3:] = [draw(st.floats(-0.015, 0.015)) for _ in range(3)]
    return times, offs


@settings(max_examples=25, deadline=None)
@given(timed_inputs(), st.booleans())
def test_the_commanded_sliders_at_the_given_times_are_the_ik_of_the_poses(
    inputs: tuple[np.ndarray, np.ndarray], in_frames: bool
) -> None:
    """At each given time the commanded sliders equal the IK of the given pose (≤ 1e-6 m,
    in fact to rounding); the duration is the last time; the samples are the 1 ms grid;
    the motion ends at rest and is continuous."""
    times, offs = inputs
    fr = FRAMES if in_frames else Frames()
    poses, g_bp = timed_poses(fr, offs)
    traj = plan_timed(ROBOT, START, times, poses, fr)
    assert traj.kind == "trajectory"
    assert traj.duration == pytest.approx(times[-1], abs=1e-12)
    np.testing.assert_allclose(np.diff(traj.t), DT, atol=1e-12)
    idx = np.round(times / DT).astype(int)
    np.testing.assert_allclose(traj.t[idx], times, atol=1e-12)
    ik = inverse_kinematics(ROBOT, g_bp[:, :3, 3], g_bp[:, :3, :3])
    assert np.abs(traj.q[idx] - ik.sliders).max() <= 1e-9
    assert traj.limits.ok
    assert np.abs(traj.twist[-1]).max() < 1e-9 and np.abs(traj.accel[-1]).max() < 1e-7
    assert np.abs(traj.qd[-1]).max() < 1e-9
    assert_continuous(traj)


def test_the_poses_are_met_by_forward_kinematics_too() -> None:
    """FK of the commanded sliders at each given time is the platform pose the frames
    say (≤ 1e-9 m, 1e-9 rad)."""
    times = np.array([0.0, 0.5, 1.0, 1.6])
    offs = np.array(
        [[0, 0, 0, 0, 0, 0], [0.01, 0, 0.005, 0, 0.02, 0], [0.0, -0.01, 0.0, 0.01, 0, -0.02],
         [0.005, 0.005, -0.005, 0, 0, 0.01]]
    )  # fmt: skip
    poses, g_bp = timed_poses(FRAMES, offs)
    traj = plan_timed(ROBOT, START, times, poses, FRAMES)
    for k, t in enumerate(times):
        g = fk_hom(traj.q[round(t / DT)])
        np.testing.assert_allclose(g[:3, 3], g_bp[k][:3, 3], atol=1e-9)
        assert angle_between(g[:3, :3], g_bp[k][:3, :3]) <= 1e-9


def test_two_poses_from_rest_are_a_straight_line_about_the_tool_point() -> None:
    """From rest to one pose the interpolant is one quintic, the same normalized profile in
    every coordinate: a rotation-only move about the tool point keeps it fixed in FK of the
    commanded sliders (≤ 1e-9 m)."""
    fr = Frames(tool=Pose((0.1, 0.0, 0.0)))
    poses, _ = timed_poses(fr, np.array([[0, 0, 0, 0, 0, 0], [0, 0, 0, 0.03, -0.02, 0.05]]))
    traj = plan_timed(ROBOT, START, [0.0, 0.6], poses, fr)
    p0 = start_tool(fr)[:3, 3]
    tip = np.array([*fr.tool.position, 1.0])
    pts = np.array([(fk_hom(q) @ tip)[:3] for q in traj.q[::5]])
    assert np.abs(pts - p0).max() <= 1e-9
    assert np.abs(np.diff(traj.position, axis=0)).sum() > 1e-3  # the platform did move


def test_the_samples_rates_are_the_derivatives_of_the_samples() -> None:
    """Twist, acceleration and jerk (platform origin, base frame) against central
    differences of the sampled positions, rotations and rates (O(dt²))."""
    times = np.array([0.0, 0.4, 0.7, 1.1])
    offs = np.array(
        [[0, 0, 0, 0, 0, 0], [0.01, 0.01, 0, 0.02, 0, 0.03], [0.02, -0.01, 0.01, 0, 0.03, 0],
         [0.0, 0.0, 0.01, -0.02, 0.0, 0.01]]
    )  # fmt: skip
    poses, _ = timed_poses(FRAMES, offs)
    traj = plan_timed(ROBOT, START, times, poses, FRAMES)
    c = slice(1, -1)

    def d(x: np.ndarray) -> np.ndarray:
        return (x[2:] - x[:-2]) / (2 * DT)

    np.testing.assert_allclose(traj.twist[c, :3], d(traj.position), atol=2e-5)
    W = d(traj.rotation) @ np.transpose(traj.rotation[c], (0, 2, 1))
    w = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1)
    np.testing.assert_allclose(traj.twist[c, 3:], w, atol=2e-5)
    np.testing.assert_allclose(traj.accel[c], d(traj.twist), atol=2e-4)
    np.testing.assert_allclose(traj.jerk[c], d(traj.accel), atol=5e-3)


def test_from_a_moving_state_the_commands_are_continuous() -> None:
    """Starting mid-move: the first sample is the commanded state (pose, twist,
    acceleration) and every step stays within the next derivative's limit × dt."""
    first = plan_ptp(ROBOT, START, Pose.from_array(HOME + [0.0, 0.03, 0.0, 0.0, 0.0, 0.0]))
    s = first.state(len(first.t) // 2)
    assert np.abs(s.twist).max() > 0.01
    offs = np.array([[0, 0, 0, 0, 0, 0], [0.0, 0.02, 0.0, 0.0, 0.0, 0.0]])
    poses, g_bp = timed_poses(FRAMES, offs, start=s)
    traj = plan_timed(ROBOT, s, [0.0, 0.5], poses, FRAMES)
    assert traj.limits.ok
    np.testing.assert_allclose(traj.position[0], s.position, atol=1e-15)
    np.testing.assert_allclose(traj.rotation[0], s.rotation, atol=1e-15)
    np.testing.assert_allclose(traj.twist[0], s.twist, atol=1e-12)
    np.testing.assert_allclose(traj.accel[0], s.accel, atol=1e-9)
    joined_qd = np.concatenate([first.qd[: len(first.t) // 2 + 1], traj.qd[1:]])
    joined_qdd = np.concatenate([first.qdd[: len(first.t) // 2 + 1], traj.qdd[1:]])
    sl = ROBOT.limits.slider
    assert np.abs(np.diff(joined_qd, axis=0)).max() <= sl.acceleration * DT * (1 + TOLERANCE)
    assert np.abs(np.diff(joined_qdd, axis=0)).max() <= sl.jerk * DT * (1 + TOLERANCE)
    np.testing.assert_allclose(fk_hom(traj.q[-1])[:3, 3], g_bp[-1][:3, 3], atol=1e-9)


# --- limits -----------------------------------------------------------------------------


def test_a_too_fast_trajectory_names_the_limit_and_the_time() -> None:
    """Nothing is rescaled: with the platform's speed limit below the trajectory's peak the
    plan is a limit_violation naming platform_velocity and the first time it is broken."""
    times = np.array([0.0, 0.6])
    poses, _ = timed_poses(Frames(), np.array([[0, 0, 0, 0, 0, 0], [0, 0.03, 0, 0, 0, 0]]))
    ok = plan_timed(ROBOT, START, times, poses)
    speed = np.linalg.norm(ok.twist[:, :3], axis=1)
    slow = with_limits(ROBOT, "platform", velocity=0.8 * float(speed.max()))
    with pytest.raises(LimitViolationError, match=r"platform_velocity at t = 0\.\d{3} s") as e:
        plan_timed(slow, START, times, poses)
    err = e.value
    assert err.code == "limit_violation"
    first = int(np.argmax(speed > slow.limits.platform.velocity * (1 + TOLERANCE)))
    assert err.details["limit"] == "platform_velocity"
    assert err.details["time"] == pytest.approx(ok.t[first])
    assert err.details["ratio"] == pytest.approx(1 / 0.8, rel=1e-9)
    assert err.details["worst_time"] == pytest.approx(0.3, abs=DT)


def test_the_first_limit_broken_is_the_one_named() -> None:
    """A 50 mm move in 0.1 s breaks several limits; the reply names the one broken first
    (the jerk, at the very start of a quintic) and lists the others."""
    poses, _ = timed_poses(Frames(), np.array([[0, 0, 0, 0, 0, 0], [0, 0.05, 0, 0, 0, 0]]))
    with pytest.raises(LimitViolationError) as e:
        plan_timed(ROBOT, START, [0.0, 0.1], poses)
    d = e.value.details
    assert d["time"] == 0.0 and d["limit"] in ("platform_jerk", "slider_jerk")
    assert {"platform_velocity", "platform_acceleration", "platform_jerk"} <= set(d["limits"])


def test_an_unreachable_pose_is_named() -> None:
    offs = np.array([[0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0], [0, 0.4, 0, 0, 0, 0]])
    poses, _ = timed_poses(Frames(), offs)
    with pytest.raises(UnreachableError, match=r"poses\[2\]") as e:
        plan_timed(ROBOT, START, [0.0, 0.5, 2.0], poses)
    assert e.value.details["field"] == "poses[2]"
    assert e.value.details["index"] == 2 and e.value.details["time"] == 2.0


# --- bad input --------------------------------------------------------------------------

POSES2, _ = timed_poses(FRAMES, np.array([[0, 0, 0, 0, 0, 0], [0.01, 0, 0, 0, 0, 0]]))


@pytest.mark.parametrize(
    ("times", "poses", "field", "match"),
    [
        ([0.1, 0.5], POSES2, "times[0]", r"times\[0\]: expected 0"),
        ([0.0, 0.0], POSES2, "times[1]", r"times\[1\].*strictly increase"),
        ([0.0, -0.5], POSES2, "times[1]", r"times\[1\].*strictly increase"),
        ([0.0, 0.5005], POSES2, "times[1]", r"times\[1\].*control grid"),
        ([0.0, float("nan")], POSES2, "times[1]", r"times\[1\]: not finite"),
        ([0.0], POSES2[:1], "times", "2 to"),
        ([0.0, 0.5, 1.0], POSES2, "poses", "one pose per time"),
        ([[0.0, 0.5]], POSES2, "times", "2 to"),
        ([0.0, 500.0], POSES2, "times[1]", "over the limit"),
        ([0.0, 0.5], POSES2[:, :5], "poses", r"shape \(K, 6\)"),
        ([0.0, 0.5], [POSES2[0], [0, 0, np.inf, 0, 0, 0]], "poses[1]", r"poses\[1\]: not finite"),
        ([0.0, 0.5], [POSES2[0] + [2e-6, 0, 0, 0, 0, 0], POSES2[1]], "poses[0]", r"poses\[0\]"),
        ([0.0, 0.5], [POSES2[0] + [0, 0, 0, 0, 0, 2e-6], POSES2[1]], "poses[0]", r"poses\[0\]"),
    ],
)
def test_bad_input_is_an_invalid_request_naming_the_field(
    times: list[float], poses: np.ndarray, field: str, match: str
) -> None:
    with pytest.raises(InvalidRequestError, match=match) as e:
        plan_timed(ROBOT, START, times, poses, FRAMES)
    assert e.value.code == "invalid_request"
    assert e.value.details["field"] == field


def test_too_many_poses_are_refused_before_any_work() -> None:
    n = MAX_POSES + 1
    times = np.arange(n) * DT
    poses = np.tile(POSES2[0], (n, 1))
    with pytest.raises(InvalidRequestError, match=f"2 to {MAX_POSES}"):
        plan_timed(ROBOT, START, times, poses, FRAMES)


def test_a_first_pose_within_the_tolerance_is_the_start() -> None:
    """5e-7 m / 5e-7 rad from the start is the start: the plan starts exactly there."""
    near = POSES2.copy()
    near[0] += [5e-7, 0, 0, 0, 5e-7, 0]
    traj = plan_timed(ROBOT, START, [0.0, 0.5], near, FRAMES)
    np.testing.assert_allclose(traj.position[0], START.position, atol=1e-15)
    np.testing.assert_allclose(traj.rotation[0], START.rotation, atol=1e-15)


def test_poses_may_be_given_as_pose_objects() -> None:
    objs = [Pose.from_array(p) for p in POSES2]
    a = plan_timed(ROBOT, START, [0.0, 0.5], objs, FRAMES)
    b = plan_timed(ROBOT, START, [0.0, 0.5], POSES2, FRAMES)
    np.testing.assert_array_equal(a.q, b.q)


def test_off_grid_times_within_a_nanosecond_are_on_the_grid() -> None:
    traj = plan_timed(ROBOT, START, [0.0, 0.5 + 4e-10], POSES2, FRAMES)
    assert traj.duration == 0.5


# --- the interpolant --------------------------------------------------------------------


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.integers(1, 400), min_size=1, max_size=12),
    st.integers(0, 2**32 - 1),
)
def test_the_interpolant_passes_the_knots_and_is_clamped(gaps: list[int], seed: int) -> None:
    """Through every knot exactly (to rounding), the start's velocity and acceleration at
    t0, rest at the end, and continuous up to the fourth derivative at the inner knots."""
    rng = np.random.default_rng(seed)
    s = np.concatenate([[0.0], np.cumsum(gaps)]).astype(float)
    x = rng.uniform(-0.1, 0.1, (len(s), 6))
    v0, a0 = rng.uniform(-0.2, 0.2, 6), rng.uniform(-2.0, 2.0, 6)
    sp = interpolate(s, x, v0, a0, DT)
    grid = np.concatenate([np.linspace(0, s[-1], 1000), s, (s[1:] + s[:-1]) / 2])
    size = [np.abs(sp(grid, nu)).max() + 1e-30 for nu in range(6)]  # per derivative, in s
    np.testing.assert_allclose(sp(s), x, atol=1e-12, rtol=0)
    np.testing.assert_allclose(sp(0.0, 1) / DT, v0, rtol=0, atol=1e-10 * size[1] / DT)
    np.testing.assert_allclose(sp(0.0, 2) / DT**2, a0, rtol=0, atol=1e-10 * size[2] / DT**2)
    assert np.abs(sp(s[-1], 1)).max() <= 1e-10 * size[1]
    assert np.abs(sp(s[-1], 2)).max() <= 1e-10 * size[2]
    for nu in range(5):  # C⁴ across the inner knots
        left, right = sp(s[1:-1] - 1e-9, nu), sp(s[1:-1] + 1e-9, nu)
        jump = np.abs(left - right).max(initial=0.0)
        assert jump <= 1e-8 * size[nu + 1] + 1e-12 * size[nu], (nu, jump)


def test_grid_times_accumulated_in_floating_point_are_on_the_grid() -> None:
    """np.cumsum of 0.001 drifts by ~1e-16 s per step: still on the grid."""
    times = np.concatenate([[0.0], np.cumsum(np.full(5000, 0.001))])
    m = grid_indices(times, DT, len(times))
    np.testing.assert_array_equal(m, np.arange(5001))


def test_limit_violation_is_none_when_every_limit_holds() -> None:
    traj = plan_timed(ROBOT, START, [0.0, 0.5], POSES2, FRAMES)
    assert limit_violation(ROBOT, traj) is None
