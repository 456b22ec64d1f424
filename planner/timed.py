"""Timed trajectories: the user's poses at the user's times, interpolated C², checked, never
rescaled.

A timed trajectory is ``times`` [t0 = 0, t1, …, t_{K−1}] [s] and ``poses`` (K tool poses in
the work frame, :mod:`planner.frames`). The planner passes through every pose exactly at
its time and ends at rest; every control-period sample is checked against every limit and
a broken limit is a :class:`LimitViolationError` naming the limit and the time. The
timing is the user's: nothing is slowed down.

**The time grid.** The commands stream one sample per control period ``dt``, so every
given time must lie on that grid: t_k = m_k · dt within ``GRID_TOLERANCE`` (1e-9 s), else
``invalid_request`` naming the time. The times are then taken as exactly m_k · dt, the
samples are t = j · dt for j = 0 … m_{K−1}, the duration equals the last time and the
sample at each given time is the given pose, so the commanded sliders there are the
inverse kinematics of the given pose (to rounding, ~1e-15 m). The alternative, evaluating
off-grid times, would need a last period shorter than ``dt`` (the duration cannot equal an
off-grid last time otherwise) and would not put a commanded sample at the given times;
rounding the times to the grid would change the user's timing.

**The interpolant.** Coordinates x = [p; φ] of the tool frame in base coordinates, p the
tool origin and φ the rotation vector of R(t) R0ᵀ about the start orientation R0
(R(t) = exp(φ(t)) R0, as in :mod:`planner.ptp`); a straight line or a geodesic in the work
frame is one in base coordinates, and the map from work to base coordinates is affine in
x, so interpolating in either gives the same motion. Through the K knots runs the
interpolating quintic B-spline (scipy's ``make_interp_spline``, k = 5, C⁴ inside) with
clamped first and second derivatives at both ends: at t0 the start's velocity and
acceleration (φ̇(0) = ω0, φ̈(0) = ω̇0, exact since J_l(0) = I and J̇_l(0)φ̇ = 0), at the
end zero, so the motion joins the commanded state before it with continuous acceleration
and ends at rest. A clamped cubic spline (scipy's ``CubicSpline``) fixes only the end
velocities: its acceleration jumps from the start's to its own at t0 and to zero at the
end, an unbounded jerk the 1 ms samples would not even show; a natural cubic does not end
at rest. The price of the quintic is more overshoot between sparse, uneven knots; dense
or smooth input (the usual case for a user's own trajectory) interpolates closely.

The rotational rates follow from the SO(3) left Jacobian (Barfoot (2017), eq. 7.77a):
ω = J_l(φ) φ̇, ω̇ = J_l(φ) φ̈ + J̇_l φ̇, and ω̈ by a central difference of the exact ω̇ at
t ± 1e-4 s (error O(h²) ≈ 1e-9 of the angular jerk scale). Samples then go to the platform
(:func:`planner.frames.platform_motion`), through the inverse kinematics, the feedforward
and every limit (:func:`planner.trajectory.build_trajectory`). The first pose must be the
commanded pose at the start within 1e-6 m / 1e-6 rad; the start pose itself is used at t0
so that the commands stay continuous.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import BSpline, make_interp_spline

from control.errors import (
    InvalidRequestError,
    LimitViolationError,
    SingularError,
    UnreachableError,
)
from control.kinematics import inverse_kinematics
from control.pose import Pose, matrix_from_rpy
from control.robot import Robot
from control.screws import exp_so3, log_so3, so3_left_jacobian, so3_left_jacobian_dot
from planner.frames import (
    Frames,
    platform_motion,
    platforms_from_tools_in_base,
    tool_state,
    tools_from_platforms,
    tools_in_base,
)
from planner.limits import TOLERANCE
from planner.request import MAX_DURATION, MAX_POSES
from planner.trajectory import (
    PlatformState,
    Trajectory,
    build_trajectory,
    require_in_workspace,
)

Array = NDArray[np.float64]

#: A given time counts as on the control grid within this [s].
GRID_TOLERANCE = 1e-9
#: The first pose counts as the start pose within this distance [m] and angle [rad].
SAME_POSE = (1e-6, 1e-6)
#: Rotation-vector chart about the start orientation: its angle must stay below this [rad].
MAX_TURN = 0.75 * np.pi
#: Half-step [s] of the central difference that gives ω̈.
_H = 1e-4


def _as_poses(poses: Sequence[Pose] | ArrayLike) -> Array:
    """Poses as a (K, 6) array [x, y, z, roll, pitch, yaw]."""
    if isinstance(poses, Sequence) and len(poses) > 0 and isinstance(poses[0], Pose):
        rows = [p.as_array() if isinstance(p, Pose) else np.full(6, np.nan) for p in poses]
        return np.stack(rows).astype(np.float64)
    try:
        x = np.asarray(poses, dtype=float)
    except (TypeError, ValueError):
        raise InvalidRequestError(
            "poses: expected (K, 6) numbers or K poses", field="poses"
        ) from None
    if x.ndim != 2 or x.shape[1] != 6:
        raise InvalidRequestError(f"poses: expected shape (K, 6), got {x.shape}", field="poses")
    return x


def grid_indices(times: ArrayLike, dt: float, n_poses: int) -> Array:
    """Validated sample indices m_k of the given times, t_k = m_k · dt (as floats).

    Raises :class:`InvalidRequestError` (``field`` "times" or "poses" for the whole list,
    "times[i]" with ``index`` i when one entry is at fault) unless: 2 ≤ K ≤ ``MAX_POSES``
    times, as many as poses, finite, t0 = 0, each on the ``dt`` grid within
    ``GRID_TOLERANCE``, strictly increasing, the last at most ``MAX_DURATION``.
    """
    if not (np.isfinite(dt) and dt > 0):
        raise InvalidRequestError(f"dt: expected a positive period, got {dt!r}", field="dt")
    try:
        t = np.asarray(times, dtype=float)
    except (TypeError, ValueError):
        raise InvalidRequestError("times: expected a list of numbers", field="times") from None
    if t.ndim != 1 or not 2 <= len(t) <= MAX_POSES:
        raise InvalidRequestError(
            f"times: expected a list of 2 to {MAX_POSES} times, got shape {t.shape}",
            field="times",
        )
    if len(t) != n_poses:
        raise InvalidRequestError(
            f"poses: {n_poses} poses for {len(t)} times; expected one pose per time",
            field="poses",
        )
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        i = int(bad[0])
        raise InvalidRequestError(f"times[{i}]: not finite", field=f"times[{i}]", index=i)
    if abs(t[0]) > GRID_TOLERANCE:
        raise InvalidRequestError(f"times[0]: expected 0, got {t[0]!r}", field="times[0]", index=0)
    m = np.round(t / dt)
    off = np.flatnonzero(np.abs(t - m * dt) > GRID_TOLERANCE)
    if off.size:
        i = int(off[0])
        raise InvalidRequestError(
            f"times[{i}]: {t[i]!r} s is not on the {dt:g} s control grid (each time must be a "
            f"multiple of {dt:g} s within {GRID_TOLERANCE:g} s)",
            field=f"times[{i}]",
            index=i,
        )
    back = np.flatnonzero(np.diff(m) <= 0)
    if back.size:
        i = int(back[0]) + 1
        raise InvalidRequestError(
            f"times[{i}]: {t[i]!r} s does not come after times[{i - 1}] = {t[i - 1]!r} s; "
            "times must strictly increase",
            field=f"times[{i}]",
            index=i,
        )
    if m[-1] * dt > MAX_DURATION + GRID_TOLERANCE:
        raise InvalidRequestError(
            f"times: lasts {t[-1]:g} s, over the limit of {MAX_DURATION:g} s",
            field=f"times[{len(t) - 1}]",
            index=len(t) - 1,
        )
    return m


def interpolate(s: Array, x: Array, xd0: Array, xdd0: Array, dt: float) -> BSpline:
    """The quintic interpolating B-spline through x (K, 6) at sample indices s (K,), with
    dx/dt = ``xd0`` and d²x/dt² = ``xdd0`` at the start and both zero at the end.

    Its variable is the sample index s = t / dt, so that it is evaluated exactly at the
    knots' abscissae; derivatives in time are d^n x/ds^n / dt^n.
    """
    zero = np.zeros(x.shape[1])
    bc = ([(1, xd0 * dt), (2, xdd0 * dt**2)], [(1, zero), (2, zero)])
    return make_interp_spline(s, x, k=5, bc_type=bc)


def _omega_dot(phi: Array, phid: Array, phidd: Array) -> Array:
    """ω̇ = J_l(φ) φ̈ + J̇_l(φ, φ̇) φ̇ (N, 3)."""
    Jl, Jld = so3_left_jacobian(phi), so3_left_jacobian_dot(phi, phid)
    out: Array = np.einsum("nij,nj->ni", Jl, phidd) + np.einsum("nij,nj->ni", Jld, phid)
    return out


def tool_motion(
    spline: BSpline, s: Array, dt: float, R0: Array
) -> tuple[Array, Array, Array, Array, Array]:
    """Position (N, 3), rotation (N, 3, 3), twist, acceleration and jerk (N, 6) of the tool
    frame in base coordinates at sample indices ``s`` of the [p; φ] spline (module
    docstring: ω = J_l φ̇, ω̇ = J_l φ̈ + J̇_l φ̇, ω̈ by central difference of ω̇)."""
    x = spline(s)
    xd, xdd, xddd = (spline(s, nu) / dt**nu for nu in (1, 2, 3))
    phi, phid, phidd = x[:, 3:], xd[:, 3:], xdd[:, 3:]
    R = exp_so3(phi) @ R0
    w = np.einsum("nij,nj->ni", so3_left_jacobian(phi), phid)
    wd = _omega_dot(phi, phid, phidd)
    eta = _H / dt
    ahead = [spline(s + eta, nu)[:, 3:] / dt**nu for nu in (0, 1, 2)]
    back = [spline(s - eta, nu)[:, 3:] / dt**nu for nu in (0, 1, 2)]
    wdd = (_omega_dot(*ahead) - _omega_dot(*back)) / (2 * _H)
    return (
        x[:, :3],
        R,
        np.concatenate([xd[:, :3], w], axis=1),
        np.concatenate([xdd[:, :3], wd], axis=1),
        np.concatenate([xddd[:, :3], wdd], axis=1),
    )


def limit_series(robot: Robot, traj: Trajectory) -> dict[str, tuple[Array, float]]:
    """Per sample, the value (N,) of each limit and its bound, as
    :func:`planner.limits.evaluate_limits` measures them (largest |slider value|, norms of
    the platform's translational and rotational parts)."""
    sl, pl = robot.limits.slider, robot.limits.platform

    def norm(a: Array) -> Array:
        out: Array = np.linalg.norm(a, axis=1)
        return out

    return {
        "slider_velocity": (np.abs(traj.qd).max(axis=1), sl.velocity),
        "slider_acceleration": (np.abs(traj.qdd).max(axis=1), sl.acceleration),
        "slider_jerk": (np.abs(traj.qddd).max(axis=1), sl.jerk),
        "slider_force": (np.abs(traj.tau_ff).max(axis=1), sl.force),
        "platform_velocity": (norm(traj.twist[:, :3]), pl.velocity),
        "platform_angular_velocity": (norm(traj.twist[:, 3:]), pl.angular_velocity),
        "platform_acceleration": (norm(traj.accel[:, :3]), pl.acceleration),
        "platform_angular_acceleration": (norm(traj.accel[:, 3:]), pl.angular_acceleration),
        "platform_jerk": (norm(traj.jerk[:, :3]), pl.jerk),
        "platform_angular_jerk": (norm(traj.jerk[:, 3:]), pl.angular_jerk),
    }


def limit_violation(robot: Robot, traj: Trajectory) -> LimitViolationError | None:
    """The error for the limit broken first (earliest sample; at a tie the most broken),
    or None when every limit holds within ``TOLERANCE``.

    ``details``: ``limit``, ``time`` [s] and ``sample`` of its first break, ``value`` and
    ``bound`` there, the worst ``ratio`` and its ``worst_time``, and every broken limit in
    ``limits`` (name → worst ratio).
    """
    broken = traj.limits.violations()
    if not broken:
        return None
    series = limit_series(robot, traj)
    first: dict[str, int] = {}
    for name in broken:
        v, bound = series[name]
        first[name] = int(np.argmax(v > bound * (1.0 + TOLERANCE)))
    r = traj.limits.ratios
    name = min(broken, key=lambda n: (first[n], -r[n]))
    k = first[name]
    v, bound = series[name]
    worst = traj.limits.worst_sample[name]
    t = traj.t
    return LimitViolationError(
        f"the timed trajectory breaks {name} at t = {t[k]:.3f} s: {v[k]:.6g} over the bound "
        f"{bound:g} (worst {r[name]:.3g}× at t = {t[worst]:.3f} s); it is not rescaled",
        limit=name,
        time=float(t[k]),
        sample=k,
        value=float(v[k]),
        bound=float(bound),
        ratio=float(r[name]),
        worst_time=float(t[worst]),
        limits={n: round(r[n], 6) for n in broken},
    )


def plan_timed(
    robot: Robot,
    start_state: PlatformState,
    times: ArrayLike,
    poses: Sequence[Pose] | ArrayLike,
    frames: Frames | None = None,
    *,
    dt: float = 1e-3,
    model: str = "complete",
) -> Trajectory:
    """The trajectory through ``poses`` (tool in the work frame, K poses or (K, 6)) at
    ``times`` (K,) [s] from the platform's commanded ``start_state``, ending at rest.

    Samples at t = j·dt up to the last time (the duration); at each given time the sample
    is the given pose (the first: the start pose, within ``SAME_POSE`` of it). See the
    module docstring for the interpolant and the grid.

    Raises
    ------
    InvalidRequestError
        Bad times or poses (:func:`grid_indices`; ``field`` "times", "poses" or
        "times[i]", "poses[i]" with ``index`` i), or a first pose away from the start
        (``field`` "poses[0]", with the ``distance`` [m] and ``angle`` [rad]).
    UnreachableError, SingularError
        A pose (``field`` "poses[i]", ``index``, ``time``) or a sample between them (``time``,
        ``sample``) the robot cannot take.
    LimitViolationError
        A limit broken on a sample: :func:`limit_violation` (``limit``, ``time``, …).
    """
    frames = frames or Frames()
    x6 = _as_poses(poses)
    m = grid_indices(times, dt, len(x6))
    if not np.all(np.isfinite(x6)):
        i = int(np.flatnonzero(~np.all(np.isfinite(x6), axis=1))[0])
        raise InvalidRequestError(f"poses[{i}]: not finite", field=f"poses[{i}]", index=i)
    p_wt, R_wt = x6[:, :3], matrix_from_rpy(x6[:, 3:])

    # The first pose is the commanded pose at the start (in the user's frames).
    p_now, R_now = tools_from_platforms(frames, start_state.position, start_state.rotation)
    dist = float(np.linalg.norm(p_wt[0] - p_now[0]))
    ang = float(np.linalg.norm(log_so3(R_now[0].T @ R_wt[0])))
    if dist > SAME_POSE[0] or ang > SAME_POSE[1]:
        raise InvalidRequestError(
            f"poses[0]: {dist:.3g} m and {ang:.3g} rad from the commanded pose at the start; "
            f"the first pose must be it within {SAME_POSE[0]:g} m and {SAME_POSE[1]:g} rad",
            field="poses[0]",
            index=0,
            distance=dist,
            angle=ang,
        )

    t_knots = m * dt
    p_bt, R_bt = tools_in_base(frames, p_wt, R_wt)
    _require_reachable_knots(robot, frames, p_bt, R_bt, t_knots)

    ts = tool_state(frames, start_state)
    p_bt[0], R_bt[0] = ts.position, ts.rotation  # exactly the start: continuous commands
    phi = log_so3(R_bt @ ts.rotation.T)
    turn = np.linalg.norm(phi, axis=1)
    if turn.max() > MAX_TURN:
        i = int(np.argmax(turn > MAX_TURN))
        raise InvalidRequestError(
            f"poses[{i}]: turns {turn[i]:.3f} rad from the start orientation, over the "
            f"{MAX_TURN:.3f} rad a timed trajectory can interpolate",
            field=f"poses[{i}]",
            index=i,
        )
    spline = interpolate(m, np.concatenate([p_bt, phi], axis=1), ts.twist, ts.accel, dt)
    n = int(m[-1])
    s = np.arange(n + 1, dtype=float)
    t = np.round(s * dt, 12)
    traj = build_trajectory(
        robot, "trajectory", t, *platform_motion(frames, *tool_motion(spline, s, dt, ts.rotation)),
        model=model, info={"poses": len(m)},
    )  # fmt: skip
    require_in_workspace(traj, "timed trajectory")
    violation = limit_violation(robot, traj)
    if violation is not None:
        raise violation
    return traj


def _require_reachable_knots(
    robot: Robot, frames: Frames, p_bt: Array, R_bt: Array, t_knots: Array
) -> None:
    """Every given pose inside the workspace, or the error naming the first that is not."""
    ik = inverse_kinematics(robot, *platforms_from_tools_in_base(frames, p_bt, R_bt))
    bad = np.flatnonzero(~ik.reachable)
    if bad.size == 0:
        return
    i = int(bad[0])
    reasons = ik.why(i)
    err = SingularError if not ik.status[i].any() else UnreachableError
    raise err(
        f"poses[{i}] (t = {t_knots[i]:g} s) is not reachable: " + "; ".join(reasons),
        field=f"poses[{i}]",
        index=i,
        time=float(t_knots[i]),
        reasons=reasons,
    )


__all__ = [
    "GRID_TOLERANCE",
    "MAX_DURATION",
    "MAX_POSES",
    "MAX_TURN",
    "SAME_POSE",
    "grid_indices",
    "interpolate",
    "limit_series",
    "limit_violation",
    "plan_timed",
    "tool_motion",
]
