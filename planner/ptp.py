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

Bounded work. A retarget at a low ``speed`` from a fast state is planned with the low
speed's limits (acceleration × speed², jerk × speed³), and ruckig may brake the state over
hundreds of seconds, far outside the workspace, and come back. Two guards keep such a
move from costing more than its answer:

- A move is refused before it is sampled when ruckig's duration exceeds
  :func:`max_duration`: :data:`DURATION_FACTOR` (2) times the slowest legitimate move,
  once to brake whatever the start is doing and once to travel. The error is
  ``planning_failed`` (status "DurationBound", with the duration and the bound), as for
  ruckig's own ErrorTrajectoryDuration: the solver's answer is refused, it is not that no
  time scaling keeps a limit. The slowest legitimate move (:func:`full_stroke_duration`)
  is a full-stroke move at the minimum speed :data:`planner.request.MIN_SPEED` (0.01),
  rest to rest and time-optimal: over the longest slider stroke plus twice the planned
  frame's distance from the platform origin (the most a tool origin swings), or over π
  rad of rotation (the most a geodesic turns), whichever takes longer. For the default
  robot's platform that is 1.6 m at 0.005 m/s, 0.0002 m/s² and 0.00002 m/s³:
  1.6/0.005 + 0.005/0.0002 + 0.0002/0.00002 = 320 + 25 + 10 = 355 s (π rad takes
  349.2 s), so a move may last 710 s. The stroke is 2.5 times the platform's longest
  straight line, 0.65 m along the rails at home orientation (the six sliders sit at
  different offsets), which takes 164.6 s at that speed.
- A long move under the bound is screened before it is built
  (:func:`planner.trajectory.screen_workspace`): one sample in 32, then every sample up to
  the first the robot cannot take. A move that leaves the workspace 0.68 s into 250 s is
  refused after the inverse kinematics of about 4,800 samples instead of the mapping of
  all 250,634, with the error the full build gives.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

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
from planner.limits import TOLERANCE, norm_shares
from planner.request import MIN_SPEED
from planner.trajectory import (
    PlatformState,
    Trajectory,
    build_trajectory,
    require_in_workspace,
    screen_workspace,
)

Array = NDArray[np.float64]

#: ruckig's result codes (ruckig/result.hpp) that its Python binding has no member for:
#: ``calculate`` raises ``ValueError("-101 is not a valid Result.")`` on them.
_UNNAMED_RESULTS = {-101: "ErrorTrajectoryDuration", -104: "ErrorZeroLimits"}
_MAX_REPLANS = 8
#: A move may last this many times the slowest legitimate move (:func:`max_duration`):
#: once to brake whatever the start is doing, once to travel.
DURATION_FACTOR = 2.0
#: Moves of more samples than this are screened for the workspace before they are built
#: (:func:`planner.trajectory.screen_workspace`); a shorter one builds in ~40 ms or less.
_SCREEN_FROM = 4096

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
    su = norm_shares(du, v0[:3], a0[:3])
    sw = norm_shares(dw, v0[3:], a0[3:])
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


def full_stroke_duration(robot: Robot, lever: float = 0.0) -> float:
    """The slowest legitimate move [s] of a frame ``lever`` [m] from the platform origin:
    rest to rest, time-optimal, at the minimum speed's limits (:meth:`MotionLimits.of`
    ``(robot, MIN_SPEED)``), over the longest slider stroke plus 2·``lever`` or over π rad
    of rotation, whichever takes longer (module docstring; 355 s for the default robot's
    platform)."""
    lim = MotionLimits.of(robot, MIN_SPEED)
    stroke = float(np.max(robot.stroke[:, 1] - robot.stroke[:, 0])) + 2.0 * lever
    return max(
        _rest_to_rest(stroke, lim.velocity, lim.acceleration, lim.jerk),
        _rest_to_rest(np.pi, lim.angular_velocity, lim.angular_acceleration, lim.angular_jerk),
    )


def max_duration(robot: Robot, lever: float = 0.0) -> float:
    """The longest a ptp move of a frame ``lever`` [m] from the platform origin may last
    [s]: :data:`DURATION_FACTOR` × :func:`full_stroke_duration` (710 s for the default
    robot's platform). ruckig's moves that are longer are refused before they are sampled."""
    return DURATION_FACTOR * full_stroke_duration(robot, lever)


def _rest_to_rest(distance: float, v: float, a: float, j: float) -> float:
    """ruckig's duration [s] of a time-optimal move of ``distance`` from rest to rest."""
    inp = InputParameter(1)
    inp.current_position, inp.target_position = [0.0], [distance]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [a], [j]
    traj = RuckigTrajectory(1)
    try:
        result = Ruckig(1).calculate(inp, traj)
    except (ValueError, RuckigError):  # limits too small for its numbers: no bound
        return math.inf
    return float(traj.duration) if result in (Result.Working, Result.Finished) else math.inf


def _require_bounded(
    duration: float, bound: float, v0: Array, a0: Array, lim: MotionLimits, what: str
) -> None:
    """Refuse a move of ruckig's ``duration`` [s] over ``bound`` [s] before it is sampled."""
    if duration <= bound:
        return
    raise PlanningFailedError(
        f"the {what} would last {duration:.1f} s, longer than the {bound:.1f} s bound: twice "
        f"this robot's slowest legitimate move (a full stroke at the minimum speed "
        f"{MIN_SPEED:g}), so it is not planned" + _too_fast(v0, a0, lim),
        status="DurationBound",
        duration=round(duration, 6),
        bound=round(bound, 6),
    )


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


def _poses_at(
    rk: RuckigTrajectory, t: Array, R0: Array, to_platform: SampleMap | None, idx: Array
) -> tuple[Array, Array]:
    """The platform poses of samples ``idx`` of a ruckig move sampled at times ``t``, by
    the arithmetic of :func:`_sample`, :func:`_platform_motion` and ``to_platform``, each
    sample on its own: the poses the full sampling gives those samples, to the bit."""
    x = _sample(rk, t[idx])[0]
    p, R = x[:, :3], fused.rotations(x[:, 3:], R0)
    if to_platform is not None:  # the poses do not depend on the rates: zeros for them
        zero = np.zeros((len(idx), 6))
        p, R = to_platform(p, R, zero, zero, zero)[:2]
    return p, R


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
    ruckig failure or a move longer than :func:`max_duration`.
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
    lever: float = 0.0,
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
    Samples t = k·dt [s], k = 0 … round(duration / dt). ``lever`` [m] is the frame's
    distance from the platform origin (0 for the platform's own): a move longer than
    :func:`max_duration` of it is refused before it is sampled, and a long one is screened
    for the workspace before it is built (module docstring).

    ``what`` names the motion in errors ("the {what} leaves the workspace at t = …").
    Raises :class:`UnreachableError` / :class:`SingularError` at the first sample outside
    the workspace, :class:`LimitViolationError` when no replan keeps the limits,
    :class:`PlanningFailedError` when ruckig fails or its move is over the bound.
    """
    x0 = np.concatenate([start.position, np.zeros(3)])
    stop = target is None
    if target is None:
        xt, kind = x0, "stop"
    else:
        p, R = target
        xt, kind = np.concatenate([p, log_so3(R @ start.rotation.T)]), "ptp"
    bound = max_duration(robot, lever)
    lam = 1.0
    for attempt in range(_MAX_REPLANS):
        lim = limits.scaled(lam)
        rk = _solve(x0, start.twist.copy(), start.accel.copy(), xt, lim, dt, stop)
        _require_bounded(rk.duration, bound, start.twist, start.accel, lim, what)
        n = round(rk.duration / dt)
        t = np.round(np.arange(n + 1) * dt, 12)  # no 0.5710000000000001 in replies
        if n > _SCREEN_FROM:
            poses = partial(_poses_at, rk, t, start.rotation, to_platform)
            screen_workspace(robot, t, poses, what, model=model)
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
