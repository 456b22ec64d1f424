"""Jerk-limited point-to-point moves, retargets and stops with ruckig, inside the robot's
real limits.

Coordinates: the platform position p (3) and the rotation vector φ (3) of the orientation
relative to the move's start orientation R0, R(t) = exp(φ(t))·R0. From rest, ruckig's
phase synchronization moves all six coordinates along one normalized profile, so p runs
on the straight line to the target and φ along one fixed axis: a geodesic rotation, with
ω = φ̇ exactly. In general ω = J_l(φ) φ̇ and ω̇ = J_l φ̈ + J̇_l φ̇ (the SO(3) left
Jacobian), which is what the samples use. At φ = 0 J_l = I and J̇_l φ̇ = 0, so a retarget
starts ruckig from the current state exactly: φ̇(0) = ω, φ̈(0) = ω̇.

The platform limits become per-coordinate ruckig limits in proportion to each
coordinate's share of the displacement, so the norms of the translational and
rotational speed, acceleration and jerk meet their limits. The robot's own limits (each
slider's stroke, speed, acceleration, jerk and force, the passive joints, conditioning)
are then measured on every sample; when one is broken the whole move is slowed by a
uniform time scaling λ (speed × λ, acceleration × λ², jerk × λ³), under which slider
speeds scale by λ, accelerations and dynamic forces by λ², jerks by λ³, and replanned.
ruckig's community build ignores position limits; the strokes are checked on the samples.

The coordinates need not be the platform's: :func:`plan_frame_move` plans the move of any
frame fixed in the platform (a tool frame, :mod:`planner.frames`) and maps each sample to
the platform before the check; :func:`plan_ptp` and :func:`plan_stop` are that for the
platform frame itself.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from ruckig import (
    ControlInterface,
    DurationDiscretization,
    InputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
)
from ruckig import Trajectory as RuckigTrajectory

from control.dynamics import MODELS
from control.errors import LimitViolationError, PlanningFailedError
from control.kinematics import require_reachable
from control.pose import Pose
from control.robot import Robot
from control.screws import log_so3, so3_left_jacobian, so3_left_jacobian_dot
from planner import fused
from planner.limits import TOLERANCE
from planner.trajectory import (
    PlatformState,
    Trajectory,
    build_trajectory,
    require_in_workspace,
)

Array = NDArray[np.float64]

#: Smallest share of a limit given to a coordinate (ruckig needs positive limits).
_FLOOR = 1e-3
#: ruckig's result codes (ruckig/result.hpp) that its Python binding has no member for:
#: ``calculate`` raises ``ValueError("-101 is not a valid Result.")`` on them.
_UNNAMED_RESULTS = {-101: "ErrorTrajectoryDuration", -104: "ErrorZeroLimits"}
_MAX_REPLANS = 8

#: Platform samples from the samples of the frame a move is planned for, all in base
#: coordinates: (position (N, 3) [m], rotation (N, 3, 3), twist [v; ω] (N, 6) [m/s, rad/s],
#: acceleration (N, 6) [m/s², rad/s²], jerk (N, 6) [m/s³, rad/s³]) → the same for the
#: platform, v the velocity of the frame's origin in and of the platform's origin out.
SampleMap = Callable[[Array, Array, Array, Array, Array], tuple[Array, Array, Array, Array, Array]]


@dataclass(frozen=True)
class MotionLimits:
    """Platform limits of one move [SI]; ``speed`` in (0, 1] scales them as a time scale."""

    velocity: float
    angular_velocity: float
    acceleration: float
    angular_acceleration: float
    jerk: float
    angular_jerk: float

    @classmethod
    def of(cls, robot: Robot, speed: float = 1.0) -> MotionLimits:
        p = robot.limits.platform
        return cls(p.velocity, p.angular_velocity, p.acceleration, p.angular_acceleration,
                   p.jerk, p.angular_jerk).scaled(speed)  # fmt: skip

    def scaled(self, lam: float) -> MotionLimits:
        """The limits of the same motion run λ times as fast."""
        return MotionLimits(
            self.velocity * lam,
            self.angular_velocity * lam,
            self.acceleration * lam**2,
            self.angular_acceleration * lam**2,
            self.jerk * lam**3,
            self.angular_jerk * lam**3,
        )


def _shares(*directions: Array) -> Array:
    """Per-coordinate shares (3,) of a norm limit, with unit 2-norm so that the norm of
    any motion within the per-coordinate limits stays within the norm limit.

    Each coordinate gets the largest share it needs for the displacement and for the
    current velocity and acceleration (a retarget must brake those), floored above 0.
    """
    c = np.full(3, _FLOOR)
    for d in directions:
        n = float(np.linalg.norm(d))
        if n > 0.0:
            c = np.maximum(c, np.abs(d) / n)
    out: Array = c / np.linalg.norm(c)
    return out


def _solve(
    x0: Array, v0: Array, a0: Array, target: Array, lim: MotionLimits, dt: float, stop: bool
) -> RuckigTrajectory:
    """One ruckig problem in the six coordinates [p; φ] (offline ``calculate``)."""
    inp = InputParameter(6)
    inp.current_position, inp.current_velocity, inp.current_acceleration = x0, v0, a0
    if stop:
        inp.control_interface = ControlInterface.Velocity
        du, dw = v0[:3], v0[3:]
    else:
        inp.target_position = target
        du, dw = target[:3] - x0[:3], target[3:] - x0[3:]
    inp.target_velocity = np.zeros(6)
    inp.target_acceleration = np.zeros(6)
    su = _shares(du, v0[:3], a0[:3])
    sw = _shares(dw, v0[3:], a0[3:])
    inp.max_velocity = np.concatenate([lim.velocity * su, lim.angular_velocity * sw])
    inp.max_acceleration = np.concatenate([lim.acceleration * su, lim.angular_acceleration * sw])
    inp.max_jerk = np.concatenate([lim.jerk * su, lim.angular_jerk * sw])
    inp.synchronization = Synchronization.Phase
    inp.duration_discretization = DurationDiscretization.Discrete
    traj = RuckigTrajectory(6)
    said = ""
    try:
        result = Ruckig(6, dt).calculate(inp, traj)
        status = result.name if result not in (Result.Working, Result.Finished) else None
    except ValueError as exc:  # a code the binding cannot name: "-101 is not a valid Result."
        head = str(exc).split(" ", 1)[0]
        status = _UNNAMED_RESULTS.get(int(head), head) if head.lstrip("-").isdigit() else str(exc)
    except RuckigError as exc:  # no profile found: "\n[ruckig] error in step 1, dof: 0 input: …"
        status = "RuckigError"
        said = f" ({_first_line(exc)})"
    if status is not None:
        raise PlanningFailedError(
            f"ruckig could not plan the move: {status}{said}" + _too_fast(v0, a0, lim),
            status=status,
        )
    return traj


def _first_line(exc: Exception) -> str:
    """The first line of ruckig's message, without the dump of its input that follows."""
    line = next((x.strip() for x in str(exc).splitlines() if x.strip()), type(exc).__name__)
    return line.removesuffix("input:").rstrip(" ,:")


def _too_fast(v0: Array, a0: Array, lim: MotionLimits) -> str:
    """Why a move from a moving state may be beyond ruckig: the state is faster, or
    accelerating harder, than the move's limits (a retarget at a lower speed), so ruckig
    must brake it with the lower jerk first, over a very long time."""
    over = (
        np.linalg.norm(v0[:3]) > lim.velocity
        or np.linalg.norm(v0[3:]) > lim.angular_velocity
        or np.linalg.norm(a0[:3]) > lim.acceleration
        or np.linalg.norm(a0[3:]) > lim.angular_acceleration
    )
    if not over:
        return ""
    return (
        "; the platform is moving faster, or accelerating harder, than this speed allows "
        "(retarget at a higher speed, or stop first)"
    )


def _sample(traj: RuckigTrajectory, t: Array) -> tuple[Array, Array, Array, Array]:
    """Position, velocity, acceleration and jerk (N, 6) of a ruckig trajectory at times t,
    evaluated from its piecewise-cubic profiles in one pass (no per-sample calls)."""
    tables = []
    for prof in traj.profiles[0]:
        seg_t = [*prof.brake.t, *prof.t]
        seg = np.array([
            [*prof.brake.p, *prof.p[:7]], [*prof.brake.v, *prof.v[:7]],
            [*prof.brake.a, *prof.a[:7]], [*prof.brake.j, *prof.j],
        ])  # fmt: skip
        tables.append((np.concatenate([[0.0], np.cumsum(seg_t)]), seg[0], seg[1], seg[2], seg[3]))
    if fused.available():  # the same cubics, compiled
        c = fused.piecewise_cubics(tables, t)
        return c[:, :6], c[:, 6:12], c[:, 12:18], c[:, 18:]
    out = [np.empty((len(t), 6)) for _ in range(4)]
    for k, (starts, ps, vs, accs, js) in enumerate(tables):
        durations = np.diff(starts)
        i = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(durations) - 1)
        h = np.minimum(t - starts[i], durations[i])
        p0, v0, a0, j = ps[i], vs[i], accs[i], js[i]
        out[0][:, k] = p0 + h * (v0 + h * (a0 / 2 + h * j / 6))
        out[1][:, k] = v0 + h * (a0 + h * j / 2)
        out[2][:, k] = a0 + h * j
        out[3][:, k] = np.where(t >= starts[-1], 0.0, j)  # at rest after the end
    return out[0], out[1], out[2], out[3]


def _platform_motion(
    x: Array, xd: Array, xdd: Array, xddd: Array, R0: Array, collinear: bool = False
) -> tuple[Array, Array, Array, Array, Array]:
    """Coordinates [p; φ] and their rates → pose, twist, acceleration and jerk samples.

    ``collinear``: the rotation runs along one fixed axis (a phase-synchronized move from
    rest), where ω = φ̇, ω̇ = φ̈ and ω̈ = φ⃛ hold exactly.
    """
    phi, phid, phidd, phiddd = x[:, 3:], xd[:, 3:], xdd[:, 3:], xddd[:, 3:]
    R = fused.rotations(phi, R0)
    if collinear:  # φ, φ̇, φ̈, φ⃛ along one axis: J_l φ̇ = φ̇ and J̇_l φ̇ = 0 exactly
        return x[:, :3], R, xd, xdd, xddd

    if fused.available():  # the same equations, compiled
        w, wd, wdd = fused.omega_terms(phi, phid, phidd, phiddd, 1e-4, taylor=True)
        return (
            x[:, :3],
            R,
            np.concatenate([xd[:, :3], w], axis=1),
            np.concatenate([xdd[:, :3], wd], axis=1),
            np.concatenate([xddd[:, :3], wdd], axis=1),
        )

    def omega_dot(f: Array, fd: Array, fdd: Array) -> Array:
        Jl, Jld = so3_left_jacobian(f), so3_left_jacobian_dot(f, fd)
        return np.einsum("nij,nj->ni", Jl, fdd) + np.einsum("nij,nj->ni", Jld, fd)

    w = np.einsum("nij,nj->ni", so3_left_jacobian(phi), phid)
    wd = omega_dot(phi, phid, phidd)
    # ω̈ by a central difference of ω̇ along the exact local cubic of the profile (h ≪ any
    # segment, error O(h²)); in rest-to-rest moves φ ∥ φ̇ and this is φ⃛ to rounding.
    h = 1e-4
    ahead = [
        phi + h * phid + h * h / 2 * phidd + h**3 / 6 * phiddd,
        phid + h * phidd + h * h / 2 * phiddd,
        phidd + h * phiddd,
    ]
    back = [
        phi - h * phid + h * h / 2 * phidd - h**3 / 6 * phiddd,
        phid - h * phidd + h * h / 2 * phiddd,
        phidd - h * phiddd,
    ]
    wdd = (omega_dot(*ahead) - omega_dot(*back)) / (2 * h)
    return (
        x[:, :3],
        R,
        np.concatenate([xd[:, :3], w], axis=1),
        np.concatenate([xdd[:, :3], wd], axis=1),
        np.concatenate([xddd[:, :3], wdd], axis=1),
    )


def _time_scale(traj: Trajectory, robot: Robot) -> float:
    """Largest λ ≤ 1 (approximately, exact from rest) under which every slider and platform
    limit of ``traj`` would hold when the move is run λ times as fast."""
    r = traj.limits.ratios
    lam = 1.0
    for name, power in (("velocity", 1), ("acceleration", 2), ("jerk", 3)):
        for group in ("slider_", "platform_", "platform_angular_"):
            ratio = r[group + name]
            if ratio > 1.0:
                lam = min(lam, ratio ** (-1.0 / power))
    if r["slider_force"] > 1.0:
        # τ = τ_g + λ² τ_dyn: the gravity part does not scale.
        ik = traj.ik
        assert ik is not None  # a trajectory fresh from build_trajectory
        zero = np.zeros_like(traj.twist)
        tau_g = MODELS[traj.model](robot, ik, zero, zero)
        dyn = np.abs(traj.tau_ff - tau_g)
        room = robot.limits.slider.force - np.abs(tau_g)
        if np.any(room <= 0):
            k, i = np.unravel_index(int(np.argmin(room)), room.shape)
            raise LimitViolationError(
                f"slider {i} needs {abs(tau_g[k, i]):.1f} N just to hold the platform at sample "
                f"{k}, over its force limit {robot.limits.slider.force:g} N",
                slider=int(i),
                sample=int(k),
            )
        with np.errstate(divide="ignore"):
            lam = min(lam, float(np.sqrt(np.min(np.where(dyn > 0, room / dyn, np.inf)))))
    return lam


def plan_ptp(
    robot: Robot,
    start: PlatformState,
    target: Pose,
    *,
    speed: float = 1.0,
    dt: float = 1e-3,
    model: str = "complete",
) -> Trajectory:
    """A jerk-limited move from ``start`` (any state) to rest at ``target``.

    Raises :class:`UnreachableError` when the target, or a sample on the way, is outside
    the workspace (naming the chain and why), :class:`LimitViolationError` when no time
    scaling can keep a limit (e.g. a static force), :class:`PlanningFailedError` on a
    ruckig failure.
    """
    require_reachable(fused.reach(robot, np.array(target.position), target.rotation), what="target")
    return plan_or_brake_first(
        robot, start, lambda s: _plan_to(robot, s, target, speed, dt, model), dt=dt, model=model
    )


def plan_or_brake_first(
    robot: Robot,
    start: PlatformState,
    move: Callable[[PlatformState], Trajectory],
    *,
    dt: float = 1e-3,
    model: str = "complete",
) -> Trajectory:
    """``move(start)``, or, when that raises :class:`LimitViolationError` from a moving
    ``start`` (the platform's commanded state, base frame, SI), the platform's
    :func:`plan_stop` from ``start`` followed by ``move`` from the rest where the stop ends.

    ``move`` plans a ptp move (kind "ptp") from the platform state it is given. The joined
    trajectory has samples t = k·dt [s]: the stop's, then the move's shifted by the stop's
    duration (its first sample, the stop's last, once), and ``info["via_stop"]`` = the
    stop's duration [s]. A start at rest re-raises the error: braking cannot help there.
    """
    try:
        return move(start)
    except LimitViolationError:
        if start.at_rest_now:
            raise
    # From some moving states no time scaling of the synchronized retarget keeps the
    # platform's norm limits: the start's own acceleration already fills the share of a
    # coordinate that the new direction needs too. Then brake to rest on the way and go
    # from there: slower, but continuous and inside every limit.
    stop = plan_stop(robot, start, dt=dt, model=model)
    rest = move(stop.state(len(stop.t) - 1))
    t = np.round(np.concatenate([stop.t, stop.t[-1] + rest.t[1:]]), 12)

    def joined(a: Array, b: Array) -> Array:
        return np.concatenate([a, b[1:]])

    traj = build_trajectory(
        robot, "ptp", t, joined(stop.position, rest.position),
        joined(stop.rotation, rest.rotation), joined(stop.twist, rest.twist),
        joined(stop.accel, rest.accel), joined(stop.jerk, rest.jerk), model=model,
        info={**rest.info, "via_stop": round(stop.duration, 9)},
    )  # fmt: skip
    if traj.limits.violations():  # both parts kept them: only rounding could
        raise LimitViolationError(
            f"could not keep the limits {traj.limits.violations()} even braking first",
            ratios=traj.limits.ratios,
        )
    return traj


def _plan_to(
    robot: Robot, start: PlatformState, target: Pose, speed: float, dt: float, model: str
) -> Trajectory:
    goal = (np.asarray(target.position, dtype=float), target.rotation)
    return plan_frame_move(
        robot, start, goal, MotionLimits.of(robot, speed), what="straight line", dt=dt, model=model
    )


def plan_stop(
    robot: Robot, state: PlatformState, *, dt: float = 1e-3, model: str = "complete"
) -> Trajectory:
    """The shortest jerk-limited stop from ``state`` within the platform limits."""
    return plan_frame_move(
        robot, state, None, MotionLimits.of(robot), what="stop", dt=dt, model=model
    )


def plan_frame_move(
    robot: Robot,
    start: PlatformState,
    target: tuple[Array, Array] | None,
    limits: MotionLimits,
    *,
    what: str,
    to_platform: SampleMap | None = None,
    dt: float = 1e-3,
    model: str = "complete",
) -> Trajectory:
    """The jerk-limited move of one frame fixed in the platform (the platform's own, or a
    tool frame) to rest at ``target``, or its shortest stop when ``target`` is None,
    replanned slower until the robot keeps every limit.

    ``start`` is that frame's state in base coordinates at the start: position p0 (3,)
    [m] of its origin, rotation R0 (3, 3), twist [v0; ω0] and acceleration [a0; ω̇0] (6,)
    [m/s, rad/s, m/s², rad/s²] of its origin. ``target`` is (p (3,) [m], R (3, 3)) of the
    frame at the end. ruckig plans the six coordinates x = [p; φ], R(t) = exp(φ(t)) R0
    (module docstring), from x(0) = [p0; 0], ẋ(0) = [v0; ω0], ẍ(0) = [a0; ω̇0] to rest at
    [p; log(R R0ᵀ)] within ``limits`` (each norm shared among the coordinates; a stop
    brakes to zero velocity wherever it ends). ``to_platform`` maps every sample of the
    frame to the platform's (:data:`SampleMap`; None: the frame is the platform's) before
    :func:`build_trajectory` checks every limit on every sample; while one is broken the
    whole move is replanned with the limits scaled by λ (:meth:`MotionLimits.scaled`).
    Samples t = k·dt [s], k = 0 … round(duration / dt).

    ``what`` names the motion in errors ("the {what} leaves the workspace at t = …").
    Raises :class:`UnreachableError` / :class:`SingularError` at the first sample outside
    the workspace, :class:`LimitViolationError` when no replan keeps the limits,
    :class:`PlanningFailedError` when ruckig fails.
    """
    x0 = np.concatenate([start.position, np.zeros(3)])
    stop = target is None
    if target is None:
        xt, kind = x0, "stop"
    else:
        p, R = target
        xt, kind = np.concatenate([p, log_so3(R @ start.rotation.T)]), "ptp"
    lam = 1.0
    for attempt in range(_MAX_REPLANS):
        rk = _solve(x0, start.twist.copy(), start.accel.copy(), xt, limits.scaled(lam), dt, stop)
        n = round(rk.duration / dt)
        t = np.round(np.arange(n + 1) * dt, 12)  # no 0.5710000000000001 in replies
        coords = _sample(rk, t)
        axis = xt[3:] - x0[3:]
        # From rest, phase synchronization keeps φ on the axis of the target rotation.
        collinear = (
            start.at_rest_now
            and not stop
            and bool(np.allclose(np.cross(coords[0][:, 3:], axis), 0.0, atol=1e-14))
        )
        motion = _platform_motion(*coords, start.rotation, collinear=collinear)
        if to_platform is not None:
            motion = to_platform(*motion)
        traj = build_trajectory(
            robot, kind, t, *motion, model=model, info={"time_scale": lam, "replans": attempt}
        )
        require_in_workspace(traj, what)
        if not traj.limits.violations():
            return traj
        lam = _time_scale(traj, robot) * lam * (1.0 - 10 * TOLERANCE) ** 3
    raise LimitViolationError(
        f"could not keep the limits {traj.limits.violations()} after {_MAX_REPLANS} replans",
        ratios=traj.limits.ratios,
    )
