"""Servo following: the commanded platform state pursues a streamed target, jerk-limited,
inside every limit, and every plan ends at rest.

One plan answers one target (the latest of a stream). From the commanded state at the
instant the plan starts, ruckig's online interface (``Ruckig.update`` once per control
period) pursues the target in the coordinates x = [p; φ], R = exp(φ) R0 (as
:mod:`planner.ptp`): in pose mode the target position moves on with the stream's velocity
for one stream period (``hold``): the pursuit meets the state the target will have
:data:`LOOK_AHEAD` on (x_t + v_t h + a_t h²/2 at h = age + τ + LOOK_AHEAD, velocity
v_t + a_t h); after that period the plan comes to rest at x_t itself; in twist mode the
target is the velocity alone (ruckig's velocity interface). When no newer target has
replaced the plan ``timeout`` after its message, the plan brakes (velocity interface to
zero) wherever it is: a plan always
ends in a jerk-limited stop and rest, so whatever happens to the stream or the host, the
drives' buffer ends in a stop, never in a hole.

Limits by construction:

- the platform limits are norms: each is shared among the three coordinates by unit
  2-norm shares (c_i = the largest |d_i|/|d| over the displacement, the velocity, the
  acceleration and the target velocity, normalised), so any motion within ruckig's
  per-coordinate limits keeps the norm (a box of equal per-coordinate limits would allow
  √3 times the limit on a diagonal);
- the slider limits through the Jacobian at the start pose: the target's velocity and
  acceleration are scaled as a whole, with the platform limits as a time scale λ
  (speed × λ, acceleration × λ², jerk × λ³), until q̇ = J [v; ω] keeps each slider's
  speed and J [v̇; ω̇] its acceleration; every sample is then measured
  (:func:`planner.trajectory.build_trajectory`) and a plan that still breaks a limit is
  replanned slower;
- near the conditioning limit the speed scales down first: by
  (κ_max − κ)/(κ_max − κ_slow) from κ_slow = :data:`SLOW_CONDITION` κ_max on;
- the target itself is moved inside the soft limits (clipped per axis of the box) and
  inside the workspace and the conditioning limit (the farthest reachable point on the
  line from the start pose to it), and the plan says which limit and axis did it;
- the braking look-ahead: every sample of the plan, its stop included, must be inside the
  workspace, the conditioning limit and the soft limits; else the plan is the stop from
  the start state (brake now), and when even that leaves them, no plan (the caller keeps
  the one it has, which was checked the same way and ends at rest inside).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from ruckig import (
    ControlInterface,
    InputParameter,
    OutputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
)

from control.kinematics import inverse_kinematics, jacobian_condition
from control.pose import matrix_from_rpy, rpy_from_matrix
from control.robot import Robot
from control.screws import exp_so3, log_so3, so3_left_jacobian, so3_left_jacobian_dot
from planner.limits import TOLERANCE, norm_shares
from planner.ptp import MotionLimits, plan_stop
from planner.soft_limits import AXES, SoftLimits
from planner.trajectory import PlatformState, Trajectory, build_trajectory

Array = NDArray[np.float64]

#: From this share of the robot's conditioning limit on, the speed scales down.
SLOW_CONDITION = 0.6
#: The least speed the conditioning leaves (the command must still move away from it).
MIN_CONDITION_SPEED = 0.05
#: A plan's samples at most: its stop follows within this [s] of its start.
MAX_PLAN = 3.0
#: Replans slower when a measured limit is broken, at most.
MAX_REPLANS = 4
#: [s] how far ahead the pursuit meets the predicted target while the stream moves it.
LOOK_AHEAD = 0.04
#: Bisection steps for the farthest reachable target on the line (1/2¹² of the line).
BISECTIONS = 12


@dataclass(frozen=True)
class ServoTarget:
    """What one stream message asks for, in platform coordinates of the base frame.

    ``position`` (3,) [m] and ``rotation`` (3, 3) of the target pose (pose mode), or None
    (twist mode); ``velocity`` (6,) [v; ω] [m/s, rad/s]: the target's velocity (pose mode:
    estimated from the stream) or the commanded twist (twist mode); ``age`` [s]: how long
    before the plan's start the message came; ``hold`` [s]: one stream period;
    ``timeout`` [s]: when, after the message, the plan brakes."""

    position: Array | None
    rotation: Array | None
    velocity: Array
    age: float
    hold: float
    timeout: float
    acceleration: Array | None = None  # (6,) the target's, estimated from the stream
    jerk: Array | None = None  # (6,) the same


@dataclass(frozen=True)
class Limited:
    """Which limit moved or stopped the command, and along which axis (x … yaw, or a
    chain's reason)."""

    limit: str  # "soft_limits", "workspace", "conditioning", "braking"
    axis: str


@dataclass(frozen=True)
class Following:
    """A plan (samples t = k·dt from its start), or None: keep the plan in force."""

    trajectory: Trajectory | None
    limited: Limited | None
    speed: float  # the time scale the plan was made at (conditioning and sliders)


def coordinate_limits(lim: MotionLimits, su: Array, sw: Array) -> tuple[Array, Array, Array]:
    """ruckig's per-coordinate velocity, acceleration and jerk limits (6,) from the norm
    limits and the shares of the translation ``su`` and the rotation ``sw``."""
    v = np.concatenate([lim.velocity * su, lim.angular_velocity * sw])
    a = np.concatenate([lim.acceleration * su, lim.angular_acceleration * sw])
    j = np.concatenate([lim.jerk * su, lim.angular_jerk * sw])
    return v, a, j


def jacobian_speed(robot: Robot, jacobian: Array, velocity: Array, accel: Array) -> float:
    """The largest time scale λ ≤ 1 under which the target's own motion keeps the slider
    limits through the Jacobian at the start pose: q̇ = J [v; ω] within the slider speed
    for the target velocity, and J [v̇; ω̇] (the velocity-product terms left out) within
    the slider acceleration for its acceleration (λ² scales those). What the pursuit adds
    on the way is measured on every sample, and a plan that breaks a limit is replanned
    slower (:func:`follow`)."""
    sl = robot.limits.slider
    speed = float(np.max(np.abs(jacobian @ velocity)))
    push = float(np.max(np.abs(jacobian @ accel)))
    lam = 1.0
    if speed > sl.velocity:
        lam = min(lam, sl.velocity / speed)
    if push > sl.acceleration:
        lam = min(lam, float(np.sqrt(sl.acceleration / push)))
    return lam


def condition_speed(condition: float, max_condition: float) -> float:
    """The speed the conditioning allows: 1 up to SLOW_CONDITION·κ_max, then falling
    linearly to MIN_CONDITION_SPEED at κ_max."""
    slow = SLOW_CONDITION * max_condition
    if condition <= slow:
        return 1.0
    share = (max_condition - condition) / (max_condition - slow)
    return float(max(MIN_CONDITION_SPEED, min(1.0, share)))


def clamp_target(
    robot: Robot, start: PlatformState, p: Array, R: Array, soft: SoftLimits | None
) -> tuple[Array, Array, Limited | None]:
    """The target moved inside the soft limits (per axis of the box) and then inside the
    workspace and the conditioning limit (the farthest reachable point of the line from
    the start pose, position straight and rotation geodesic), with what moved it."""
    limited = None
    if soft is not None:
        x = np.concatenate([p, rpy_from_matrix(R)])
        lo, hi = np.asarray(soft.low), np.asarray(soft.high)
        inside = np.clip(x, lo, hi)
        if not np.array_equal(inside, x):
            worst = int(np.argmax(np.abs(inside - x)))
            limited = Limited("soft_limits", AXES[worst])
            p, R = inside[:3], matrix_from_rpy(inside[3:])
    ik = inverse_kinematics(robot, p, R)
    if bool(ik.reachable[0]):
        return p, R, limited
    kind = "workspace" if ik.status[0].any() else "conditioning"
    dp, dphi = p - start.position, log_so3(R @ start.rotation.T)
    d = np.concatenate([dp, dphi])
    axis = AXES[int(np.argmax(np.abs(d)))]
    lo_s, hi_s = 0.0, 1.0
    for _ in range(BISECTIONS):
        s = 0.5 * (lo_s + hi_s)
        q = inverse_kinematics(robot, start.position + s * dp, exp_so3(s * dphi) @ start.rotation)
        if bool(q.reachable[0]):
            lo_s = s
        else:
            hi_s = s
    return start.position + lo_s * dp, exp_so3(lo_s * dphi) @ start.rotation, Limited(kind, axis)


def _clamp_velocity(v: Array, lim: MotionLimits) -> Array:
    """The target velocity scaled as a whole (never per coordinate) so that its
    translational and rotational norms keep the limits."""
    scale = 1.0
    nv, nw = float(np.linalg.norm(v[:3])), float(np.linalg.norm(v[3:]))
    if nv > lim.velocity:
        scale = min(scale, lim.velocity / nv)
    if nw > lim.angular_velocity:
        scale = min(scale, lim.angular_velocity / nw)
    out: Array = v * scale * (1.0 - 1e-9)
    return out


def pursue(
    robot: Robot,
    start: PlatformState,
    target: ServoTarget,
    goal: Array | None,
    lim: MotionLimits,
    jacobian: Array,
    dt: float,
) -> tuple[tuple[Array, Array, Array, Array], float]:
    """ruckig's online pursuit of ``target`` in the coordinates x = [p; φ] about the start
    rotation, one update per control period until rest (module docstring); ``goal`` (6,)
    is the clamped target in those coordinates (None: twist mode), ``jacobian`` (6, 6)
    the start pose's. Returns x, ẋ, ẍ, x⃛ (N, 6), sample 0 being the start, and the time
    scale the sliders left (:func:`jacobian_speed`). Once the input stops changing (the
    stream period is over, or the plan brakes) the rest is ruckig's trajectory sampled at
    once."""
    x0 = np.concatenate([start.position, np.zeros(3)])
    vt = _clamp_velocity(target.velocity, lim)
    d = (goal - x0) if goal is not None else vt
    su = norm_shares(d[:3], start.twist[:3], start.accel[:3], vt[:3])
    sw = norm_shares(d[3:], start.twist[3:], start.accel[3:], vt[3:])
    at = np.zeros(6) if target.acceleration is None else target.acceleration
    jt = np.zeros(6) if target.jerk is None else target.jerk
    lam = jacobian_speed(robot, jacobian, vt, at)
    vt, at, jt = vt * lam, at * lam**2, jt * lam**3
    scaled = lim.scaled(lam)
    vmax, amax, jmax = coordinate_limits(scaled, su, sw)
    inp, out = InputParameter(6), OutputParameter(6)
    inp.current_position, inp.current_velocity = x0, start.twist.copy()
    inp.current_acceleration = start.accel.copy()
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = vmax, amax, jmax
    # Time-synchronized (ruckig's default): minimum_duration holds for every coordinate
    # only then; the rotation's feedforward keeps it from holding the translation back.
    inp.synchronization = Synchronization.Time
    # the target velocity per coordinate inside its share (ruckig refuses one above it)
    vt = np.clip(vt, -vmax * (1 - 1e-9), vmax * (1 - 1e-9))
    otg = Ruckig(6, dt)
    rows = [(x0, start.twist.copy(), start.accel.copy(), np.zeros(6))]
    tails: list[tuple[Array, Array, Array, Array]] = []
    n_max = round(MAX_PLAN / dt)
    # The first sample at or after the timeout: from it on, the plan brakes.
    brake_at = max(1, math.ceil((target.timeout - target.age) / dt - 1e-9))
    braking = False
    k = 1
    while k <= n_max:
        if not braking and k - 1 >= brake_at:
            braking = True
        pursuing = (k - 1) * dt < target.hold - 1e-9  # one stream period from the start
        if braking or goal is None:
            inp.control_interface = ControlInterface.Velocity
            inp.target_velocity = np.zeros(6) if braking else vt
            inp.target_acceleration = np.zeros(6)
            inp.minimum_duration = None
        elif pursuing:
            # Pursuit: the state the target will have LOOK_AHEAD from now (its velocity
            # and acceleration carried on), reached in no less than that: a profile that
            # meets the stream instead of racing to it (a time-optimal one to a moving
            # state close by runs past it and back).
            h = target.age + k * dt + LOOK_AHEAD
            inp.control_interface = ControlInterface.Position
            inp.target_position = goal + h * (vt + h * (at / 2 + h * jt / 6))
            v_h, a_h = vt + h * (at + h * jt / 2), at + h * jt
            inp.target_velocity = np.clip(v_h, -vmax * (1 - 1e-9), vmax * (1 - 1e-9))
            inp.target_acceleration = np.clip(a_h, -amax * (1 - 1e-9), amax * (1 - 1e-9))
            inp.minimum_duration = LOOK_AHEAD
        else:
            # The stream period is over: to rest at the latest target itself (a stream
            # that ends ends where it said, not where its velocity pointed).
            inp.control_interface = ControlInterface.Position
            inp.target_position = goal
            inp.target_velocity = np.zeros(6)
            inp.target_acceleration = np.zeros(6)
            inp.minimum_duration = None
        result = otg.update(inp, out)
        if result not in (Result.Working, Result.Finished):
            raise RuckigError(f"ruckig: {result}")
        settled = braking or (goal is not None and not pursuing) or (goal is None and k >= 2)
        if settled:
            # The input no longer changes until the plan brakes: the rest of ruckig's
            # trajectory is the plan's, sampled at once (samples k, k + 1, ...).
            rk = out.trajectory
            left = max(0.0, rk.duration - out.time)
            n = math.ceil(left / dt - 1e-9) + 1
            if not braking and k + n - 1 > brake_at:
                n = brake_at - k + 1  # up to the timeout's sample; the stop follows
            times = out.time + dt * np.arange(n)
            tail = sample_trajectory(rk, times)
            tails.append(tail)
            k += n
            if goal is None and not braking and k - 1 < brake_at:
                # A twist holds at its velocity until the timeout's sample.
                steps = np.arange(1, brake_at - k + 2)[:, None] * dt
                x1, v1 = tail[0][-1], tail[1][-1]
                zero = np.zeros((len(steps), 6))
                tail = (x1 + v1 * steps, np.tile(v1, (len(steps), 1)), zero, zero)
                tails.append(tail)
                k += len(steps)
            elif braking or k - 1 < brake_at:
                break  # at rest (braked, or the target reached before the timeout)
            inp.current_position, inp.current_velocity = tail[0][-1], tail[1][-1]
            inp.current_acceleration = tail[2][-1]
            continue
        rows.append((np.array(out.new_position), np.array(out.new_velocity),
                     np.array(out.new_acceleration), np.array(out.new_jerk)))  # fmt: skip
        out.pass_to_input(inp)
        k += 1
    head = tuple(np.array([r[i] for r in rows]) for i in range(4))
    x, xd, xdd, xddd = (np.concatenate([h, *(t_[i] for t_ in tails)]) for i, h in enumerate(head))
    # At rest at the end: ruckig's last state is rest to rounding.
    xd[-1], xdd[-1] = 0.0, 0.0
    return (x, xd, xdd, xddd), lam


def sample_trajectory(rk: Any, t: Array) -> tuple[Array, Array, Array, Array]:
    """Position, velocity, acceleration and jerk (N, 6) of a ruckig trajectory at the
    times ``t`` (from its calculation), from its piecewise-cubic profiles: on the segment
    that holds t, p = p0 + h(v0 + h(a0/2 + h j/6)), v = v0 + h(a0 + h j/2), a = a0 + h j;
    after its end, at the final velocity."""
    out = [np.empty((len(t), 6)) for _ in range(4)]
    for k, prof in enumerate(rk.profiles[0]):
        seg_t = [*prof.brake.t, *prof.t]
        starts = np.concatenate([[0.0], np.cumsum(seg_t)])
        ps = np.array([*prof.brake.p, *prof.p[:7]])
        vs = np.array([*prof.brake.v, *prof.v[:7]])
        acc = np.array([*prof.brake.a, *prof.a[:7]])
        js = np.array([*prof.brake.j, *prof.j])
        durations = np.diff(starts)
        i = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(durations) - 1)
        h = np.minimum(t - starts[i], durations[i])
        p = ps[i] + h * (vs[i] + h * (acc[i] / 2 + h * js[i] / 6))
        v = vs[i] + h * (acc[i] + h * js[i] / 2)
        # Past its end a profile goes on at its final velocity (its acceleration is zero).
        beyond = np.maximum(t - starts[-1], 0.0)
        out[0][:, k] = p + v * beyond
        out[1][:, k] = v
        out[2][:, k] = np.where(beyond > 0, 0.0, acc[i] + h * js[i])
        out[3][:, k] = np.where(t >= starts[-1], 0.0, js[i])
    return out[0], out[1], out[2], out[3]


def platform_samples(
    x: Array, xd: Array, xdd: Array, dt: float, R0: Array
) -> tuple[Array, Array, Array, Array, Array]:
    """Pose, twist, acceleration and jerk samples of the coordinates [p; φ]: R = exp(φ) R0,
    ω = J_l(φ) φ̇, ω̇ = J_l φ̈ + J̇_l φ̇ (J_l the SO(3) left Jacobian), the jerk
    [v⃛; ω̈] by central differences of the accelerations over the samples."""
    phi, phid, phidd = x[:, 3:], xd[:, 3:], xdd[:, 3:]
    R = np.einsum("nij,jk->nik", exp_so3(phi), R0)
    Jl = so3_left_jacobian(phi)
    w = np.einsum("nij,nj->ni", Jl, phid)
    wd = np.einsum("nij,nj->ni", Jl, phidd) + np.einsum(
        "nij,nj->ni", so3_left_jacobian_dot(phi, phid), phid
    )
    twist = np.concatenate([xd[:, :3], w], axis=1)
    accel = np.concatenate([xdd[:, :3], wd], axis=1)
    jerk = np.gradient(accel, dt, axis=0) if len(accel) > 1 else np.zeros_like(accel)
    return x[:, :3].copy(), R, twist, accel, jerk


def follow(
    robot: Robot,
    start: PlatformState,
    target: ServoTarget,
    *,
    speed: float = 1.0,
    soft: SoftLimits | None = None,
    dt: float = 1e-3,
    model: str = "complete",
) -> Following:
    """The plan that answers ``target`` from ``start`` (module docstring)."""
    limited = None
    goal = None
    ik0 = inverse_kinematics(robot, start.position, start.rotation)
    kappa = float(jacobian_condition(ik0.jacobian, robot.characteristic_length)[0])
    lam = speed * condition_speed(kappa, robot.limits.joints.max_condition)
    if lam < speed:
        limited = Limited("conditioning", "speed")
    if target.position is not None and target.rotation is not None:
        p, R, moved = clamp_target(robot, start, target.position, target.rotation, soft)
        limited = moved or limited
        goal = np.concatenate([p, log_so3(R @ start.rotation.T)])
        if moved is not None:  # a target held at a boundary does not move on
            target = ServoTarget(p, R, np.zeros(6), target.age, target.hold, target.timeout)
    for attempt in range(MAX_REPLANS):
        try:
            coords, lam_j = pursue(robot, start, target, goal, MotionLimits.of(robot, lam),
                                   ik0.jacobian[0], dt)  # fmt: skip
        except (RuckigError, ValueError):
            break
        info: dict[str, object] = {"time_scale": lam * lam_j, "replans": attempt}
        traj = _build(robot, coords, start, dt, model, info)
        problem = _outside(traj, soft)
        if problem is not None:
            return _brake_now(robot, start, soft, dt, model, problem, lam)
        if not traj.limits.violations():
            return Following(traj, limited, lam * lam_j)
        worst = max(traj.limits.ratios.values())
        lam *= min(0.95, worst ** (-1.0 / 2)) * (1.0 - 10 * TOLERANCE)
    return _brake_now(robot, start, soft, dt, model, Limited("braking", "limits"), lam)


def _build(
    robot: Robot,
    coords: tuple[Array, Array, Array, Array],
    start: PlatformState,
    dt: float,
    model: str,
    info: dict[str, object],
) -> Trajectory:
    x, xd, xdd, _ = coords
    p, R, twist, accel, jerk = platform_samples(x, xd, xdd, dt, start.rotation)
    # Sample 0 is the start state exactly: the splice continues what was commanded.
    p[0], R[0], twist[0], accel[0] = start.position, start.rotation, start.twist, start.accel
    t = np.round(np.arange(len(x)) * dt, 12)
    return build_trajectory(robot, "servo", t, p, R, twist, accel, jerk, model=model, info=info)


def _outside(traj: Trajectory, soft: SoftLimits | None) -> Limited | None:
    """The limit the first sample outside the workspace, the conditioning limit or the
    soft limits breaks, or None."""
    k = traj.limits.first_unreachable
    if k is not None:
        assert traj.ik is not None
        kind = "workspace" if traj.ik.status[k].any() else "conditioning"
        return Limited(kind, traj.limits.unreachable_reasons[0].split(":")[0])
    if soft is not None:
        err = soft.violation(traj.t, traj.position, traj.rotation)
        if err is not None:
            return Limited("soft_limits", str(err.details.get("axis")))
    return None


def _brake_now(
    robot: Robot,
    start: PlatformState,
    soft: SoftLimits | None,
    dt: float,
    model: str,
    why: Limited,
    lam: float,
) -> Following:
    """The stop from ``start`` when it stays inside, else no plan (keep the one in force,
    which ends at rest inside)."""
    if start.at_rest_now:
        return Following(None, why, lam)
    try:
        stop = plan_stop(robot, start, dt=dt, model=model)
    except Exception:  # a stop the planner cannot make: the plan in force ends in one
        return Following(None, why, lam)
    if _outside(stop, soft) is not None:
        return Following(None, why, lam)
    return Following(stop, why, lam)


__all__ = ["Following", "Limited", "ServoTarget", "follow"]
