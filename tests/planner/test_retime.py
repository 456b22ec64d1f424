"""The jerk-limited stage's time scaling of a sampled overshoot (planner.retime)."""

from __future__ import annotations

import numpy as np
import pytest

from planner.retime import SpeedProfile, slowing


def _profile() -> SpeedProfile:
    rng = np.random.default_rng(5)
    return SpeedProfile.from_jerk(0.02, rng.normal(0.0, 50.0, 60) + 5.0, 0.3)


def test_slowed_is_the_time_scaling_on_the_sampling_grid() -> None:
    """s'(t) = s(k t): speeds × k, accelerations × k², jerks × k³, rest to rest at the same
    length, the duration a multiple of dt and k ≤ the λ asked for."""
    prof = _profile()
    dt = 1e-3
    slow = prof.slowed(0.97, dt)
    n = round(slow.duration / dt)
    assert slow.duration == pytest.approx(n * dt, abs=1e-12)
    k = prof.duration / slow.duration
    assert k <= 0.97
    assert k > 0.97 * (1.0 - dt / prof.duration) - 1e-12
    t = np.linspace(0.0, slow.duration, 777)
    s1, v1, a1, j1 = slow.sample(t)
    s0, v0, a0, j0 = prof.sample(np.minimum(k * t, prof.duration))
    np.testing.assert_allclose(s1, s0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(v1, k * v0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a1, k**2 * a0, rtol=0, atol=1e-10)
    np.testing.assert_allclose(j1[:-1], k**3 * j0[:-1], rtol=1e-12, atol=1e-9)
    assert slow.s[-1] == prof.s[-1]
    assert slow.sd[-1] == pytest.approx(0.0, abs=1e-12)


def test_slowing_mends_each_kind_of_limit_by_its_order() -> None:
    """λ brings the worst overshoot inside with the planning margin: a speed as λ, an
    acceleration as λ², a jerk as λ³; a force (with its static part) is not a scaling."""
    lam = slowing({"platform_velocity": 1.01})
    assert lam is not None and lam * 1.01 < 1.0
    lam = slowing({"slider_acceleration": 1.01, "platform_angular_jerk": 1.02})
    assert lam is not None
    assert lam**2 * 1.01 < 1.0 and lam**3 * 1.02 < 1.0
    assert lam == pytest.approx(min((0.998 / 1.01) ** 0.5, (0.998 / 1.02) ** (1 / 3)))
    assert slowing({"slider_force": 1.001}) is None
    assert slowing({"platform_jerk": 1.001, "slider_force": 1.001}) is None
