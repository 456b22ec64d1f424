"""Tests of control.screws: IK-Geo peer cases, hypothesis round trips and Lie-group identities."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from numpy.typing import ArrayLike, NDArray

from control.screws import (
    Subproblem1Solution,
    Subproblem2Solution,
    adjoint,
    exp_so3,
    exp_twist,
    hat,
    log_so3,
    prismatic_twist,
    revolute_twist,
    rotation_about_axis,
    solve_subproblem_1,
    solve_subproblem_2,
    subproblem_1,
    subproblem_1_batch,
    subproblem_2,
    subproblem_2_batch,
)

Array = NDArray[np.float64]

# Vendored with the tests (see its README.md): the columns, the source and the licence.
PEER_CASES = Path(__file__).resolve().parents[1] / "data" / "ik-geo"
CASE_TOL = 1e-9

# A decorator, not a loaded profile: the suite's global hypothesis settings stay untouched.
SETTINGS = settings(deadline=None, max_examples=150)


# ---------------------------------------------------------------------------- helpers


def ang_err(x: ArrayLike, y: ArrayLike) -> Array:
    """Absolute angle difference modulo 2π, in [0, π]."""
    d = np.asarray(x, dtype=float) - np.asarray(y, dtype=float)
    return np.abs((d + np.pi) % (2 * np.pi) - np.pi)


def assert_close(actual: ArrayLike, desired: ArrayLike, atol: float = 1e-12) -> None:
    """Absolute comparison only (numpy's default rtol=1e-7 would hide errors)."""
    np.testing.assert_allclose(np.asarray(actual, float), np.asarray(desired, float), 0.0, atol)


def rot(k: Array, theta: float) -> Array:
    return rotation_about_axis(k, theta)


def expm(A: Array) -> Array:
    """Reference expm: Taylor series of A / 2^s (‖A / 2^s‖₁ ≤ 1/2), then squared s times."""
    norm = float(np.abs(A).sum(axis=0).max())
    s = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0 else 0
    B = A / 2.0**s
    term = np.eye(A.shape[0])
    out = term.copy()
    for i in range(1, 25):
        term = term @ B / i
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


def twist_matrix(xi: Array) -> Array:
    """4x4 ``ξ̂ = [[ω̂, v], [0, 0]]`` of ``ξ = [v; ω]``."""
    m = np.zeros((4, 4))
    m[:3, :3] = hat(xi[3:])
    m[:3, 3] = xi[:3]
    return m


def circles_apart(k1: Array, k2: Array, p: Array, q: Array) -> float:
    """Signed gap between k1·q̂ and the range of k1·R(k2,θ)p̂ (> 0: circles never meet).

    k1·R(k2,θ)p̂ = (k1·k2)(k2·p̂) + |k1 × k2| |k2 × p̂| cos(θ − φ), independent of the solver.
    """
    p_hat, q_hat = p / np.linalg.norm(p), q / np.linalg.norm(q)
    centre = (k1 @ k2) * (k2 @ p_hat)
    radius = np.linalg.norm(np.cross(k1, k2)) * np.linalg.norm(np.cross(k2, p_hat))
    return float(abs(k1 @ q_hat - centre) - radius)


coords = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
angles = st.floats(-np.pi, np.pi, allow_nan=False, allow_infinity=False)
scales = st.floats(0.1, 10.0, allow_nan=False, allow_infinity=False)


@st.composite
def unit_vectors(draw: st.DrawFn) -> Array:
    v = np.array([draw(coords), draw(coords), draw(coords)])
    n = float(np.linalg.norm(v))
    assume(n > 0.1)
    return v / n


def _peer_rows(name: str) -> list[object]:
    """One parameter per case of ``name``, or a single None that :func:`_peer_case` fails:
    the cases ship with the tests, so a missing file is a broken checkout, and a check that
    did not run must not pass as a skip (nor as an empty parameter set, which pytest skips)."""
    path = PEER_CASES / name
    if not path.is_file():
        return [pytest.param(None, id=f"{name}:missing")]
    rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if len(rows) == 0:
        return [pytest.param(None, id=f"{name}:empty")]
    return [pytest.param(row, id=f"{name}:line{i + 2}") for i, row in enumerate(rows)]


def _peer_case(row: Array | None, name: str) -> Array:
    if row is None:
        pytest.fail(f"IK-Geo peer cases missing or empty: {PEER_CASES / name}")
    return row


# ------------------------------------------------------------------ IK-Geo peer cases


@pytest.mark.parametrize("row", _peer_rows("sp_1.csv"))
def test_sp1_peer_cases(row: Array | None) -> None:
    """IK-Geo sp_1 (p1, k, p2, θ): our θ for R(k,θ)p1 ≈ p2 equals theirs within 1e-9 mod 2π."""
    row = _peer_case(row, "sp_1.csv")
    p1, k, p2, theta = row[0:3], row[3:6], row[6:9], row[9]
    assert ang_err(subproblem_1(k, p1, p2), theta) < CASE_TOL
    batch_theta, _ = subproblem_1_batch(k, p1, p2)
    assert ang_err(batch_theta, theta) < CASE_TOL


@pytest.mark.parametrize("row", _peer_rows("sp_2.csv"))
def test_sp2_peer_cases(row: Array | None) -> None:
    """IK-Geo sp_2 R(k1,θ1)p1 = R(k2,θ2)p2 maps to p = p2, q = p1, (−θ1, θ2); one of our rows
    matches within 1e-9 mod 2π (scalar and batch)."""
    row = _peer_case(row, "sp_2.csv")
    p1, k1, k2, p2 = row[0:3], row[3:6], row[6:9], row[9:12]
    expected = np.array([-row[12], row[13]])
    thetas = subproblem_2(k1, k2, p2, p1)
    assert ang_err(thetas, expected).max(axis=1).min() < CASE_TOL, thetas
    batch, _ = subproblem_2_batch(k1, k2, p2, p1)
    assert ang_err(batch, expected).max(axis=1).min() < CASE_TOL, batch


# ------------------------------------------------------------------------- subproblem 1


@given(k=unit_vectors(), p=unit_vectors(), scale=scales, theta=angles)
@SETTINGS
def test_sp1_round_trip(k: Array, p: Array, scale: float, theta: float) -> None:
    """q = R(k,θ)p with p off the axis: SP1 returns θ mod 2π, exactly (is_ls False)."""
    assume(np.linalg.norm(np.cross(k, p)) > 0.1)
    p = scale * p
    q = rot(k, theta) @ p
    sol = solve_subproblem_1(k, p, q)
    assert isinstance(sol, Subproblem1Solution)
    assert not sol.is_ls
    assert ang_err(sol.theta, theta) < 1e-9
    assert np.linalg.norm(rot(k, sol.theta) @ p - q) <= 1e-10 * scale


@given(k=unit_vectors(), p=unit_vectors(), q=unit_vectors(), sp=scales, sq=scales)
@SETTINGS
def test_sp1_least_squares(k: Array, p: Array, q: Array, sp: float, sq: float) -> None:
    """When k·p ≠ k·q or |p| ≠ |q| (beyond 1e-6) the result is flagged LS and is the global
    minimiser of ‖R(k,θ)p − q‖ (checked against ±h steps and a 1° grid)."""
    p, q = sp * p, sq * q
    assume(abs(k @ (p - q)) > 1e-6 or abs(sp - sq) > 1e-6)
    sol = solve_subproblem_1(k, p, q)
    assert sol.is_ls

    def f(t: Array) -> Array:
        return np.linalg.norm(rotation_about_axis(k, t) @ p - q, axis=-1)

    best = f(np.asarray(sol.theta))
    steps = np.array([1e-4, 1e-2, 0.3])
    trial = np.concatenate([sol.theta + steps, sol.theta - steps, np.linspace(-np.pi, np.pi, 361)])
    assert best <= f(trial).min() + 1e-12


def test_sp1_degenerate_inputs() -> None:
    """A zero axis raises ValueError naming it; p exactly on the axis gives atan2(0, 0) = 0."""
    with pytest.raises(ValueError, match="k"):
        subproblem_1(np.zeros(3), [1.0, 0, 0], [0, 1.0, 0])
    assert subproblem_1([0, 0, 1.0], [0, 0, 2.0], [0, 0, 2.0]) == 0.0


# ------------------------------------------------------------------------- subproblem 2


@given(
    k1=unit_vectors(),
    k2=unit_vectors(),
    p=unit_vectors(),
    scale=scales,
    a=angles,
    b=angles,
)
@SETTINGS
def test_sp2_round_trip(k1: Array, k2: Array, p: Array, scale: float, a: float, b: float) -> None:
    """q = R(k1,a)R(k2,b)p, well conditioned (axes ≥ ~6° apart, p and q off their axes,
    away from tangency): is_ls False, two rows, (a, b) among them mod 2π within 1e-9 and
    every row reproduces q to 1e-10·|p|."""
    n = np.cross(k1, k2)
    assume(np.linalg.norm(n) > 0.1)
    c = rot(k2, b) @ p
    q = rot(k1, a) @ c
    assume(np.linalg.norm(np.cross(k2, p)) > 0.1 and np.linalg.norm(np.cross(k1, q)) > 0.1)
    # The tangent case (c in span(k1, k2)) amplifies rounding by a square root.
    assume((c @ n) ** 2 / (n @ n) > 1e-3)
    p, q = scale * p, scale * q
    sol = solve_subproblem_2(k1, k2, p, q)
    assert isinstance(sol, Subproblem2Solution)
    assert not sol.is_ls
    assert sol.thetas.shape == (2, 2)
    assert ang_err(sol.thetas, [a, b]).max(axis=1).min() < 1e-9
    for t1, t2 in sol.thetas:
        assert np.linalg.norm(rot(k1, t1) @ rot(k2, t2) @ p - q) <= 1e-10 * scale


@given(k1=unit_vectors(), k2=unit_vectors(), p=unit_vectors(), a=angles, b=angles, s=scales)
@SETTINGS
def test_sp2_length_mismatch(k1: Array, k2: Array, p: Array, a: float, b: float, s: float) -> None:
    """q = s·R(k1,a)R(k2,b)p with s ≠ 1: flagged LS, yet the rows still rotate p̂ onto q̂
    exactly and include (a, b)."""
    assume(abs(s - 1) > 1e-6 and np.linalg.norm(np.cross(k1, k2)) > 0.1)
    c = rot(k2, b) @ p
    q = rot(k1, a) @ c
    n = np.cross(k1, k2)
    assume(np.linalg.norm(np.cross(k2, p)) > 0.1 and np.linalg.norm(np.cross(k1, q)) > 0.1)
    assume((c @ n) ** 2 / (n @ n) > 1e-3)
    sol = solve_subproblem_2(k1, k2, p, s * q)
    assert sol.is_ls
    assert ang_err(sol.thetas, [a, b]).max(axis=1).min() < 1e-9
    for t1, t2 in sol.thetas:
        assert np.linalg.norm(rot(k1, t1) @ rot(k2, t2) @ p - q) < 1e-10


def sp2_objective(k1: Array, k2: Array, p: Array, q: Array, t1: Array, t2: Array) -> Array:
    """‖R(k1,θ1)R(k2,θ2)p − q‖ on the grid t1 × t2, shape (len(t1), len(t2))."""
    r2 = rotation_about_axis(k2, t2) @ p
    r12 = np.einsum("aij,bj->abi", rotation_about_axis(k1, t1), r2)
    return np.linalg.norm(r12 - q, axis=-1)


@given(k1=unit_vectors(), k2=unit_vectors(), p=unit_vectors(), q=unit_vectors(), s=scales)
@settings(SETTINGS, suppress_health_check=[HealthCheck.filter_too_much])  # most draws meet
def test_sp2_least_squares(k1: Array, k2: Array, p: Array, q: Array, s: float) -> None:
    """When the circles swept by p̂ about k2 and by q̂ about k1 never meet (checked
    independently, margin 1e-3) the answer is flagged LS, has one row (batch: as good),
    and is no worse than ±h perturbations or a 2° grid, for ‖R(k1,θ1)R(k2,θ2)p − q‖
    with |q| ≠ |p| and for its unit-vector form."""
    assume(np.linalg.norm(np.cross(k1, k2)) > 0.1)
    assume(circles_apart(k1, k2, p, q) > 1e-3)
    sol = solve_subproblem_2(k1, k2, p, s * q)
    assert sol.is_ls
    assert sol.thetas.shape == (1, 2)
    batch, batch_ls = subproblem_2_batch(k1, k2, p, s * q)
    assert batch_ls
    t1, t2 = sol.thetas[0]
    # Compare by objective: with p̂ or q̂ on its axis the angle itself is arbitrary.
    best = sp2_objective(k1, k2, p, q, sol.thetas[:, 0], sol.thetas[:, 1])
    for row in batch:
        assert abs(sp2_objective(k1, k2, p, q, row[:1], row[1:]) - best) < 1e-12
    h = np.array([-0.3, -1e-2, -1e-4, 0.0, 1e-4, 1e-2, 0.3])
    grid = np.linspace(-np.pi, np.pi, 181)
    for target in (s * q, q):
        best = sp2_objective(k1, k2, p, target, sol.thetas[:, 0], sol.thetas[:, 1])[0, 0]
        near = sp2_objective(k1, k2, p, target, t1 + h, t2 + h)
        coarse = sp2_objective(k1, k2, p, target, grid, grid)
        assert best <= min(near.min(), coarse.min()) + 1e-12


def test_sp2_tangent() -> None:
    """Circles that touch at one point (c = (0.6, 0, 0.8) in span(k1, k2)) give exact
    answer(s) at that point: is_ls False and every row ≈ (π/2, −π/2)."""
    k1, k2 = np.array([0.0, 0, 1]), np.array([1.0, 0, 0])
    sol = solve_subproblem_2(k1, k2, [0.6, -0.8, 0.0], [0.0, 0.6, 0.8])
    assert not sol.is_ls
    assert sol.thetas.shape[0] in (1, 2)
    assert ang_err(sol.thetas, [np.pi / 2, -np.pi / 2]).max() < 1e-7


def test_sp2_errors() -> None:
    """Parallel axes and zero-length vectors raise ValueError quoting the offending values;
    the batch kernel returns NaN with is_ls True for them instead."""
    z = [0.0, 0.0, 1.0]
    with pytest.raises(ValueError, match=r"parallel.*k1=.*k2="):
        subproblem_2(z, [0.0, 0.0, -1.0], [1.0, 0, 0], [0, 1.0, 0])
    with pytest.raises(ValueError, match="p="):
        subproblem_2(z, [1.0, 0, 0], [0.0, 0, 0], [0, 1.0, 0])
    with pytest.raises(ValueError, match="k2="):
        subproblem_2(z, [0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0])
    theta, is_ls = subproblem_2_batch([z, z], [z, [1.0, 0, 0]], [1.0, 0, 0], [0, 1.0, 0])
    assert np.isnan(theta[0]).all() and is_ls[0]
    assert np.isfinite(theta[1]).all()


# ------------------------------------------------------------------- batch == scalar


def _random_batch(rng: np.random.Generator, n: int) -> tuple[Array, Array, Array, Array]:
    """Half exact SP2 instances (q = R R p), half random p, q (mostly least squares)."""

    def units(m: int) -> Array:
        v = rng.normal(size=(m, 3))
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    k1, k2 = units(n), units(n)
    p = units(n) * rng.uniform(0.1, 10, size=(n, 1))
    a, b = rng.uniform(-np.pi, np.pi, size=(2, n))
    R = rotation_about_axis(k1, a) @ rotation_about_axis(k2, b)
    q = np.einsum("nij,nj->ni", R, p)
    q[n // 2 :] = rng.normal(size=(n - n // 2, 3))
    return k1, k2, p, q


@given(seed=st.integers(0, 2**32 - 1))
@settings(deadline=None, max_examples=20)
def test_batch_kernels_match_scalar(seed: int) -> None:
    """On random batches subproblem_1_batch / subproblem_2_batch give the scalar angles
    (within 1e-9 mod 2π) and the same is_ls flags; single-row answers fill both rows."""
    k1, k2, p, q = _random_batch(np.random.default_rng(seed), 64)
    theta1, ls1 = subproblem_1_batch(k1, p, q)
    theta2, ls2 = subproblem_2_batch(k1, k2, p, q)
    assert theta1.shape == ls1.shape == (64,) and theta2.shape == (64, 2, 2)
    for i in range(64):
        s1 = solve_subproblem_1(k1[i], p[i], q[i])
        assert ang_err(theta1[i], s1.theta) < 1e-11 and ls1[i] == s1.is_ls
        s2 = solve_subproblem_2(k1[i], k2[i], p[i], q[i])
        assert ls2[i] == s2.is_ls
        expected = s2.thetas if s2.thetas.shape[0] == 2 else np.repeat(s2.thetas, 2, axis=0)
        # Both evaluate γ = √g in a different order; near tangency (small g) its rounding
        # grows like eps/√g, so random batches see up to ~1e-11 here and there.
        assert ang_err(theta2[i], expected).max() < 1e-9, (i, theta2[i], expected)


def test_batch_broadcasting() -> None:
    """Batch kernels broadcast: axes (6, 3) against vectors (10, 6, 3) give (10, 6[, 2, 2])."""
    k1, k2, p, q = _random_batch(np.random.default_rng(7), 60)
    theta, is_ls = subproblem_2_batch(k1[:6], k2[:6], p.reshape(10, 6, 3), q.reshape(10, 6, 3))
    assert theta.shape == (10, 6, 2, 2) and is_ls.shape == (10, 6)
    ref, _ = subproblem_2_batch(np.tile(k1[:6], (10, 1)), np.tile(k2[:6], (10, 1)), p, q)
    np.testing.assert_array_equal(theta.reshape(60, 2, 2), ref)
    theta1, ls1 = subproblem_1_batch(k1[0], p.reshape(10, 6, 3), q.reshape(10, 6, 3))
    assert theta1.shape == ls1.shape == (10, 6)


# --------------------------------------------------------------- SO(3) / SE(3) maps


@given(w=st.tuples(coords, coords, coords), v=st.tuples(coords, coords, coords))
@SETTINGS
def test_hat_is_cross_product(w: tuple[float, ...], v: tuple[float, ...]) -> None:
    """hat(w) is skew-symmetric and hat(w) v = w × v."""
    W = hat(w)
    assert_close(W, -W.T)
    assert_close(W @ np.array(v), np.cross(w, v), atol=1e-15)


def test_rotation_right_hand_rule() -> None:
    """R(z, π/2) maps x to y and R(x, π/2) maps y to z (right-hand rule)."""
    ex, ey, ez = np.eye(3)
    assert_close(rotation_about_axis(ez, np.pi / 2) @ ex, ey, atol=1e-15)
    assert_close(rotation_about_axis(ex, np.pi / 2) @ ey, ez, atol=1e-15)


@given(k=unit_vectors(), theta=st.floats(-10, 10, allow_nan=False))
@SETTINGS
def test_rotation_matches_expm(k: Array, theta: float) -> None:
    """rotation_about_axis(k, θ) = exp_so3(kθ) = expm(k̂θ) to 1e-12."""
    R = rotation_about_axis(k, theta)
    assert_close(R, expm(hat(k) * theta), atol=1e-12)
    assert_close(exp_so3(k * theta), R, atol=1e-12)


twist_coords = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)


@given(xi=st.lists(twist_coords, min_size=6, max_size=6), theta=twist_coords)
@SETTINGS
def test_exp_twist_matches_expm(xi: list[float], theta: float) -> None:
    """exp_twist(ξ, θ) equals the series matrix exponential of ξ̂θ (any ω, not only unit)."""
    x = np.array(xi)
    assert_close(exp_twist(x, theta), expm(twist_matrix(x) * theta), atol=1e-10)


@pytest.mark.parametrize("w_scale", [0.0, 1e-12, 1e-6, 1e-3, 1e-2, 1.0])
def test_exp_twist_small_rotation(w_scale: float) -> None:
    """Across the series/closed-form switch and down to ω = 0 (pure translation vθ) the
    exponential matches expm to 1e-13."""
    x = np.array([0.3, -1.2, 0.7, 0.6, 0.0, -0.8])
    x[3:] *= w_scale
    for theta in (0.5, 2.0):
        assert_close(exp_twist(x, theta), expm(twist_matrix(x) * theta), atol=1e-13)


@given(axis=unit_vectors(), point=st.tuples(coords, coords, coords), theta=angles)
@SETTINGS
def test_joint_twists(axis: Array, point: tuple[float, ...], theta: float) -> None:
    """A revolute twist fixes its point and rotates by R(ω, θ); a prismatic twist translates
    by θ v̂ (ω and v normalised)."""
    q = np.array(point)
    g = exp_twist(revolute_twist(3 * axis, q), theta)
    assert_close(g[:3, :3], rotation_about_axis(axis, theta), atol=1e-12)
    assert_close(g[:3, :3] @ q + g[:3, 3], q, atol=1e-12)
    g = exp_twist(prismatic_twist(2 * axis), theta)
    assert_close(g[:3, :3], np.eye(3), atol=1e-15)
    assert_close(g[:3, 3], theta * axis, atol=1e-15)


LOG_ANGLES = [0.0, 1e-12, 1e-8, 1e-3, 1.0, np.pi / 2 - 1e-3, np.pi / 2, np.pi / 2 + 1e-3]
LOG_ANGLES += [np.pi - d for d in (0.1, 1e-4, 1e-8, 1e-12)] + [np.pi]


@pytest.mark.parametrize("theta", LOG_ANGLES)
def test_log_so3_round_trip(theta: float) -> None:
    """For angles from 0 to π (incl. near π): exp_so3(log_so3(R)) = R to 1e-12, |log R| = θ
    and log R = θk (±θk at exactly π, where both are valid); the batch call agrees."""
    rng = np.random.default_rng(3)
    ks = rng.normal(size=(16, 3))
    ks /= np.linalg.norm(ks, axis=1, keepdims=True)
    ks[:3] = np.eye(3)
    R = rotation_about_axis(ks, np.full(16, theta))
    r = log_so3(R)
    assert r.shape == (16, 3)
    assert_close(exp_so3(r), R, atol=1e-12)
    assert_close(np.linalg.norm(r, axis=1), theta, atol=1e-12)
    signs = np.where(np.sum(r * ks, axis=1) < 0, -1.0, 1.0) if theta == np.pi else 1.0
    assert_close(r, theta * ks * np.reshape(signs, (-1, 1)), atol=1e-11)
    for i in range(16):
        assert_close(log_so3(R[i]), r[i], atol=1e-15)


@given(k=unit_vectors(), theta=st.floats(0.0, np.pi - 1e-6, allow_nan=False))
@SETTINGS
def test_log_exp_so3(k: Array, theta: float) -> None:
    """log_so3(exp_so3(r)) = r for |r| < π."""
    assert_close(log_so3(exp_so3(k * theta)), k * theta, atol=1e-10)


def test_batch_shapes_broadcast() -> None:
    """Leading batch shapes broadcast: ξ (5, 1, 6) with θ (4,) → (5, 4, 4, 4), each entry equal
    to the unbatched call; likewise rotation, exp/log SO(3) and adjoint."""
    rng = np.random.default_rng(11)
    xi, theta = rng.normal(size=(5, 1, 6)), rng.normal(size=4)
    g = exp_twist(xi, theta)
    assert g.shape == (5, 4, 4, 4)
    for i in range(5):
        for j in range(4):
            assert_close(g[i, j], exp_twist(xi[i, 0], theta[j]), atol=1e-15)
    assert rotation_about_axis([0.0, 0, 1], theta).shape == (4, 3, 3)
    assert exp_so3(rng.normal(size=(2, 7, 3))).shape == (2, 7, 3, 3)
    assert log_so3(exp_so3(rng.normal(size=(2, 7, 3)))).shape == (2, 7, 3)
    assert hat(rng.normal(size=(2, 7, 3))).shape == (2, 7, 3, 3)
    Ad = adjoint(g)
    assert Ad.shape == (5, 4, 6, 6)
    assert_close(Ad[2, 1], adjoint(g[2, 1]), atol=1e-15)


@given(
    eta=st.lists(twist_coords, min_size=6, max_size=6),
    xi=st.lists(twist_coords, min_size=6, max_size=6),
    theta=twist_coords,
)
@SETTINGS
def test_adjoint_conjugation(eta: list[float], xi: list[float], theta: float) -> None:
    """g exp(ξ̂θ) g⁻¹ = exp((Ad_g ξ)^θ), and Ad is a homomorphism with Ad_{g⁻¹} = Ad_g⁻¹."""
    g = exp_twist(np.array(eta), 1.0)
    x = np.array(xi)
    lhs = g @ exp_twist(x, theta) @ np.linalg.inv(g)
    assert_close(lhs, exp_twist(adjoint(g) @ x, theta), atol=1e-9)
    h = exp_twist(x, theta)
    assert_close(adjoint(g @ h), adjoint(g) @ adjoint(h), atol=1e-9)
    assert_close(adjoint(np.linalg.inv(g)), np.linalg.inv(adjoint(g)), atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(
    st.floats(-6, 1),  # log10 of the rotation angle: from tiny to large
    st.integers(0, 2**31 - 1),
)
def test_left_jacobian_maps_rotation_vector_rates_to_angular_velocity(
    log_scale: float, seed: int
) -> None:
    """ω = J_l(φ) φ̇ and ω̇ = J_l φ̈ + J̇_l φ̇ for R(t) = exp(φ(t)), against central differences."""
    from control.screws import so3_left_jacobian, so3_left_jacobian_dot

    rng = np.random.default_rng(seed)
    phi = rng.normal(size=3)
    phi *= 10**log_scale / np.linalg.norm(phi)
    pd, pdd = rng.normal(size=3), rng.normal(size=3)
    h = 1e-6

    def path(t: float) -> np.ndarray:
        return phi + pd * t + 0.5 * pdd * t * t

    W = (exp_so3(path(h)) - exp_so3(path(-h))) / (2 * h) @ exp_so3(path(0.0)).T
    omega_fd = np.array([W[2, 1], W[0, 2], W[1, 0]])
    np.testing.assert_allclose(so3_left_jacobian(phi) @ pd, omega_fd, atol=1e-8)

    def omega(t: float) -> np.ndarray:
        return so3_left_jacobian(path(t)) @ (pd + pdd * t)

    alpha_fd = (omega(h) - omega(-h)) / (2 * h)
    alpha = so3_left_jacobian(phi) @ pdd + so3_left_jacobian_dot(phi, pd) @ pd
    np.testing.assert_allclose(alpha, alpha_fd, atol=1e-7)
