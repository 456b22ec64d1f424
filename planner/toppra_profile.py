"""The time-optimal speed profile along a fixed path without jerk limits, with toppra,
and what both profile stages share: the path derivatives of every limited quantity and
the limits themselves.

**toppra** (Pham & Pham, *A new approach to time-optimal path parameterization based
on reachability analysis*, IEEE T-RO 34(3), 2018; seidel solver): the time-optimal s(t)
without jerk limits, from linear constraints on (u, x) = (s̈, ṡ²) at the gridpoints.
Slider and platform speeds bound x; slider accelerations q' u + q'' x, slider forces
a_τ u + b_τ x + c_τ and the platform's translational and angular accelerations bound
(u, x), a norm |y' u + y'' x| ≤ B by the 32-gon circumscribing its ellipse, so toppra's
duration is a lower bound (at most 0.5 % optimistic). A slider row that cannot bind
anywhere on the path is left out (:func:`toppra_rows`), which changes nothing but the
work. It is the baseline of the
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
    """toppra's canonical linear constraint F (a u + b x + c) ≤ g with one F at every
    gridpoint (``identical``), plus x ≤ x_max. F maps a few coefficients per gridpoint to
    every row (:func:`toppra_rows`): toppra forms F a, F b, F c once, as a product of that low
    rank, which stays small enough for the BLAS to do it in one thread."""

    def __init__(self, a: Array, b: Array, c: Array, F: Array, g: Array, xmax: Array) -> None:
        super().__init__()
        self.discretization_type = DiscretizationType.Collocation
        self.identical = True
        self._a, self._b, self._c, self._F, self._g = a, b, c, F, g
        self._xbound = np.column_stack([np.zeros_like(xmax), xmax])

    def compute_constraint_params(
        self, path: object, gridpoints: Array
    ) -> tuple[Array, Array, Array, Array, Array, None, Array]:
        return self._a, self._b, self._c, self._F, self._g, None, self._xbound


def _ellipse_factor(y1: Array, y2: Array) -> Array:
    """L (M, 2, 2) with |y1 u + y2 x|² = |Lᵀ (u, x)|²: G = [y1 y2]ᵀ[y1 y2] = V Λ Vᵀ,
    L = V Λ^½. Eigenvalues, unlike a Cholesky factor, take the degenerate plane (y2 ∥ y1,
    e.g. a straight line) as it is."""
    G = np.stack(
        [
            np.stack([np.sum(y1 * y1, 1), np.sum(y1 * y2, 1)], -1),
            np.stack([np.sum(y1 * y2, 1), np.sum(y2 * y2, 1)], -1),
        ],
        -2,
    )
    lam, V = np.linalg.eigh(G)
    out: Array = V * np.sqrt(np.maximum(lam, 0.0))[:, None, :]  # columns √λ_i v_i
    return out


def _polygon() -> Array:
    """The outward normals n_j (m, 2) of the m-gon circumscribing the disc |Lᵀ (u, x)| ≤ B,
    facets n_j · Lᵀ (u, x) ≤ B: the polygon around the ellipse of |y1 u + y2 x| ≤ B."""
    th = 2 * np.pi * np.arange(_POLYGON) / _POLYGON
    out: Array = np.stack([np.cos(th), np.sin(th)], -1)
    return out


def toppra_rows(
    d: PathDerivatives, b: dict[str, float], xmax: Array, *, prune: bool = True
) -> tuple[Array, Array, Array, Array, Array]:
    """a, b, c (M, 16) and F (r, 16), g (r,): toppra's rows F (a u + b x + c) ≤ g.

    Per gridpoint the coefficients are q', q'' (slider accelerations), the force's a_τ,
    b_τ, c_τ and the two ellipse factors' rows (:func:`_ellipse_factor`); F takes them to
    ± each slider acceleration and force and to the facets of both polygons. A slider row
    that cannot bind anywhere on the path is left out, exactly: on the feasible set
    x ∈ [0, x_max] and, by the platform's polygons (inside |w| ≤ B / cos(π/m)),
    |u| ≤ (B / cos(π/m) + |y''| x_max) / |y'|, so |q' u + q'' x| ≤ |q'| u_max + |q''| x_max
    (and |c_τ| more for a force); where that stays within the bound at every gridpoint,
    the row is redundant (``prune=False`` keeps it all the same)."""
    Lp, Lw = _ellipse_factor(d.p1, d.p2), _ellipse_factor(d.w1, d.w2)
    zero6, zero2 = np.zeros_like(d.q1), np.zeros((len(d.q1), 2))
    a = np.concatenate([d.q1, d.fu, Lp[:, 0], Lw[:, 0]], axis=1)
    bb = np.concatenate([d.q2, d.fx, Lp[:, 1], Lw[:, 1]], axis=1)
    c = np.concatenate([zero6, d.f0, zero2, zero2], axis=1)
    n = _polygon()
    eye, m = np.eye(6), len(n)
    F = np.zeros((24 + 2 * m, 16))
    F[0:6, 0:6], F[6:12, 0:6] = eye, -eye
    F[12:18, 6:12], F[18:24, 6:12] = eye, -eye
    F[24 : 24 + m, 12:14], F[24 + m :, 14:16] = n, n
    g = np.concatenate([
        np.full(12, b["slider_acceleration"]), np.full(12, b["slider_force"]),
        np.full(m, b["platform_acceleration"]), np.full(m, b["platform_angular_acceleration"]),
    ])  # fmt: skip
    # The largest |u| the platform's polygons leave, wherever the speed is bounded.
    wide = 1.0 / np.cos(np.pi / m)
    with np.errstate(divide="ignore", invalid="ignore"):
        u_max = np.minimum(
            (b["platform_acceleration"] * wide + np.linalg.norm(d.p2, axis=1) * xmax)
            / np.linalg.norm(d.p1, axis=1),
            (b["platform_angular_acceleration"] * wide + np.linalg.norm(d.w2, axis=1) * xmax)
            / np.linalg.norm(d.w1, axis=1),
        )
    u_max = np.where(np.isfinite(u_max) & (xmax < 1e11), u_max, np.inf)[:, None]
    with np.errstate(invalid="ignore"):
        reach_acc = np.abs(d.q1) * u_max + np.abs(d.q2) * xmax[:, None]
        reach_force = np.abs(d.fu) * u_max + np.abs(d.fx) * xmax[:, None] + np.abs(d.f0)
    binds_acc = ~np.all(reach_acc <= b["slider_acceleration"], axis=0)  # NaN (0·inf) binds
    binds_force = ~np.all(reach_force <= b["slider_force"], axis=0)
    keep = np.concatenate([binds_acc, binds_acc, binds_force, binds_force, np.ones(2 * m, bool)])
    keep |= not prune
    return a, bb, c, F[keep], g[keep]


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


def toppra_profile(
    grid: Array, d: PathDerivatives, b: dict[str, float], *, prune: bool = True
) -> ToppraProfile:
    """Time-optimal rest-to-rest profile without jerk limits (TOPPRA, seidel solver), from
    the rows of :func:`toppra_rows`."""
    cap = speed_cap(d, b)
    xmax = np.minimum(cap, 1e6) ** 2
    a, bb, c, F, g = toppra_rows(d, b, xmax, prune=prune)
    algo = TOPPRA(
        [_PathConstraint(a, bb, c, F, g, xmax)],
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
