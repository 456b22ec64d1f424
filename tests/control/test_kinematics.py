"""Inverse kinematics, Jacobian and forward kinematics, checked against things computed
another way: the chains' products of exponentials (4×4 matrix exponentials), the rod and
rail constraints, central finite differences, and the Newton forward solution."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control import (
    ChainStatus,
    ForwardKinematicsError,
    InvalidRequestError,
    forward_kinematics,
    inverse_kinematics,
    inverse_kinematics_rpy,
    matrix_from_rpy,
)
from control.screws import exp_so3, exp_twist
from tests.control.default_robot import HOME, ROBOT


@st.composite
def working_poses(draw: st.DrawFn) -> np.ndarray:
    """A pose in the working volume: ±30 mm / ±5° around home, or on a paper-case line."""
    kind = draw(st.sampled_from(["volume", "sweep", "lift"]))
    x = HOME.copy()
    if kind == "volume":
        off = [draw(st.floats(-0.03, 0.03)) for _ in range(3)]
        ang = [draw(st.floats(-0.0873, 0.0873)) for _ in range(3)]
        x += np.array([*off, *ang])
    elif kind == "sweep":
        x[1] += draw(st.floats(-0.15, 0.15))
    else:
        x[2] += draw(st.floats(-0.10, 0.10))
    return x


def _transform(x: np.ndarray) -> np.ndarray:
    g = np.eye(4)
    g[:3, :3] = matrix_from_rpy(x[3:])
    g[:3, 3] = x[:3]
    return g


@settings(max_examples=60, deadline=None)
@given(working_poses())
def test_each_chain_product_of_exponentials_reproduces_the_pose(x: np.ndarray) -> None:
    """g_st = e^{ξ1θ1}⋯e^{ξ6θ6} g_st(0) with the solved joints is the pose, per chain, to 1e-10."""
    res = inverse_kinematics_rpy(ROBOT, x[None])
    assert res.reachable[0], res.why(0)
    target = _transform(x)
    for i in range(6):
        g = np.eye(4)
        for j in range(6):
            g = g @ exp_twist(ROBOT.twists[i, j], res.joints[0, i, j])
        np.testing.assert_allclose(g @ ROBOT.g_st0, target, atol=1e-10, rtol=0)


@settings(max_examples=60, deadline=None)
@given(working_poses())
def test_rods_keep_their_length_and_sliders_stay_on_their_rails(x: np.ndarray) -> None:
    """|A_i − B_i| = l_i with B_i = (q_i, y_i, z_i) and A_i the platform joint in the base."""
    res = inverse_kinematics_rpy(ROBOT, x[None])
    A = x[:3] + ROBOT.platform_joints @ matrix_from_rpy(x[3:]).T
    B = np.stack([res.sliders[0], ROBOT.rail_y, ROBOT.rail_z], axis=1)
    np.testing.assert_allclose(np.linalg.norm(A - B, axis=1), ROBOT.rod_length, atol=1e-12)
    np.testing.assert_allclose(res.joints[0, :, 0], res.sliders[0] - ROBOT.home_sliders, atol=0)


def test_home_pose_has_all_joint_values_zero() -> None:
    """Home is the PoE reference configuration, so every θ of every chain is zero there."""
    res = inverse_kinematics_rpy(ROBOT, HOME[None])
    np.testing.assert_allclose(res.joints, 0.0, atol=1e-12)
    np.testing.assert_allclose(res.sliders[0], ROBOT.home_sliders, atol=1e-15)


def _twist_step(x: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pose moved by the base-frame twist δ = [δv; δω] (as the Jacobian defines it)."""
    return x[:3] + delta[:3], exp_so3(delta[3:]) @ matrix_from_rpy(x[3:])


@settings(max_examples=40, deadline=None)
@given(working_poses())
def test_jacobian_matches_central_differences_of_the_inverse_kinematics(x: np.ndarray) -> None:
    """Column k of J equals (q(x ⊕ h e_k) − q(x ⊕ −h e_k)) / 2h for the twist basis e_k."""
    J = inverse_kinematics_rpy(ROBOT, x[None]).jacobian[0]
    h = 1e-6
    fd = np.empty((6, 6))
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        qp = inverse_kinematics(ROBOT, *_twist_step(x, e)).sliders[0]
        qm = inverse_kinematics(ROBOT, *_twist_step(x, -e)).sliders[0]
        fd[:, k] = (qp - qm) / (2 * h)
    np.testing.assert_allclose(J, fd, atol=1e-7, rtol=1e-6)


def test_first_jacobian_column_is_all_ones() -> None:
    """Moving the platform along X moves every slider by the same amount (paper §3.1)."""
    J = inverse_kinematics_rpy(ROBOT, HOME[None] + [0.01, 0.05, 0.02, 0.03, -0.02, 0.04]).jacobian
    np.testing.assert_array_equal(J[..., 0], 1.0)


@settings(max_examples=60, deadline=None)
@given(working_poses())
def test_forward_kinematics_inverts_the_inverse_kinematics(x: np.ndarray) -> None:
    """FK(IK(x)) = x to 1e-10 m / rad from the home guess, in few Newton iterations."""
    q = inverse_kinematics_rpy(ROBOT, x[None]).sliders[0]
    fk = forward_kinematics(ROBOT, q)
    np.testing.assert_allclose(fk.position, x[:3], atol=1e-10)
    np.testing.assert_allclose(fk.rotation, matrix_from_rpy(x[3:]), atol=1e-10)
    assert fk.residual <= 1e-12
    assert fk.iterations <= 8


def test_forward_kinematics_from_a_nearby_guess_takes_few_iterations() -> None:
    """From the last pose 1 mm / 0.1° away, Newton converges to 1e-12 m in ≤ 4 iterations."""
    x = HOME + [0.01, -0.08, 0.03, 0.02, 0.01, -0.03]
    q = inverse_kinematics_rpy(ROBOT, x[None]).sliders[0]
    guess = x + [0.001, -0.001, 0.001, 0.0017, 0.0, -0.0017]
    fk = forward_kinematics(ROBOT, q, (guess[:3], matrix_from_rpy(guess[3:])))
    assert fk.iterations <= 4
    assert fk.residual <= 1e-12
    np.testing.assert_allclose(fk.rpy, x[3:], atol=1e-11)


def test_forward_kinematics_reports_non_convergence() -> None:
    """Slider positions no pose can produce raise a typed error with the iteration count."""
    q = ROBOT.home_sliders + np.array([0.5, -0.5, 0.5, -0.5, 0.5, -0.5])
    with pytest.raises(ForwardKinematicsError) as err:
        forward_kinematics(ROBOT, q, max_iterations=10)
    assert err.value.code == "unreachable"
    assert "iterations" in err.value.details


def test_unreachable_poses_get_a_reason_per_chain_and_no_nan() -> None:
    """Far, high, rotated and out-of-stroke poses are flagged per chain, all values finite."""
    poses = np.array(
        [
            HOME + [0.0, 0.0, 0.5, 0, 0, 0],  # platform above the rails: rods too short
            HOME + [0.6, 0.0, 0.0, 0, 0, 0],  # far along X: sliders leave their strokes
            HOME + [0.0, 0.0, 0.0, 0.0, 0.0, 1.2],  # large yaw: passive joints at limits
            HOME,
        ]
    )
    res = inverse_kinematics_rpy(ROBOT, poses)
    for arr in (res.sliders, res.joints, res.jacobian):
        assert np.all(np.isfinite(arr))
    assert list(res.reachable) == [False, False, False, True]
    assert np.any(res.status[0] & ChainStatus.ROD_TOO_SHORT)
    assert np.any(res.status[1] & ChainStatus.STROKE_EXCEEDED)
    assert np.any(res.status[2] & (ChainStatus.UNIVERSAL_LIMIT | ChainStatus.SPHERICAL_LIMIT))
    assert any("rod too short" in s for s in res.why(0))
    assert res.why(3) == []


def test_non_finite_input_is_refused() -> None:
    """NaN in a pose is an invalid request, not a NaN result."""
    with pytest.raises(InvalidRequestError):
        inverse_kinematics_rpy(ROBOT, [[0.0, np.nan, -0.1, 0, 0, 0]])
    with pytest.raises(InvalidRequestError):
        forward_kinematics(ROBOT, [0, 0, 0, np.inf, 0, 0])


def test_jacobian_stays_conditioned_over_the_working_volume() -> None:
    """On the working-volume grid every pose is reachable with condition ≤ 10 (L = radius)."""
    from control.workspace import working_volume

    res = inverse_kinematics_rpy(ROBOT, working_volume(ROBOT))
    assert res.reachable.all()
    assert res.condition.max() <= 10.0
    assert (np.abs(res.rods[..., 0]) / ROBOT.rod_length).min() >= 0.38


def test_batch_kernel_agrees_with_the_general_subproblem_solvers() -> None:
    """The closed-form batch kernel gives the same joints and Jacobian as the paper's steps
    done per chain with 4×4 exponentials and the general Paden–Kahan solvers."""
    from benchmarks.reference import loop_ik
    from control.workspace import working_volume

    poses = working_volume(ROBOT)[::37]
    res = inverse_kinematics_rpy(ROBOT, poses)
    for k, x in enumerate(poses):
        joints, J = loop_ik(ROBOT, x)
        np.testing.assert_allclose(res.joints[k], joints, atol=1e-12)
        np.testing.assert_allclose(res.jacobian[k], J, atol=1e-12)
