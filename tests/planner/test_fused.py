"""The compiled sample kernel (planner.fused) against the numpy kernels of control/: the
same IK, Jacobian, status, conditioning, rates, jerks and forces on random motions, in and
out of the workspace; and build_trajectory gives the same trajectory either way."""

from __future__ import annotations

import numpy as np
import pytest

from control import Pose
from control.dynamics import complete_inverse_dynamics
from control.kinematics import inverse_kinematics
from control.pose import matrix_from_rpy
from control.rates import chain_rates
from planner import fused, trajectory
from planner.limits import slider_jerk
from planner.trajectory import build_trajectory
from tests.planner.common import HOME, ROBOT

pytestmark = pytest.mark.skipif(not fused.available(), reason="numba missing or disabled")


def _motion(n: int, seed: int, spread: float) -> tuple[np.ndarray, ...]:
    """n random poses around home (``spread`` × ±30 mm / ±5°) with random rates."""
    rng = np.random.default_rng(seed)
    x = HOME + spread * np.column_stack(
        [rng.uniform(-0.03, 0.03, (n, 3)), rng.uniform(-0.087, 0.087, (n, 3))]
    )
    tw, ac, jk = (rng.normal(0.0, s, (n, 6)) for s in (0.3, 2.0, 20.0))
    return x[:, :3], matrix_from_rpy(x[:, 3:]), tw, ac, jk


def _close(a: np.ndarray, b: np.ndarray, rel: float = 1e-9) -> None:
    np.testing.assert_allclose(a, b, rtol=0, atol=rel * max(1.0, float(np.abs(b).max())))


@pytest.mark.parametrize("gravity", [True, False])
@pytest.mark.parametrize(("seed", "spread"), [(1, 1.0), (2, 3.0), (3, 8.0)])
def test_kernel_matches_numpy(seed: int, spread: float, gravity: bool) -> None:
    P, R, tw, ac, jk = _motion(3000, seed, spread)
    m = fused.map_samples(ROBOT, P, R, tw, ac, jk, gravity=gravity)
    ik = inverse_kinematics(ROBOT, P, R)
    rates = chain_rates(ROBOT, ik, tw, ac)
    np.testing.assert_array_equal(m.ik.status, ik.status)
    np.testing.assert_array_equal(m.ik.conditioned, ik.conditioned)
    ok = ik.reachable  # forces and rates mean something where the pose is reachable
    assert ok.any()
    _close(m.ik.sliders, ik.sliders)
    _close(m.ik.jacobian, ik.jacobian)
    _close(m.ik.rod_x, ik.rod_x)
    _close(m.qd[ok], rates.qd[ok])
    _close(m.qdd[ok], rates.qdd[ok])
    _close(m.qddd[ok], slider_jerk(ik, rates, tw, ac, jk)[ok])
    tau = complete_inverse_dynamics(ROBOT, ik, tw, ac, rates=rates, gravity=gravity)
    _close(m.tau[ok], tau[ok])
    # The joints, left out by the kernel, are solved on first use.
    _close(m.ik.joints, ik.joints)


def test_out_of_reach_is_flagged_like_numpy() -> None:
    P, R, tw, ac, jk = _motion(3000, 4, 12.0)
    m = fused.map_samples(ROBOT, P, R, tw, ac, jk)
    ik = inverse_kinematics(ROBOT, P, R)
    assert (~ik.reachable).sum() > 100  # the test covers every kind of flag
    for flag in (1, 2, 4, 8, 16):
        assert (ik.status & flag).any(), flag
    np.testing.assert_array_equal(m.ik.status, ik.status)
    np.testing.assert_array_equal(m.ik.reachable, ik.reachable)
    assert np.isfinite(m.ik.sliders).all() and np.isfinite(m.ik.jacobian).all()


def test_build_trajectory_same_with_and_without_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    P, R, tw, ac, jk = _motion(500, 5, 1.0)
    t = np.arange(500) * 1e-3
    fast = build_trajectory(ROBOT, "ptp", t, P, R, tw, ac, jk)
    monkeypatch.setattr(trajectory.fused, "available", lambda: False)
    slow = build_trajectory(ROBOT, "ptp", t, P, R, tw, ac, jk)
    for name in ("q", "qd", "qdd", "qddd", "tau_ff"):
        _close(getattr(fast, name), getattr(slow, name))
    assert fast.limits.worst_sample == slow.limits.worst_sample
    for k, v in slow.limits.ratios.items():
        assert fast.limits.ratios[k] == pytest.approx(v, rel=1e-12, abs=1e-15)


def test_interpreted_kernel_is_the_compiled_one() -> None:
    """The loop run as plain Python (a few samples) gives the compiled results."""
    P, R, tw, ac, jk = _motion(4, 6, 2.0)
    a = fused.map_samples(ROBOT, P, R, tw, ac, jk)
    b = fused.map_samples(ROBOT, P, R, tw, ac, jk, kernel=fused._kernel)
    for x, y in ((a.qd, b.qd), (a.qddd, b.qddd), (a.tau, b.tau), (a.ik.sliders, b.ik.sliders)):
        _close(x, y, 1e-13)
    np.testing.assert_array_equal(a.ik.status, b.ik.status)


def test_omega_terms_match_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    """The compiled ω', ω'', ω''' of a path equal the numpy ones, small angles included."""
    from planner import path as path_mod
    from planner.path import build_path

    rng = np.random.default_rng(7)
    x = HOME + np.column_stack(
        [rng.uniform(-0.03, 0.03, (6, 3)), rng.uniform(-0.087, 0.087, (6, 3))]
    )
    x[1] = x[0] + [0.01, 0, 0, 1e-9, 0, 0]  # a tiny rotation near the start: the series
    gp = build_path(ROBOT, [Pose.from_array(v) for v in x])
    s = np.linspace(0.0, gp.length, 2000)
    fast = gp.platform(s)
    monkeypatch.setattr(path_mod.fused, "available", lambda: False)
    slow = gp.platform(s)
    for a, b in ((fast.d1, slow.d1), (fast.d2, slow.d2), (fast.d3, slow.d3)):
        _close(a, b, 1e-10)


def test_compiled_helpers_match_numpy() -> None:
    """Rotations, the limit maxima and ruckig's piecewise cubics, compiled and in numpy."""
    from control.screws import exp_so3
    from planner.limits import evaluate_limits
    from planner.ptp import _sample

    rng = np.random.default_rng(8)
    phi = np.concatenate([rng.normal(0, 1.0, (500, 3)), rng.normal(0, 1e-4, (500, 3))])
    R0 = matrix_from_rpy(np.array([[0.1, -0.2, 0.3]]))[0]
    _close(fused.rotations(phi, R0), exp_so3(phi) @ R0, 1e-14)
    P, R, tw, ac, jk = _motion(800, 9, 1.0)
    m = fused.map_samples(ROBOT, P, R, tw, ac, jk)
    fast = evaluate_limits(ROBOT, m.ik, m.qd, m.qdd, m.qddd, m.tau, tw, ac, jk)
    avail = fused.available
    try:
        fused.available = lambda: False  # type: ignore[assignment]
        slow = evaluate_limits(ROBOT, m.ik, m.qd, m.qdd, m.qddd, m.tau, tw, ac, jk)
        from planner.ptp import MotionLimits, _solve

        x0, xt = np.zeros(6), np.array([0.02, -0.01, 0.03, 0.05, -0.02, 0.01])
        rk = _solve(x0, x0, x0, xt, MotionLimits.of(ROBOT), 1e-3, False)
        t = np.arange(round(rk.duration / 1e-3) + 3) * 1e-3  # past the end: at rest
        slow_c = _sample(rk, t)
    finally:
        fused.available = avail  # type: ignore[assignment]
    assert fast.worst_sample == slow.worst_sample
    for k, v in slow.ratios.items():
        assert fast.ratios[k] == pytest.approx(v, rel=1e-14)
    for a, b in zip(_sample(rk, t), slow_c, strict=True):
        _close(a, b, 1e-13)


def test_term_table_interpolation_matches_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    """TermTable.at compiled equals its numpy interpolation, ends and knots included, and
    so do the slopes of its linearly interpolated columns."""
    from planner import path as path_mod
    from planner.path import TermTable, build_path

    rng = np.random.default_rng(10)
    x = HOME + np.column_stack(
        [rng.uniform(-0.03, 0.03, (5, 3)), rng.uniform(-0.087, 0.087, (5, 3))]
    )
    gp = build_path(ROBOT, [Pose.from_array(v) for v in x])
    table = TermTable(ROBOT, gp, "complete")
    s = np.concatenate([np.linspace(-0.01, gp.length + 0.01, 3001), gp.knots, table.s])
    fast = table.at(s)
    monkeypatch.setattr(path_mod.fused, "available", lambda: False)
    slow = table.at(s)
    for name in ("q1", "q2", "q3", "fu", "fx", "f0", "p1", "p2", "p3", "w1", "w2", "w3",
                 "q4", "dfu", "dfx", "df0", "w4"):  # fmt: skip
        _close(getattr(fast, name), getattr(slow, name), 1e-12)


def test_crossings_match_numpy() -> None:
    """The times a jerk-limited profile reaches given path positions, compiled and numpy."""
    from planner import retime
    from planner.retime import SpeedProfile

    rng = np.random.default_rng(11)
    prof = SpeedProfile.from_jerk(0.02, rng.normal(0.0, 50.0, 60) + 5.0, 0.3)
    nodes = (prof.s, prof.sd, prof.sdd)
    targets = np.sort(rng.uniform(0.0, float(prof.s.max()), 200))
    fast = retime._crossings(nodes, prof.h, targets)
    avail = fused.available
    try:
        fused.available = lambda: False  # type: ignore[assignment]
        slow = retime._crossings(nodes, prof.h, targets)
    finally:
        fused.available = avail  # type: ignore[assignment]
    _close(fast, slow, 1e-12)


def test_retarget_motion_terms_match_numpy() -> None:
    """ω, ω̇, ω̈ of a move from a moving state (not collinear), compiled and numpy."""
    from planner.ptp import _platform_motion

    rng = np.random.default_rng(12)
    n = 400
    x, xd, xdd, xddd = (rng.normal(0.0, s, (n, 6)) for s in (0.3, 0.5, 2.0, 20.0))
    x[:50, 3:] *= 1e-6  # near φ = 0: the series
    R0 = matrix_from_rpy(np.array([[0.05, 0.1, -0.2]]))[0]
    fast = _platform_motion(x, xd, xdd, xddd, R0)
    avail = fused.available
    try:
        fused.available = lambda: False  # type: ignore[assignment]
        slow = _platform_motion(x, xd, xdd, xddd, R0)
    finally:
        fused.available = avail  # type: ignore[assignment]
    for a, b in zip(fast, slow, strict=True):
        _close(a, b, 1e-10)


def test_norm_projections_match_numpy() -> None:
    """The linearized norm rows (unit vector of the reference's value, its fallbacks where
    that vanishes), compiled and numpy."""
    from planner import retime

    rng = np.random.default_rng(13)
    y1, y2, y3, y4 = (rng.normal(0.0, 1.0, (300, 3)) for _ in range(4))
    c1, c2, c3 = (rng.normal(0.0, 1.0, 300) for _ in range(3))
    c1[:20] = c2[:20] = c3[:20] = 0.0  # w = 0: the first fallback, y1
    y1[10:20] = 0.0  # and y1 = 0 too: the second, y2
    fast = retime._projections(y1, y2, y3, y4, c1, c2, c3)
    avail = fused.available
    try:
        fused.available = lambda: False  # type: ignore[assignment]
        slow = retime._projections(y1, y2, y3, y4, c1, c2, c3)
    finally:
        fused.available = avail  # type: ignore[assignment]
    for a, b in zip(fast, slow, strict=True):
        _close(a, b, 1e-14)
