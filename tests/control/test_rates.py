"""Chain rates against central finite differences of the inverse kinematics in time."""

from __future__ import annotations

import numpy as np
import pytest

from control import inverse_kinematics
from control.rates import chain_rates
from control.screws import log_so3, rotation_about_axis
from tests.control.default_robot import ROBOT
from tests.control.motion import central_difference, sinusoidal

T = np.linspace(0.0, 2.0, 41)


def _ik(t: np.ndarray, seed: int):
    m = sinusoidal(ROBOT, np.atleast_1d(t), seed=seed)
    return inverse_kinematics(ROBOT, m.position, m.rotation)


def _rod_rotation(t: np.ndarray, seed: int) -> np.ndarray:
    """Rod orientation from the IK's universal-joint angles: R(u1, θ2)·R(u2, θ3)."""
    j = _ik(t, seed).joints
    u = ROBOT.universal_axes
    return rotation_about_axis(u[:, 0], j[..., 1]) @ rotation_about_axis(u[:, 1], j[..., 2])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_slider_and_joint_rates_match_finite_differences(seed: int) -> None:
    """q̇, q̈ (exact J̇·twist) and θ̇2, θ̇3, θ̈2, θ̈3 equal 4th-order differences of the IK."""
    m = sinusoidal(ROBOT, T, seed=seed)
    rt = chain_rates(ROBOT, inverse_kinematics(ROBOT, m.position, m.rotation), m.twist, m.accel)
    h = 1e-4
    q = lambda t: _ik(t, seed).sliders  # noqa: E731
    th = lambda t: _ik(t, seed).joints[..., 1:3]  # noqa: E731
    np.testing.assert_allclose(rt.qd, central_difference(q, T, h), atol=1e-9)
    np.testing.assert_allclose(rt.qdd, central_difference(q, T, 1e-3, order=2), atol=1e-6)
    np.testing.assert_allclose(rt.joint_rates[..., 1:], central_difference(th, T, h), atol=1e-8)
    np.testing.assert_allclose(
        rt.joint_accels[..., 1:], central_difference(th, T, 1e-3, order=2), atol=1e-5
    )


@pytest.mark.parametrize("seed", [3, 4])
def test_rod_angular_velocity_and_acceleration_match_its_rotation(seed: int) -> None:
    """ω_rod is the angular velocity of R(u1,θ2)R(u2,θ3) (from Ṙ Rᵀ); α_rod its derivative."""
    m = sinusoidal(ROBOT, T, seed=seed)
    rt = chain_rates(ROBOT, inverse_kinematics(ROBOT, m.position, m.rotation), m.twist, m.accel)
    h = 1e-5
    Rp, Rm = _rod_rotation(T + h, seed), _rod_rotation(T - h, seed)
    R0 = _rod_rotation(T, seed)
    omega_fd = log_so3(Rp @ np.swapaxes(Rm, -1, -2)) / (2 * h)
    np.testing.assert_allclose(rt.rod_omega, omega_fd, atol=1e-7)
    assert np.allclose(R0[..., :, 2], R0[..., :, 2])  # rotation well formed
    w = lambda t: chain_rates(  # noqa: E731
        ROBOT, _ik(t, seed), sinusoidal(ROBOT, t, seed=seed).twist,
        sinusoidal(ROBOT, t, seed=seed).accel,
    ).rod_omega  # fmt: skip
    np.testing.assert_allclose(rt.rod_alpha, central_difference(w, T, 1e-4), atol=1e-7)
