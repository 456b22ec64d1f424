"""Time-optimal, jerk-limited motion along a C²-smooth path through platform waypoints.

Geometry. Coordinates x = [p; φ]: the platform position and the rotation vector of the
orientation relative to the first waypoint's, R = exp(φ)·R_0, so a waypoint's φ_k =
log(R_k R_0ᵀ). Through the waypoints runs a natural cubic spline x(s) (de Boor, *A
Practical Guide to Splines*, ch. IV: C², minimal ∫|x''|² among the interpolants, x'' = 0
at both ends), parametrized by cumulative chord length with rotations scaled by the
robot's characteristic length L: Δs_k = sqrt(|Δp_k|² + L²|Δφ_k|²) [m]. Chord length keeps
|x'(s)| ≈ 1 on every segment however unevenly the waypoints are spaced (uniform knots
make loops and overshoot on uneven spacing, Lee 1989). Between two waypoints the spline
is one cubic; two waypoints give the straight line and the geodesic rotation. The chart
φ ↦ exp(φ)R_0 is smooth and one-to-one for |φ| < π, so a waypoint at or beyond ~170° from
the first (or from its predecessor) is refused rather than sent round an ambiguous logarithm.
The waypoints' reachability is checked first, then the path's on ≥ 20 poses per segment at
most 1 mm and 0.1° apart (:func:`dense_positions`); a failure names where.

Along the path the platform twist is T(s) ṡ with T = [p'; ω'], ω' = J_l(φ) φ' (the SO(3)
left Jacobian, as in :mod:`planner.ptp`); every limited quantity y (a slider position, the
platform's position or orientation) then obeys, by the chain rule (Faà di Bruno),

    ẏ = y' ṡ,   ÿ = y' s̈ + y'' ṡ²,   y⃛ = y' s⃛ + 3 y'' ṡ s̈ + y''' ṡ³,

and the slider forces, the inverse dynamics being M ẍ + (terms quadratic in ẋ) + gravity,
are exactly τ = a_τ(s) s̈ + b_τ(s) ṡ² + c_τ(s). :mod:`planner.retime` turns these into the
time-optimal jerk-limited s(t); :func:`plan_path` samples it and checks every sample.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline

from control.dynamics import MODELS, model_named
from control.errors import (
    InvalidRequestError,
    LimitViolationError,
    PlanningFailedError,
    SingularError,
    UnreachableError,
)
from control.kinematics import ChainStatus, IKResult, explain, inverse_kinematics, require_reachable
from control.pose import Pose
from control.rates import chain_rates
from control.robot import Robot
from control.screws import log_so3, so3_left_jacobian, so3_left_jacobian_dot
from planner import fused
from planner.limits import slider_jerk
from planner.retime import (
    QPStats,
    SpeedProfile,
    jerk_limited,
    planning_factors,
    slowing,
    tighten,
)
from planner.toppra_profile import PathDerivatives, ToppraProfile, limit_bounds, toppra_profile
from planner.trajectory import Trajectory, build_trajectory

Array = NDArray[np.float64]

#: Largest rotation from the first waypoint, or between neighbours, that the chart takes.
MAX_ROTATION = np.deg2rad(170.0)
#: Densest spacing of the reachability check, and fewest samples per segment.
CHECK_STEP = 1e-3  # [m]
CHECK_ANGLE = np.deg2rad(0.1)  # [rad]
CHECK_PER_SEGMENT = 20
#: Two consecutive waypoints closer than this (scaled chord) are the same waypoint.
_DUPLICATE = 1e-9  # [m]
#: Step of the central difference that gives ω''' (error O(ε²), rounding O(1e-16/ε)).
_EPS = 1e-4  # [m of path]


@dataclass(frozen=True, eq=False)
class PlatformTerms:
    """The platform along the path at M path positions s (base frame, SI, per metre of s).

    position (M, 3), rotation (M, 3, 3); d1 = [p'; ω'], d2 = [p''; ω''], d3 = [p'''; ω''']
    (M, 6): the twist, acceleration and jerk the platform has when ṡ = 1, s̈ = s⃛ = 0.
    """

    s: Array
    position: Array
    rotation: Array
    d1: Array
    d2: Array
    d3: Array

    def motion(self, sd: Array, sdd: Array, sddd: Array) -> tuple[Array, Array, Array]:
        """Twist, acceleration and jerk (M, 6) for path rates ṡ, s̈, s⃛ (M,), by Faà di Bruno."""
        v, a, j = sd[:, None], sdd[:, None], sddd[:, None]
        twist = self.d1 * v
        accel = self.d1 * a + self.d2 * v**2
        jerk = self.d1 * j + 3.0 * self.d2 * v * a + self.d3 * v**3
        return twist, accel, jerk


@dataclass(frozen=True, eq=False)
class SliderTerms:
    """Slider path derivatives q', q'', q''' and force coefficients (M, 6) at M positions:
    q̈ = q' s̈ + q'' ṡ², τ = force_u s̈ + force_x ṡ² + force_0 (see the module docstring)."""

    q1: Array
    q2: Array
    q3: Array
    force_u: Array
    force_x: Array
    force_0: Array


@dataclass(frozen=True, eq=False)
class GeometricPath:
    """The C² spline x(s) = [p; φ](s) through the waypoints (see the module docstring).

    knots: (W,) path positions s_k of the waypoints [m], knots[0] = 0, knots[-1] = length.
    """

    waypoints: tuple[Pose, ...]
    knots: Array
    spline: CubicSpline
    R0: Array
    scale: float

    @property
    def length(self) -> float:
        return float(self.knots[-1])

    def segment_at(self, s: Array) -> tuple[NDArray[np.intp], Array]:
        """Segment index (between waypoints i and i+1) and the fraction along it."""
        i = np.clip(np.searchsorted(self.knots, s, side="right") - 1, 0, len(self.knots) - 2)
        frac = (s - self.knots[i]) / (self.knots[i + 1] - self.knots[i])
        return i, frac

    def platform(self, s: Array) -> PlatformTerms:
        """Pose and path derivatives of the platform at path positions ``s`` (M,)."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        x0, x1, x2, x3 = (self.spline(s, nu) for nu in range(4))
        phi, f1, f2, f3 = x0[:, 3:], x1[:, 3:], x2[:, 3:], x3[:, 3:]
        if fused.available():  # the same equations, compiled
            w1, w2, w3 = fused.omega_terms(phi, f1, f2, f3, _EPS)
        else:
            w1 = np.einsum("nij,nj->ni", so3_left_jacobian(phi), f1)
            w2 = _omega_rate(phi, f1, f2)
            # ω''' = d/ds ω'': the exact cubic of φ is followed ±ε along s.
            w3 = (
                _omega_rate(phi + _EPS * f1, f1 + _EPS * f2, f2 + _EPS * f3)
                - _omega_rate(phi - _EPS * f1, f1 - _EPS * f2, f2 - _EPS * f3)
            ) / (2 * _EPS)
        return PlatformTerms(
            s=s,
            position=x0[:, :3],
            rotation=fused.rotations(phi, self.R0),
            d1=np.concatenate([x1[:, :3], w1], axis=1),
            d2=np.concatenate([x2[:, :3], w2], axis=1),
            d3=np.concatenate([x3[:, :3], w3], axis=1),
        )


def _omega_rate(phi: Array, f1: Array, f2: Array) -> Array:
    """ω'' = J_l(φ) φ'' + J̇_l(φ, φ') φ' (the angular acceleration when ṡ = 1, s̈ = 0)."""
    Jl, Jld = so3_left_jacobian(phi), so3_left_jacobian_dot(phi, f1)
    out: Array = np.einsum("nij,nj->ni", Jl, f2) + np.einsum("nij,nj->ni", Jld, f1)
    return out


def slider_terms(
    robot: Robot, plat: PlatformTerms, model: str, ik: IKResult | None = None
) -> SliderTerms:
    """Slider path derivatives and the affine force model at the positions of ``plat``.

    q' = J T and q'' = J A + J̇ T come exactly from :func:`control.rates.chain_rates` fed the
    path derivatives T = d1, A = d2 as twist and acceleration; q''' from
    :func:`planner.limits.slider_jerk` with d3 as the jerk. The dynamics being affine in ẍ
    and quadratic in ẋ, τ(ẋ = T ṡ, ẍ = T s̈ + A ṡ²) = τ₀(0, T) s̈ + τ₀(T, A) ṡ² + τ(0, 0),
    τ₀ without gravity.
    """
    if model == "complete" and fused.available():  # the same, compiled: three passes
        zero = np.zeros_like(plat.d1)
        m = fused.map_samples(robot, plat.position, plat.rotation, plat.d1, plat.d2, plat.d3,
                              gravity=False)  # fmt: skip
        u = fused.map_samples(robot, plat.position, plat.rotation, zero, plat.d1, zero,
                              gravity=False)  # fmt: skip
        g = fused.map_samples(robot, plat.position, plat.rotation, zero, zero, zero)
        return SliderTerms(m.qd, m.qdd, m.qddd, u.tau, m.tau, g.tau)
    ik = inverse_kinematics(robot, plat.position, plat.rotation) if ik is None else ik
    fn = MODELS[model]
    zero = np.zeros_like(plat.d1)
    rates = chain_rates(robot, ik, plat.d1, plat.d2)
    return SliderTerms(
        q1=rates.qd,
        q2=rates.qdd,
        q3=slider_jerk(ik, rates, plat.d1, plat.d2, plat.d3),
        force_u=fn(robot, ik, zero, plat.d1, gravity=False),
        force_x=fn(robot, ik, plat.d1, plat.d2, gravity=False, rates=rates),
        force_0=fn(robot, ik, zero, zero, gravity=True),
    )


def build_path(robot: Robot, waypoints: Sequence[Pose]) -> GeometricPath:
    """The spline through ``waypoints``, validated and checked densely for reachability.

    Raises :class:`InvalidRequestError` (fewer than two waypoints, a repeated waypoint, a
    rotation the chart cannot take), :class:`UnreachableError` naming the waypoint or the
    place along the path (segment, fraction, chain, reason), :class:`SingularError` where
    only the Jacobian's conditioning fails.
    """
    wps = tuple(waypoints)
    if len(wps) < 2:
        raise InvalidRequestError(f"path: expected at least 2 waypoints, got {len(wps)}")
    if not all(isinstance(w, Pose) for w in wps):
        raise InvalidRequestError("path: every waypoint must be a Pose")
    P = np.array([w.position for w in wps], dtype=float)
    R = np.stack([w.rotation for w in wps])
    if not (np.isfinite(P).all() and np.isfinite(R).all()):
        raise InvalidRequestError("path: waypoints must be finite numbers")

    phi = log_so3(R @ R[0].T)
    far = np.flatnonzero(np.linalg.norm(phi, axis=1) >= MAX_ROTATION)
    step = np.linalg.norm(log_so3(R[1:] @ np.swapaxes(R[:-1], 1, 2)), axis=1)
    jump = np.flatnonzero(step >= MAX_ROTATION)
    limit = f"{np.rad2deg(MAX_ROTATION):.0f}°"
    if far.size:
        k = int(far[0])
        raise InvalidRequestError(
            f"waypoint {k} is turned {np.rad2deg(np.linalg.norm(phi[k])):.1f}° from waypoint 0; "
            f"the path's orientations are rotation vectors about waypoint 0's, which must stay "
            f"under {limit}: split the path there",
            waypoint=k, angle=float(np.linalg.norm(phi[k])),
        )  # fmt: skip
    if jump.size:
        k = int(jump[0]) + 1
        raise InvalidRequestError(
            f"waypoint {k} turns {np.rad2deg(step[k - 1]):.1f}° from waypoint {k - 1}, at least "
            f"{limit} (the rotation between them is ambiguous): add a waypoint between them",
            waypoint=k, angle=float(step[k - 1]),
        )  # fmt: skip
    L = robot.characteristic_length
    x = np.concatenate([P, phi], axis=1)
    chord = np.sqrt(
        np.sum(np.diff(P, axis=0) ** 2, axis=1) + L**2 * np.sum(np.diff(phi, axis=0) ** 2, axis=1)
    )
    dup = np.flatnonzero(chord < _DUPLICATE)
    if dup.size:
        k = int(dup[0])
        raise InvalidRequestError(
            f"waypoints {k} and {k + 1} are the same pose; remove the duplicate", waypoint=k + 1
        )
    # The request is well formed; now the robot: the waypoints, then the path between.
    require_reachable(fused.reach(robot, P, R), what="waypoint")
    knots = np.concatenate([[0.0], np.cumsum(chord)])
    path = GeometricPath(wps, knots, CubicSpline(knots, x, bc_type="natural"), R[0].copy(), L)
    _check_along(robot, path)
    return path


def dense_positions(path: GeometricPath) -> Array:
    """Path positions of the reachability check: ≥ CHECK_PER_SEGMENT per segment and no
    two neighbours farther apart than CHECK_STEP in translation or CHECK_ANGLE in rotation."""
    # Uniform steps on each segment, as many as its fastest translation |p'| and rotation
    # |ω'| = |J_l(φ) φ'| per metre of s need (measured on a trial grid, 10 % to spare:
    # they are smooth quadratics of s).
    trial = np.linspace(0.0, 1.0, 33)
    k0, k1 = path.knots[:-1, None], path.knots[1:, None]
    d1 = path.platform((k0 + (k1 - k0) * trial).ravel()).d1.reshape(len(k0), len(trial), 6)
    length = np.diff(path.knots)
    fast_p = np.linalg.norm(d1[..., :3], axis=2).max(axis=1) * length
    fast_w = np.linalg.norm(d1[..., 3:], axis=2).max(axis=1) * length
    n = np.maximum.reduce([
        np.full(len(length), CHECK_PER_SEGMENT),
        np.ceil(1.1 * fast_p / CHECK_STEP).astype(int),
        np.ceil(1.1 * fast_w / CHECK_ANGLE).astype(int),
    ])  # fmt: skip
    parts = [
        np.linspace(a, b, m, endpoint=False)
        for a, b, m in zip(path.knots[:-1], path.knots[1:], n, strict=True)
    ]
    return np.concatenate([*parts, path.knots[-1:]])


def _check_along(robot: Robot, path: GeometricPath) -> None:
    """Reachability and conditioning of every pose on the dense grid; the first failure is
    reported with its segment, fraction, chains and reasons."""
    s = dense_positions(path)
    plat = path.platform(s)
    ik = fused.reach(robot, plat.position, plat.rotation)
    bad = np.flatnonzero(~ik.reachable)
    if bad.size == 0:
        return
    n = int(bad[0])
    i, frac = path.segment_at(s[n : n + 1])
    seg, f = int(i[0]), float(frac[0])
    flags = ik.full_status[n]
    where = (
        f"the path between waypoints {seg} and {seg + 1} at {100 * f:.1f}% "
        f"(s = {s[n]:.4f} m of {path.length:.4f} m, "
        f"position {np.round(plat.position[n], 4).tolist()} m)"
    )
    details = {
        "segment": [seg, seg + 1],
        "fraction": f,
        "s": float(s[n]),
        "position": plat.position[n].tolist(),
        "chains": {str(c): explain(int(v)) for c, v in enumerate(flags) if v},
    }
    if np.all(flags == int(ChainStatus.SINGULAR)):
        raise SingularError(
            f"{where} is singular: Jacobian condition number {ik.condition[n]:.3g} exceeds "
            f"{ik.max_condition:g}",
            condition=float(ik.condition[n]),
            **details,
        )
    raise UnreachableError(f"{where} leaves the workspace: " + "; ".join(ik.why(n)), **details)


#: Columns of TermTable's packed table: the Hermite-interpolated ones (q', q'', ω', ω''),
#: their derivative columns, and the linearly interpolated ones (q''', forces, ω''').
_PACKING = (np.r_[0:12, 36:42], np.r_[6:18, 39:45], np.r_[12:36, 42:45])


class TermTable:
    """Slider and angular path derivatives and force coefficients on a grid along the path,
    interpolated in between (the translational ones come exactly from the spline at any s),
    with the slopes of the linearly interpolated ones (``q4``, ``dfu``, ``dfx``, ``df0``,
    ``w4`` of :class:`PathDerivatives`).

    The grid is uniform on each segment (~``points`` in all, at least 6 per segment, both
    ends, the right end taken just inside so that q''' keeps its one-sided value where the
    spline's third derivative jumps). q' and q'' are interpolated by cubic Hermite
    polynomials with their exact derivatives q'', q''' (error O(Δs⁴)), q''' and the force
    coefficients linearly; ω', ω'', ω''' likewise. The final samples are checked
    exactly, whatever this costs.
    """

    def __init__(self, robot: Robot, path: GeometricPath, model: str, points: int = 150) -> None:
        self.path = path
        seg = np.diff(path.knots)
        self.n = np.maximum(6, np.ceil(points * seg / path.length).astype(int))
        self.offset = np.concatenate([[0], np.cumsum(self.n + 1)[:-1]])
        u = [np.linspace(0.0, 1.0, m + 1) for m in self.n]
        s = np.concatenate([k + L * x for k, L, x in zip(path.knots[:-1], seg, u, strict=True)])
        right = np.concatenate([np.arange(len(x)) == len(x) - 1 for x in u])
        s_eval = np.where(right, s - 1e-9 * path.length, s)
        self.s = s
        plat = path.platform(s_eval)
        self.terms = slider_terms(robot, plat, model)
        self.omega = (plat.d1[:, 3:], plat.d2[:, 3:], plat.d3[:, 3:])
        # toppra's grid: every grid position once (a knot ends one segment, starts the next).
        self.grid = np.concatenate([s[~right], path.knots[-1:]])
        # The same table packed for the compiled interpolation: columns q', q'', q''' (18),
        # the force coefficients (18), ω', ω'', ω''' (9).
        T = self.terms
        self._packed = np.ascontiguousarray(
            np.concatenate([T.q1, T.q2, T.q3, T.force_u, T.force_x, T.force_0, *self.omega], 1)
        )

    def at(self, s: Array) -> PathDerivatives:
        """Every path derivative at positions ``s`` (M,)."""
        path = self.path
        s = np.clip(np.asarray(s, dtype=float), 0.0, path.length)
        p1, p2, p3 = (path.spline(s, nu)[:, :3] for nu in (1, 2, 3))
        if fused.available():
            y, g = fused.table_at(s, path.knots, self.n, self.offset, self._packed, *_PACKING)
            return PathDerivatives(
                y[:, 0:6], y[:, 6:12], y[:, 12:18], y[:, 18:24], y[:, 24:30], y[:, 30:36],
                p1, p2, p3, y[:, 36:39], y[:, 39:42], y[:, 42:45],
                g[:, 0:6], g[:, 6:12], g[:, 12:18], g[:, 18:24], g[:, 24:27],
            )  # fmt: skip
        seg, frac = path.segment_at(s)
        pos = frac * self.n[seg]
        j = np.clip(np.floor(pos).astype(int), 0, self.n[seg] - 1)
        t = (pos - j)[:, None]
        i0 = self.offset[seg] + j
        i1 = i0 + 1
        step = (np.diff(path.knots)[seg] / self.n[seg])[:, None]
        T = self.terms
        w1, w2, w3 = self.omega

        def lerp(y: Array) -> Array:
            out: Array = y[i0] + t * (y[i1] - y[i0])
            return out

        def slope(y: Array) -> Array:
            out: Array = (y[i1] - y[i0]) / step
            return out

        def hermite(y: Array, dy: Array) -> Array:
            t2, t3 = t * t, t * t * t
            out: Array = (
                (2 * t3 - 3 * t2 + 1) * y[i0]
                + (t3 - 2 * t2 + t) * step * dy[i0]
                + (-2 * t3 + 3 * t2) * y[i1]
                + (t3 - t2) * step * dy[i1]
            )
            return out

        return PathDerivatives(
            q1=hermite(T.q1, T.q2),
            q2=hermite(T.q2, T.q3),
            q3=lerp(T.q3),
            fu=lerp(T.force_u),
            fx=lerp(T.force_x),
            f0=lerp(T.force_0),
            p1=p1,
            p2=p2,
            p3=p3,
            w1=hermite(w1, w2),
            w2=hermite(w2, w3),
            w3=lerp(w3),
            q4=slope(T.q3),
            dfu=slope(T.force_u),
            dfx=slope(T.force_x),
            df0=slope(T.force_0),
            w4=slope(w3),
        )


@dataclass(frozen=True, eq=False)
class PathPlan:
    """A planned path: the sampled trajectory and what made it."""

    trajectory: Trajectory
    path: GeometricPath
    profile: SpeedProfile
    toppra: ToppraProfile

    def knot_times(self) -> Array:
        """Times (W,) at which the profile passes each waypoint (s(t) = s_k, exactly)."""
        return self.profile.times_at(self.path.knots)

    def platform_at(self, t: Array) -> tuple[PlatformTerms, tuple[Array, Array, Array]]:
        """Pose (in the returned terms) and twist, acceleration, jerk at any times t."""
        s, sd, sdd, sddd = self.profile.sample(np.asarray(t, dtype=float))
        plat = self.path.platform(s)
        return plat, plat.motion(sd, sdd, sddd)


_MAX_TIGHTEN = 4


def sample_trajectory(
    robot: Robot, path: GeometricPath, prof: SpeedProfile, dt: float, model: str,
    info: dict[str, object],
) -> Trajectory:  # fmt: skip
    """The profile sampled every ``dt`` (exactly: s(t) is piecewise cubic), mapped through
    the path to platform pose, twist, acceleration and jerk (Faà di Bruno, see
    :meth:`PlatformTerms.motion`), then to slider commands with every limit measured
    (:func:`planner.trajectory.build_trajectory`)."""
    n = round(prof.duration / dt)
    t = np.arange(n + 1, dtype=np.float64) * dt
    s, sd, sdd, sddd = prof.sample(t)
    if np.any(sd < -1e-12 * max(1.0, float(sd.max()))) or np.any(np.diff(s) < -1e-15):
        raise PlanningFailedError(
            "the speed profile runs backwards along the path", status="non-monotone"
        )
    plat = path.platform(s)
    tw, ac, jk = plat.motion(sd, sdd, sddd)
    return build_trajectory(
        robot, "path", t, plat.position, plat.rotation, tw, ac, jk, model=model, info=info
    )


def plan_path_detailed(
    robot: Robot,
    waypoints: Sequence[Pose],
    *,
    speed: float = 1.0,
    dt: float = 1e-3,
    model: str = "complete",
) -> PathPlan:
    """:func:`plan_path` with the geometric path, the speed profile and toppra's profile."""
    if isinstance(speed, bool) or not (isinstance(speed, int | float) and 0.0 < speed <= 1.0):
        raise InvalidRequestError(f"speed: expected a number in (0, 1], got {speed!r}")
    if isinstance(dt, bool) or not (isinstance(dt, int | float) and 0.0 < dt <= 0.1):
        raise InvalidRequestError(f"dt: expected a period in (0, 0.1] s, got {dt!r}")
    model_named(model)
    path = build_path(robot, waypoints)
    table = TermTable(robot, path, model)
    b = limit_bounds(robot, float(speed))
    _check_statics(robot, table)
    top = toppra_profile(table.grid, table.at(table.grid), b)

    pl = robot.limits.platform
    # The longest acceleration-to-jerk ratio: how long a jerk-limited ramp takes.
    ramp = max(pl.acceleration / pl.jerk, pl.angular_acceleration / pl.angular_jerk) / speed
    f = planning_factors(b)
    stats = QPStats()
    prof = jerk_limited(table.at, top, path.knots, b, f, ramp, dt, stats)
    for rounds in range(_MAX_TIGHTEN + 1):
        info: dict[str, object] = {
            "toppra_duration": top.duration,
            "toppra_gridpoints": len(table.grid),
            "qp_step": float(prof.h),
            "qp_iterations": stats.osqp_iterations,
            "qp_solves": stats.solves,
            "sqp_iterations": stats.sqp_iterations,
            "tighten_rounds": rounds,
            "knot_times": prof.times_at(path.knots).tolist(),
        }
        traj = sample_trajectory(robot, path, prof, dt, model, info)
        rep = traj.limits
        if rep.first_unreachable is not None:
            k = rep.first_unreachable
            raise UnreachableError(
                f"the path leaves the workspace at t = {traj.t[k]:.3f} s: "
                + "; ".join(rep.unreachable_reasons),
                sample=k, time=float(traj.t[k]), reasons=list(rep.unreachable_reasons),
            )  # fmt: skip
        bad = rep.violations()
        if not bad:
            return PathPlan(traj, path, prof, top)
        if rounds == _MAX_TIGHTEN:
            break
        over = {k: rep.ratios[k] for k in bad}
        lam = slowing(over)
        if lam is not None:  # an overshoot a time scaling mends: no QP for it
            prof = prof.slowed(lam, dt)
            continue
        tighten(f, over)
        prof = jerk_limited(table.at, top, path.knots, b, f, ramp, dt, stats, start=prof)
    raise LimitViolationError(
        f"could not keep the limits {bad} on every sample after {_MAX_TIGHTEN} tightening "
        f"rounds (ratios {[round(rep.ratios[k], 6) for k in bad]})",
        ratios=rep.ratios,
        violations=bad,
    )


def plan_path(
    robot: Robot,
    waypoints: Sequence[Pose],
    *,
    speed: float = 1.0,
    dt: float = 1e-3,
    model: str = "complete",
) -> Trajectory:
    """A time-optimal, jerk-limited motion from rest at the first waypoint through every
    waypoint to rest at the last (kind ``"path"``), sampled every ``dt``.

    The geometry is the chord-length C² spline of :func:`build_path`; toppra gives the
    time-optimal profile without jerk limits (``info["toppra_duration"]``), the SQP of
    :mod:`planner.retime` the jerk-limited one, and every sample of the result keeps every
    slider and platform limit (``traj.limits.ok``); where sampling between the QP's nodes
    shows an overshoot, the profile is slowed by the time scaling that mends it (speeds,
    accelerations and jerks scale as λ, λ², λ³), or, for a force, whose static part does
    not scale, the bound is tightened by it and the QP re-solved.

    Parameters
    ----------
    speed : (0, 1], scales the platform limits as a time scale (the sliders' stay).
    dt : sampling period [s]; model : dynamics model of the force limits.

    Raises
    ------
    InvalidRequestError, UnreachableError, SingularError : see :func:`build_path`.
    LimitViolationError : gravity alone needs more than a slider's force somewhere, or the
        limits could not be kept on every sample.
    PlanningFailedError : toppra or OSQP failed (with the solver status).
    """
    return plan_path_detailed(robot, waypoints, speed=speed, dt=dt, model=model).trajectory


def _check_statics(robot: Robot, table: TermTable) -> None:
    """The path is impossible at any speed where holding the platform still takes more than
    a slider's force."""
    room = robot.limits.slider.force - np.abs(table.terms.force_0)
    if np.all(room > 0):
        return
    k, i = np.unravel_index(int(np.argmin(room)), room.shape)
    seg, frac = table.path.segment_at(table.s[k : k + 1])
    raise LimitViolationError(
        f"slider {i} needs {abs(table.terms.force_0[k, i]):.1f} N just to hold the platform "
        f"between waypoints {int(seg[0])} and {int(seg[0]) + 1} at {100 * float(frac[0]):.1f}%, "
        f"over its force limit {robot.limits.slider.force:g} N",
        slider=int(i), segment=[int(seg[0]), int(seg[0]) + 1], fraction=float(frac[0]),
    )  # fmt: skip
