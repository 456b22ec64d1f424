"""Point-to-point moves, retargets and stops: every sample inside every limit, straight
lines from rest, continuity across a retarget, rest at the end."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control import (
    LimitViolationError,
    PlanningFailedError,
    Pose,
    SingularError,
    UnreachableError,
)
from control.robot import robot_from_dict
from planner.limits import TOLERANCE
from planner.plan import plan
from planner.ptp import plan_ptp, plan_stop
from planner.request import parse_request
from planner.trajectory import PlatformState
from tests.planner.common import (
    BRAKE_FIRST_START,
    BRAKE_FIRST_TARGET,
    DT,
    HOME,
    ROBOT,
    assert_continuous,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@st.composite
def targets(draw: st.DrawFn) -> Pose:
    """A pose in the working volume (±30 mm / ±5° box, or on the paper's Y sweep)."""
    x = HOME.copy()
    if draw(st.booleans()):
        x[:3] += [draw(st.floats(-0.03, 0.03)) for _ in range(3)]
        x[3:] += [draw(st.floats(-0.087, 0.087)) for _ in range(3)]
    else:
        x[1] += draw(st.floats(-0.15, 0.15))
    return Pose.from_array(x)


@settings(max_examples=25, deadline=None)
@given(targets(), targets())
def test_moves_keep_every_limit_and_end_at_rest_on_target(a: Pose, b: Pose) -> None:
    """From rest at a to rest at b: all limits on all samples, continuity, exact arrival."""
    traj = plan_ptp(ROBOT, PlatformState.at_rest(a), b)
    assert traj.limits.ok, traj.limits.violations()
    assert max(traj.limits.ratios.values()) <= 1 + TOLERANCE
    assert_continuous(traj)
    np.testing.assert_allclose(traj.position[-1], b.position, atol=1e-12)
    np.testing.assert_allclose(traj.rotation[-1], b.rotation, atol=1e-12)
    assert np.abs(traj.twist[-1]).max() < 1e-12 and np.abs(traj.accel[-1]).max() < 1e-9


@settings(max_examples=15, deadline=None)
@given(targets(), targets())
def test_moves_from_rest_are_straight_lines_and_geodesic_rotations(a: Pose, b: Pose) -> None:
    """Every sample's position lies on segment ab, its rotation on the geodesic from a to b."""
    from control.screws import log_so3

    traj = plan_ptp(ROBOT, PlatformState.at_rest(a), b)
    d = np.asarray(b.position) - np.asarray(a.position)
    off = traj.position - np.asarray(a.position)
    if np.linalg.norm(d) > 1e-9:
        u = d / np.linalg.norm(d)
        assert np.abs(off - np.outer(off @ u, u)).max() < 1e-12
    axis = log_so3(b.rotation @ a.rotation.T)
    phis = log_so3(traj.rotation @ a.rotation.T)
    if np.linalg.norm(axis) > 1e-9:
        k = axis / np.linalg.norm(axis)
        assert np.abs(phis - np.outer(phis @ k, k)).max() < 1e-10


@settings(max_examples=15, deadline=None)
@given(targets(), targets(), targets(), st.floats(0.1, 0.9))
def test_retarget_keeps_position_velocity_acceleration_continuous(
    a: Pose, b: Pose, c: Pose, when: float
) -> None:
    """Replanning from a sample of a running move starts in exactly that state."""
    first = plan_ptp(ROBOT, PlatformState.at_rest(a), b)
    k = int(when * (len(first.t) - 1))
    second = plan_ptp(ROBOT, first.state(k), c)
    np.testing.assert_allclose(second.position[0], first.position[k], atol=1e-15)
    np.testing.assert_allclose(second.twist[0], first.twist[k], atol=1e-12)
    np.testing.assert_allclose(second.accel[0], first.accel[k], atol=1e-9)
    np.testing.assert_allclose(second.qdd[0], first.qdd[k], atol=1e-9)
    assert second.limits.ok, second.limits.violations()
    joined_q = np.concatenate([first.q[: k + 1], second.q[1:]])
    assert len(joined_q) < 2 or np.abs(
        np.diff(joined_q, axis=0)
    ).max() <= ROBOT.limits.slider.velocity * DT * (1 + 1e-6)


def test_a_retarget_no_time_scaling_can_fix_brakes_first_and_keeps_every_limit() -> None:
    """A state found by random search (26 of 1232 random retargets were refused before):
    moving at 0.5 m/s along y while rotating, retargeted down and back in y. The
    synchronized retarget breaks the platform acceleration norm for every time scale (the
    start's own acceleration fills y's share); the planner brakes to rest on the way and
    goes from there: it starts exactly in the state, keeps every limit, ends on target."""
    start, target = BRAKE_FIRST_START, BRAKE_FIRST_TARGET
    traj = plan_ptp(ROBOT, start, target)
    assert traj.info["via_stop"] > 0
    assert traj.limits.ok, traj.limits.violations()
    np.testing.assert_allclose(traj.position[0], start.position, atol=1e-15)
    np.testing.assert_allclose(traj.twist[0], start.twist, atol=1e-12)
    np.testing.assert_allclose(traj.accel[0], start.accel, atol=1e-9)
    np.testing.assert_allclose(traj.position[-1], target.position, atol=1e-9)
    assert np.abs(traj.twist[-1]).max() < 1e-9
    assert np.abs(np.diff(traj.t) - DT).max() < 1e-9  # one grid across the junction


@settings(max_examples=15, deadline=None)
@given(targets(), targets(), st.floats(0.05, 0.95))
def test_stop_from_any_state_ends_at_rest_within_limits(a: Pose, b: Pose, when: float) -> None:
    """A stop from a sample of a running move ends with zero velocity and acceleration."""
    move = plan_ptp(ROBOT, PlatformState.at_rest(a), b)
    k = int(when * (len(move.t) - 1))
    stop = plan_stop(ROBOT, move.state(k))
    np.testing.assert_allclose(stop.twist[0], move.twist[k], atol=1e-12)
    assert np.abs(stop.twist[-1]).max() < 1e-12
    assert np.abs(stop.accel[-1]).max() < 1e-9
    assert stop.limits.ok
    assert stop.duration <= move.duration - move.t[k] + 0.2


def _robot_with(**slider: float):
    raw = tomllib.loads(
        (Path(__file__).resolve().parents[2] / "control/robots/hit6.toml").read_text()
    )
    raw["limits"]["slider"].update(slider)
    return robot_from_dict(raw)


def test_slider_limit_slows_the_move_and_is_reported_binding() -> None:
    """When a slider speed limit is tighter than the platform's, the move is slowed until
    it holds exactly, and the report names it."""
    robot = _robot_with(velocity=0.1)
    traj = plan_ptp(
        robot, PlatformState.at_rest(robot.home), Pose((0.02, 0.12, -0.10), (0.05, -0.03, 0.08))
    )
    assert traj.binding_limit == "slider_velocity"
    assert traj.limits.ratios["slider_velocity"] == pytest.approx(1.0, abs=1e-4)
    assert traj.limits.ok and traj.info["time_scale"] < 1


def test_static_force_over_the_limit_is_refused() -> None:
    """A force limit below what holding the platform takes is a limit_violation, not a clamp."""
    robot = _robot_with(force=30.0)
    with pytest.raises(LimitViolationError) as err:
        plan_ptp(robot, PlatformState.at_rest(robot.home), Pose((0.0, 0.05, -0.12)))
    assert err.value.code == "limit_violation" and "hold" in err.value.message


def test_unreachable_target_names_the_chain() -> None:
    """A target above the rails is refused as unreachable with per-chain reasons."""
    with pytest.raises(UnreachableError) as err:
        plan_ptp(ROBOT, PlatformState.at_rest(ROBOT.home), Pose((0.0, 0.0, 0.3)))
    assert err.value.code == "unreachable"
    assert "chain" in err.value.message and err.value.details["chains"]


def test_straight_line_through_a_singular_region_is_refused_with_where() -> None:
    """Two reachable poses whose straight line passes where the Jacobian is too badly
    conditioned (found by a search over random pairs): refused as singular, saying when."""
    a = Pose.from_array([0.0253, -0.0094, -0.0736, 0.3273, -0.0045, 0.156])
    b = Pose.from_array([0.0449, 0.0129, -0.1708, -0.2048, 0.0829, -0.2399])
    with pytest.raises(SingularError) as err:
        plan_ptp(ROBOT, PlatformState.at_rest(a), b)
    assert err.value.code == "singular"
    assert "t =" in err.value.message and "condition number" in err.value.message


def test_a_retarget_slower_than_the_state_it_starts_from_is_planning_failed() -> None:
    """A retarget at speed 0.15 of a platform moving at 0.08 m/s and accelerating at
    0.68 m/s² (its limits at that speed: 0.074 m/s, 0.044 m/s²): ruckig must first brake
    it with a 0.066 m/s³ jerk and returns -101 (ErrorTrajectoryDuration), which its Python
    binding cannot name. That is planning_failed saying why, not a ValueError (found by the
    service's fuzz test as an ``internal`` reply); at speed 1 the same retarget plans."""
    R = np.array([[0.9985929759337935, -0.036226921996336904, -0.03872568318780148],
                  [0.03538853347939634, 0.9991287946739719, -0.022120202338868113],
                  [0.03949329201102764, 0.020718633545823924, 0.9990050140565493]])  # fmt: skip
    state = PlatformState(
        np.array([-0.018392096840409225, -0.0027947312499461002, -0.12211768912458465]), R,
        np.array([0.0305213554, 0.0657938426, 0.0335229020, 0.0577540388, -0.1436896578,
                  0.2183859820]),
        np.array([0.0, -0.6838211319, 0.0, -0.8569052381, 2.0109061911, -3.2614898124]),
    )  # fmt: skip
    target = Pose((-0.0022559241, -0.0091235193, -0.1353608756), (0.0, -0.0383585167, 0.0148198260))
    with pytest.raises(PlanningFailedError) as err:
        plan_ptp(ROBOT, state, target, speed=0.14872673491442578)
    assert err.value.details["status"] == "ErrorTrajectoryDuration"
    assert "faster, or accelerating harder, than this speed allows" in err.value.message
    assert plan_ptp(ROBOT, state, target).limits.ok


def test_ruckig_finding_no_profile_is_planning_failed() -> None:
    """A retarget at speed 0.047 of a platform at 0.18 m/s and 0.59 m/s² (its limits at that
    speed: 0.023 m/s, 0.0043 m/s²): ruckig finds no profile and raises RuckigError ("error
    in step 1"), which reached the service as internal. It is planning_failed with ruckig's
    first line and why; at speed 1 the same retarget plans."""
    body = {
        "kind": "ptp",
        "speed": 0.04651804777419774,
        "target": {
            "position": [0.010656847268366968, -0.013831048591060796, -0.11101014620760247],
            "rpy": [-0.016899500393811585, -0.010171566384886935, 0.013380494618423056],
        },
    }
    start = PlatformState(
        np.array([0.009597784615966104, -0.008938559239707995, -0.12771949254853968]),
        np.array([[0.9999031736130392, 0.009972248286703804, -0.009705548036088535],
                  [-0.009949944228471995, 0.9999477515842133, 0.002343653457025028],
                  [0.009728412430750752, -0.002246856867862659, 0.999950153570563]]),
        np.array([0.1333032337372892, -0.12414727974029051, 0.006673748128080843,
                  -0.03187976099410307, -0.1349632112780059, -0.13835384105749782]),
        np.array([0.4302202594920467, -0.4006705119424182, 0.021538724687699295,
                  -0.10288811953697444, -0.43557763866654997, -0.4465204911591556]),
    )  # fmt: skip
    with pytest.raises(PlanningFailedError) as err:
        plan(ROBOT, parse_request(body), start)
    e = err.value
    assert e.code == "planning_failed"
    assert e.details == {"status": "RuckigError"}
    assert e.message.startswith(
        "ruckig could not plan the move: RuckigError ([ruckig] error in step 1, dof: 1); "
    )
    assert "faster, or accelerating harder, than this speed allows" in e.message
    assert plan(ROBOT, parse_request({**body, "speed": 1.0}), start).limits.ok
