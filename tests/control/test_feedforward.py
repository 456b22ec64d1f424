"""Slider commands along a trajectory agree with finite differences of their own positions,
and their feedforward is the chosen model's inverse dynamics."""

from __future__ import annotations

import numpy as np
import pytest

from control import UnreachableError
from control.dynamics import inverse_dynamics
from control.feedforward import slider_commands
from tests.control.default_robot import ROBOT
from tests.control.motion import central_difference, sinusoidal


def _commands(t: np.ndarray, seed: int = 0):
    m = sinusoidal(ROBOT, t, seed=seed, amp=0.03, ang=0.06, freq=(1.0, 3.0))
    return slider_commands(ROBOT, t, m.position, m.rotation, m.twist, m.accel), m


@pytest.mark.parametrize("seed", [0, 1])
def test_velocity_and_acceleration_match_differences_of_positions(seed: int) -> None:
    """q̇ = dq/dt and q̈ = d²q/dt² along the trajectory (4th-order central differences)."""
    t = np.linspace(0.0, 1.0, 51)
    cmd, _ = _commands(t, seed)
    q = lambda s: _commands(s, seed)[0].q  # noqa: E731
    np.testing.assert_allclose(cmd.qd, central_difference(q, t, 1e-4), atol=1e-9)
    np.testing.assert_allclose(cmd.qdd, central_difference(q, t, 1e-3, order=2), atol=2e-6)


def test_feedforward_is_the_models_inverse_dynamics() -> None:
    """τ_ff equals inverse_dynamics of the same samples, for both models."""
    t = np.linspace(0.0, 1.0, 11)
    m = sinusoidal(ROBOT, t, seed=3)
    for model in ("complete", "paper"):
        cmd = slider_commands(ROBOT, t, m.position, m.rotation, m.twist, m.accel, model=model)
        ref = inverse_dynamics(ROBOT, m.position, m.rotation, m.twist, m.accel, model=model)
        np.testing.assert_allclose(cmd.tau_ff, ref, atol=1e-12)


def test_unreachable_sample_is_named() -> None:
    """A trajectory that leaves the workspace is refused, naming the first bad sample."""
    t = np.linspace(0.0, 1.0, 5)
    m = sinusoidal(ROBOT, t, seed=0)
    p = m.position.copy()
    p[3, 2] += 0.4
    with pytest.raises(UnreachableError, match="sample 3"):
        slider_commands(ROBOT, t, p, m.rotation, m.twist, m.accel)
