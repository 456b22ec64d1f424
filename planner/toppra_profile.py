"""The time-optimal speed profile along a fixed path without jerk limits, with toppra,
and what both profile stages share: the path derivatives of every limited quantity and
the limits themselves.

**toppra** (Pham & Pham, *A new approach to time-optimal path parameterization based
on reachability analysis*, IEEE T-RO 34(3), 2018; seidel solver): the time-optimal s(t)
without jerk limits, from linear constraints on (u, x) = (s̈, ṡ²) at the gridpoints.
Slider and platform speeds bound x; slider accelerations q' u + q'' x, slider forces
a_τ u + b_τ x + c_τ and the platform's translational and angular accelerations bound
(u, x), a norm |y' u + y'' x| ≤ B by the 32-gon circumscribing its ellipse, so toppra's
duration is a lower bound (at most 0.5 % optimistic). It is the baseline of the
benchmark, and its profile, smoothed, the first reference of the jerk-limited SQP
(:mod:`planner.retime`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from toppra.algorithm import TOPPRA
from toppra.constraint import DiscretizationType, LinearConstraint
from toppra.interpolator import AbstractGeometricPath

from control.errors import PlanningFailedError
from control.robot import Robot

Array = NDArray[np.float64]

_POLYGON = 32  # sides of the polygon circumscribing a norm bound in toppra


@dataclass(frozen=True, eq=False)
class PathDerivatives:
    """Path derivatives of every limited quantity at M path positions (per metre of s).

    q1, q2, q3: slider q', q'', q''' (M, 6); fu, fx, f0: force coefficients (M, 6),
    τ = fu s̈ + fx ṡ² + f0; p1..p3, w1..w3: the platform's [p', p'', p'''] and
    [ω', ω'', ω'''] (M, 3). Where given, q4, dfu, dfx, df0, w4 are the next path
    derivatives of q3, of the force coefficients and of w3 (those of q1, q2, p1, p2, w1, w2
    are the next fields, and p'''' = 0 on a cubic spline): the jerk-limited stage
    linearizes its constraints in s with them.
    """

    q1: Array
    q2: Array
    q3: Array
    fu: Array
    fx: Array
    f0: Array
    p1: Array
    p2: Array
    p3: Array
    w1: Array
    w2: Array
    w3: Array
    q4: Array | None = None
    dfu: Array | None = None
    dfx: Array | None = None
    df0: Array | None = None
    w4: Array | None = None


TermsAt = Callable[[Array], PathDerivatives]


def limit_bounds(robot: Robot, speed: float) -> dict[str, float]:
    """Every limit [SI], keyed as in :class:`planner.limits.LimitReport`; the platform's
    scaled by ``speed`` as a time scale (speed, acceleration, jerk × λ, λ², λ³)."""
    s, p = robot.limits.slider, robot.limits.platform
    return {
        "slider_velocity": s.velocity,
        "slider_acceleration": s.acceleration,
        "slider_jerk": s.jerk,
        "slider_force": s.force,
        "platform_velocity": p.velocity * speed,
        "platform_angular_velocity": p.angular_velocity * speed,
        "platform_acceleration": p.acceleration * speed**2,
        "platform_angular_acceleration": p.angular_acceleration * speed**2,
        "platform_jerk": p.jerk * speed**3,
        "platform_angular_jerk": p.angular_jerk * speed**3,
    }


def speed_cap(d: PathDerivatives, b: dict[str, float]) -> Array:
    """Largest ṡ (M,) at which every slider and platform speed holds: |y'| ṡ ≤ bound."""
    with np.errstate(divide="ignore"):
        caps = np.stack([
            b["slider_velocity"] / np.abs(d.q1).max(axis=1),
            b["platform_velocity"] / np.linalg.norm(d.p1, axis=1),
            b["platform_angular_velocity"] / np.linalg.norm(d.w1, axis=1),
        ])  # fmt: skip
    out: Array = caps.min(axis=0)
    return out


class _Interval(AbstractGeometricPath):
    """The path as toppra sees it: only its interval (the constraints carry the geometry)."""

    def __init__(self, length: float) -> None:
        self._interval = np.array([0.0, length])

    @property
    def dof(self) -> int:
        return 1

    @property
    def path_interval(self) -> Array:
        return self._interval


class _PathConstraint(LinearConstraint):
    """toppra's canonical linear constraint a u + b x + c ≤ g with F = I (identical at every
    gridpoint), plus x ≤ x_max; every row precomputed, vectorized over the gridpoints."""

    def __init__(self, a: Array, b: Array, c: Array, g: Array, xmax: Array) -> None:
        super().__init__()
        self.discretization_type = DiscretizationType.Collocation
        self.identical = True
        self._a, self._b, self._c, self._g = a, b, c, g
        self._xbound = np.column_stack([np.zeros_like(xmax), xmax])

    def compute_constraint_params(
        self, path: object, gridpoints: Array
    ) -> tuple[Array, Array, Array, Array, Array, None, Array]:
        F = np.eye(self._a.shape[1])
        return self._a, self._b, self._c, F, self._g, None, self._xbound


def _polygon_rows(y1: Array, y2: Array) -> tuple[Array, Array]:
    """Coefficients (M, m) on u and x of the m facets circumscribing |y1 u + y2 x| ≤ 1.

    |w|² = (u, x) G (u, x)ᵀ with G = [y1 y2]ᵀ[y1 y2] = V Λ Vᵀ; facets n_j · Λ^½ Vᵀ (u, x)
    ≤ 1, n_j = (cos θ_j, sin θ_j). Eigenvalues, unlike a Cholesky factor, take the
    degenerate plane (y2 ∥ y1, e.g. a straight line) as it is.
    """
    G = np.stack(
        [
            np.stack([np.sum(y1 * y1, 1), np.sum(y1 * y2, 1)], -1),
            np.stack([np.sum(y1 * y2, 1), np.sum(y2 * y2, 1)], -1),
        ],
        -2,
    )
    lam, V = np.linalg.eigh(G)
    L = V * np.sqrt(np.maximum(lam, 0.0))[:, None, :]  # columns √λ_i v_i
    th = 2 * np.pi * np.arange(_POLYGON) / _POLYGON
    n = np.stack([np.cos(th), np.sin(th)], -1)  # (m, 2)
    rows = np.matmul(L, n.T).transpose(0, 2, 1)  # (M, m, 2): n_j · Λ^½ Vᵀ
    return rows[..., 0], rows[..., 1]


@dataclass(frozen=True, eq=False)
class ToppraProfile:
    """toppra's profile: ṡ at the gridpoints, s̈ constant between them."""

    grid: Array
    sd: Array
    t: Array

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def fir(self, t: Array, tau: float) -> tuple[Array, Array, Array]:
        """s, ṡ, s̈ at t of this profile with s̈ averaged over the last ``tau`` seconds:
        s_f(t) = (I(t) − I(t − τ))/τ with I = ∫ s dt, exactly (s is piecewise quadratic)."""
        x = self.sd**2
        u = np.diff(x) / (2 * np.diff(self.grid))
        d = np.diff(self.t)
        S = self.grid[-1]
        C = np.concatenate(
            [[0.0], np.cumsum(self.grid[:-1] * d + self.sd[:-1] * d**2 / 2 + u * d**3 / 6)]
        )

        def integral(tt: Array) -> Array:
            i = np.clip(np.searchsorted(self.t, tt, side="right") - 1, 0, len(u) - 1)
            tau_ = np.clip(tt - self.t[i], 0.0, d[i])
            inside = C[i] + self.grid[i] * tau_ + self.sd[i] * tau_**2 / 2 + u[i] * tau_**3 / 6
            after = C[-1] + S * (tt - self.t[-1])
            out: Array = np.where(tt <= 0, 0.0, np.where(tt >= self.t[-1], after, inside))
            return out

        s0, v0, _ = self.at(np.maximum(t, 0.0))
        s1, v1, _ = self.at(np.maximum(t - tau, 0.0))
        before = (t - tau) < 0
        s1, v1 = np.where(before, 0.0, s1), np.where(before, 0.0, v1)
        return (integral(t) - integral(t - tau)) / tau, (s0 - s1) / tau, (v0 - v1) / tau

    def at(self, t: Array) -> tuple[Array, Array, Array]:
        """s, ṡ, s̈ at times t (rest at the end after the duration)."""
        x = self.sd**2
        u = np.diff(x) / (2 * np.diff(self.grid))
        i = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(u) - 1)
        tau = np.clip(t - self.t[i], 0.0, np.diff(self.t)[i])
        s = self.grid[i] + self.sd[i] * tau + 0.5 * u[i] * tau**2
        sd = self.sd[i] + u[i] * tau
        after = t >= self.t[-1]
        return (
            np.where(after, self.grid[-1], s),
            np.where(after, 0.0, sd),
            np.where(after, 0.0, u[i]),
        )


def toppra_profile(grid: Array, d: PathDerivatives, b: dict[str, float]) -> ToppraProfile:
    """Time-optimal rest-to-rest profile without jerk limits (TOPPRA, seidel solver)."""
    cap = speed_cap(d, b)
    xmax = np.minimum(cap, 1e6) ** 2
    pa, pb = _polygon_rows(d.p1, d.p2)
    wa, wb = _polygon_rows(d.w1, d.w2)
    zero6, zerom = np.zeros_like(d.q1), np.zeros_like(pa)
    a = np.concatenate([d.q1, -d.q1, d.fu, -d.fu, pa, wa], axis=1)
    bb = np.concatenate([d.q2, -d.q2, d.fx, -d.fx, pb, wb], axis=1)
    c = np.concatenate([zero6, zero6, d.f0, -d.f0, zerom, zerom], axis=1)
    m = pa.shape[1]
    g = np.concatenate([
        np.full(12, b["slider_acceleration"]),
        np.full(12, b["slider_force"]),
        np.full(m, b["platform_acceleration"]),
        np.full(m, b["platform_angular_acceleration"]),
    ])  # fmt: skip
    algo = TOPPRA(
        [_PathConstraint(a, bb, c, g, xmax)],
        _Interval(float(grid[-1])),
        gridpoints=grid,
        solver_wrapper="seidel",
    )
    _, sd, _ = algo.compute_parameterization(0.0, 0.0)
    if sd is None or not np.all(np.isfinite(sd)):
        raise PlanningFailedError(
            f"toppra found no parametrization: {algo.problem_data.return_code}",
            status=str(algo.problem_data.return_code),
        )
    sd = np.maximum(np.asarray(sd, dtype=float), 0.0)
    dt = 2 * np.diff(grid) / (sd[:-1] + sd[1:])
    return ToppraProfile(grid, sd, np.concatenate([[0.0], np.cumsum(dt)]))
