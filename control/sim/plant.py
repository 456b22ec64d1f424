"""A simulated robot behind its drives: MuJoCo physics, six slider drives, a watchdog.

What the drives of the real robot will run, in simulation. Slider commands (t, q, q̇, q̈,
τ_ff) are queued with their timestamps and played back at their own times, as a drive
plays a timestamped setpoint stream. Each physics step the drive computes its force by
:func:`~control.laws.drive_pd` from the command sample in force at the step's midpoint and
the measured state at the step's start, saturates it and holds it over the step (RK4
holds ``ctrl`` over a step, so the midpoint is where a held force best represents a
smooth one).

Why timestamps and not arrival times: a Python sender cannot keep a 1 kHz beat. On the
2-core machines the project runs on, ``time.sleep(0.001)`` made only about 835 Hz, and a
loop that sleeps to an absolute deadline and spins the last millisecond (period p99
1.00 ms) was still late by 4–14 ms now and then, which its receiver saw as gaps of
7–48 ms. A stream that must never starve therefore carries timestamps and a short
lookahead, and the drives play each sample at its own time (``docs/simulation.md``).

The physics is the MJCF of :mod:`control.sim.mujoco_model`, built from a *perturbed* copy of
the robot (masses scaled, a payload added) with slider friction the feedforward does not
know, so that tests of the feedforward are not the model checking itself. The
:class:`~control.robot.Robot` the caller plans with stays the unperturbed one.

Frames and units: base frame, SI. Slider coordinate q_i [m] along the rails (MuJoCo's
slide qpos is θ1 = q_i − q_home,i), drive force τ_i [N] on slider i along +X, platform
pose = platform frame origin and rotation in the base frame. Deterministic: the same
config, seed and calls give the same numbers.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from control.errors import InvalidRequestError, PrrsError
from control.kinematics import inverse_kinematics, require_reachable
from control.laws import DriveGains, drive_pd
from control.pose import Pose
from control.robot import Robot
from control.sim.mujoco_model import MujocoRobot, load_mujoco, loop_error, set_state

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Timestamps closer than this fraction of a physics step count as equal, so samples
#: stamped exactly at a step's midpoint (or start) are not lost to rounding.
_TIME_TOLERANCE = 1e-6


class DriveFaultError(PrrsError):
    """The drives are braked (watchdog or :meth:`MujocoPlant.brake`); reset to resume."""

    code = "drive_fault"


@dataclass(frozen=True)
class Payload:
    """A point mass rigidly attached to the platform (the physics knows it, the model not)."""

    mass: float  # [kg]
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m], its position, platform frame


@dataclass(frozen=True)
class Friction:
    """Slider friction in the physics only.

    viscous [N s/m]: MuJoCo joint damping on each slide joint, evaluated in every RK4
    stage. coulomb [N]: MuJoCo's dry friction (``frictionloss``), a soft constraint that
    opposes sliding with at most this force and also holds a slider at rest against
    smaller forces (stiction without a breakaway peak).
    """

    viscous: float = 0.0
    coulomb: float = 0.0


#: Wrench [f; m] on the platform [N, N m], base frame, at the platform's centre of mass
#: (MuJoCo's ``xfrc_applied`` convention): constant, or a function of time [s].
Disturbance = Callable[[float], ArrayLike] | Sequence[float] | Array | None


def _default_gains() -> DriveGains:
    # 25 Hz on a 3 kg effective slider (the lightest platform-space modes reflect 2–3.5
    # kg onto the sliders, the heaviest 18 kg), critically damped, with a slow integral
    # at 2 Hz that removes the static error gravity and model errors leave a pure PD.
    return DriveGains.for_bandwidth(3.0, 25.0, zeta=1.0, integral_hz=2.0)


@dataclass(frozen=True, eq=False)
class PlantConfig:
    """Everything the plant is built from; immutable.

    Parameters
    ----------
    gains : the drives' feedback gains (:class:`~control.laws.DriveGains`).
    force_limit : |τ_i| saturation [N]; ``None`` takes the robot's slider force limit.
    timestep : physics step [s] (RK4).
    control_period : how long one command sample covers [s]: a sample at t is in force
        over [t, t + control_period) for the watchdog (later samples replace it earlier).
    watchdog_timeout : [s]; when no sample has covered the time for longer than this, the
        drives brake by themselves and stay braked until :meth:`MujocoPlant.reset`.
    saturation_timeout : [s]; a drive saturated this long brakes (overload protection).
    brake_force : what the mechanical brake holds [N]; ``None`` is 10× the force limit.
    brake_gains : the holding loop of a braked drive; ``None`` is ``gains`` with 4× kp
        and 2× kd (twice the bandwidth, the same damping ratio), no integral.
    mass_scale : factor on the mass and inertia of the platform, rods and sliders in the
        physics (model error).
    payload : an extra point mass on the platform in the physics.
    friction : slider friction in the physics.
    noise_q, noise_qd : standard deviation of white measurement noise on q [m], q̇ [m/s].
    seed : of the noise generator (restarted at every reset).
    disturbance : external wrench on the platform (see :data:`Disturbance`).
    """

    gains: DriveGains = field(default_factory=_default_gains)
    force_limit: float | None = None
    timestep: float = 1e-3
    control_period: float = 1e-3
    watchdog_timeout: float = 0.02
    saturation_timeout: float = 0.1
    brake_force: float | None = None
    brake_gains: DriveGains | None = None
    mass_scale: float = 1.0
    payload: Payload | None = None
    friction: Friction = Friction()
    noise_q: float = 0.0
    noise_qd: float = 0.0
    seed: int = 0
    disturbance: Disturbance = None

    def __post_init__(self) -> None:
        positive = {"timestep": self.timestep, "control_period": self.control_period}
        positive["mass_scale"] = self.mass_scale
        if self.force_limit is not None:
            positive["force_limit"] = self.force_limit
        non_negative = {
            "watchdog_timeout": self.watchdog_timeout,
            "noise_q": self.noise_q,
            "noise_qd": self.noise_qd,
            "friction.viscous": self.friction.viscous,
            "friction.coulomb": self.friction.coulomb,
        }
        if self.payload is not None:
            non_negative["payload.mass"] = self.payload.mass
        for name, v in positive.items():
            if not (math.isfinite(v) and v > 0):
                raise InvalidRequestError(f"{name}: expected a number > 0, got {v!r}", field=name)
        for name, v in non_negative.items():
            if not (math.isfinite(v) and v >= 0):
                raise InvalidRequestError(f"{name}: expected a number ≥ 0, got {v!r}", field=name)

    def holding_gains(self) -> DriveGains:
        """The braked drives' gains (``brake_gains`` or the default derived from ``gains``)."""
        return self.brake_gains if self.brake_gains is not None else self.gains.scaled(4.0, 2.0)


def perturbed_robot(robot: Robot, mass_scale: float = 1.0, payload: Payload | None = None) -> Robot:
    """The robot the physics simulates: masses and inertias scaled, a payload merged in.

    The payload (point mass m_p at r_p, platform frame) is merged into the platform body:
    m' = m + m_p, c' = (m c + m_p r_p)/m', and the inertia about c' by the parallel-axis
    theorem, I' = I + m (|d|² 1 − d dᵀ) + m_p (|d_p|² 1 − d_p d_pᵀ) with d = c − c',
    d_p = r_p − c'. Kinematics are unchanged.
    """
    s = float(mass_scale)
    m, c, I = s * robot.platform_mass, np.array(robot.platform_com), s * robot.platform_inertia
    if payload is not None and payload.mass > 0:
        r = np.asarray(payload.offset, dtype=float)
        m_new = m + payload.mass
        c_new = (m * c + payload.mass * r) / m_new

        def shift(mass: float, d: Array) -> Array:
            return mass * (float(d @ d) * np.eye(3) - np.outer(d, d))

        I = I + shift(m, c - c_new) + shift(payload.mass, r - c_new)
        m, c = m_new, c_new

    def frozen(a: Array) -> Array:
        out = np.array(a, dtype=float)
        out.setflags(write=False)
        return out

    return dataclasses.replace(
        robot,
        platform_mass=float(m),
        platform_com=frozen(c),
        platform_inertia=frozen(I),
        rod_mass=frozen(s * robot.rod_mass),
        rod_inertia=frozen(s * robot.rod_inertia),
        slider_mass=frozen(s * robot.slider_mass),
    )


class SliderSetpoints(Protocol):
    """Timestamped slider commands; :class:`~control.feedforward.SliderCommands` is one."""

    @property
    def t(self) -> Array: ...  # (N,) [s], strictly increasing

    @property
    def q(self) -> Array: ...  # (N, 6) [m]

    @property
    def qd(self) -> Array: ...  # (N, 6) [m/s]

    @property
    def qdd(self) -> Array: ...  # (N, 6) [m/s²]

    @property
    def tau_ff(self) -> Array: ...  # (N, 6) [N]


@dataclass(frozen=True, eq=False)
class DriveSamples:
    """Slider commands built by hand (same fields as ``SliderCommands``, no IK attached)."""

    t: Array  # (N,) [s]
    q: Array  # (N, 6) [m]
    qd: Array  # (N, 6) [m/s]
    qdd: Array  # (N, 6) [m/s²]
    tau_ff: Array  # (N, 6) [N]

    @classmethod
    def force(cls, t: float, tau: ArrayLike, q: ArrayLike, qd: ArrayLike) -> DriveSamples:
        """One torque-mode sample: τ_ff = ``tau``, the reference set to the measured state
        so that the drive's PD adds nothing (use with zero gains for pure force control)."""
        z = np.zeros((1, 6))
        return cls(
            t=np.array([float(t)]),
            q=np.asarray(q, dtype=float).reshape(1, 6),
            qd=np.asarray(qd, dtype=float).reshape(1, 6),
            qdd=z,
            tau_ff=np.asarray(tau, dtype=float).reshape(1, 6),
        )


@dataclass(frozen=True, eq=False)
class Measurement:
    """What the drives measure at one instant (noise included)."""

    t: float  # [s]
    q: Array  # (6,) [m]
    qd: Array  # (6,) [m/s]


@dataclass(frozen=True, eq=False)
class PlantTrace:
    """One row per physics step, at the step's start time (K rows).

    t:          (K,) [s]
    q, qd:      (K, 6) measured sliders [m], [m/s] (noise included): what the drive used
    q_true:     (K, 6) true sliders [m]
    qd_true:    (K, 6) true slider speeds [m/s]
    q_ref:      (K, 6) commanded position in force over the step [m] (brake target if braked)
    tau_ff:     (K, 6) feedforward in force over the step [N]
    force:      (K, 6) applied drive force, saturated, held over the step [N]
    saturated:  (K, 6) bool, the drive hit its force limit
    position:   (K, 3) true platform origin [m], base frame (MuJoCo)
    rotation:   (K, 3, 3) true platform orientation
    loop_error: (K,) [m], largest rod-tip to platform-joint gap
    covered:    (K,) bool, a command sample covered the step's midpoint
    braking:    (K,) bool
    """

    t: Array
    q: Array
    qd: Array
    q_true: Array
    qd_true: Array
    q_ref: Array
    tau_ff: Array
    force: Array
    saturated: BoolArray
    position: Array
    rotation: Array
    loop_error: Array
    covered: BoolArray
    braking: BoolArray

    @classmethod
    def concatenate(cls, traces: Sequence[PlantTrace]) -> PlantTrace:
        """Rows of several traces, in order."""
        names = [f.name for f in dataclasses.fields(cls)]
        if not traces:
            shapes = {"rotation": (0, 3, 3), "position": (0, 3)}
            one = {"t", "loop_error", "covered", "braking"}
            empty = {
                n: np.zeros(shapes.get(n, (0,) if n in one else (0, 6)), dtype=float) for n in names
            }
            for n in ("saturated", "covered", "braking"):
                empty[n] = empty[n].astype(bool)
            return cls(**empty)
        return cls(**{n: np.concatenate([getattr(tr, n) for tr in traces]) for n in names})


@dataclass
class _Queue:
    """Queued command samples: columns t (K,) and [q, q̇, q̈, τ_ff] (K, 4, 6)."""

    t: Array = field(default_factory=lambda: np.zeros(0))
    x: Array = field(default_factory=lambda: np.zeros((0, 4, 6)))
    cursor: int = -1  # index of the sample in force, −1 before the first


class MujocoPlant:
    """The robot in MuJoCo behind six simulated drives (see the module docstring).

    ``robot`` is the model the caller plans and computes feedforward with; the physics
    simulates :func:`perturbed_robot` of it with ``config``'s friction and disturbance.
    The plant starts at rest at home; :meth:`reset` puts it elsewhere.
    """

    def __init__(self, robot: Robot, config: PlantConfig | None = None) -> None:
        self.robot = robot
        self.config = config if config is not None else PlantConfig()
        cfg = self.config
        self.physics_robot = perturbed_robot(robot, cfg.mass_scale, cfg.payload)
        self.mj: MujocoRobot = load_mujoco(self.physics_robot, timestep=cfg.timestep)
        m = self.mj.model
        m.dof_damping[self.mj.slide_dof] = cfg.friction.viscous
        m.dof_frictionloss[self.mj.slide_dof] = cfg.friction.coulomb
        self.data = mujoco.MjData(m)
        self.force_limit = (
            float(cfg.force_limit) if cfg.force_limit is not None else robot.limits.slider.force
        )
        self._brake_gains = cfg.holding_gains()
        self._brake_force = 10.0 * self.force_limit if cfg.brake_force is None else cfg.brake_force
        self._saturated_for = np.zeros(6)
        self._dist_const: Array | None = None
        self._dist_fn: Callable[[float], ArrayLike] | None = None
        if callable(cfg.disturbance):
            self._dist_fn = cfg.disturbance
        elif cfg.disturbance is not None:
            w = np.asarray(cfg.disturbance, dtype=float)
            if w.shape != (6,) or not np.isfinite(w).all():
                raise InvalidRequestError(
                    f"disturbance: expected 6 finite numbers [f; m], got {w!r}",
                    field="disturbance",
                )
            self._dist_const = w
        self._history: list[PlantTrace] = []
        self.reset(robot.home)

    # ---- state ------------------------------------------------------------------------

    def reset(self, pose: Pose | tuple[ArrayLike, ArrayLike], t0: float = 0.0) -> None:
        """Put the robot at rest at ``pose`` at time ``t0`` [s]; clears commands and brake.

        The joints come from our inverse kinematics (so every loop is closed to rounding),
        velocities are zero, the noise generator restarts from the seed and the recorded
        history is cleared. Until the first command the drives stand on their brakes at
        the reset sliders, and the watchdog arms with that command.

        Raises :class:`~control.errors.UnreachableError` for a pose the robot cannot take.
        """
        if isinstance(pose, Pose):
            p, R = np.asarray(pose.position, dtype=float), pose.rotation
        else:
            p = np.asarray(pose[0], dtype=float).reshape(3)
            R = np.asarray(pose[1], dtype=float).reshape(3, 3)
        ik = inverse_kinematics(self.robot, p, R)
        require_reachable(ik, what="reset pose")
        d = self.data
        mujoco.mj_resetData(self.mj.model, d)
        set_state(self.mj, d, p, R, np.zeros(6), ik.joints[0], np.zeros((6, 6)))
        d.time = float(t0)
        mujoco.mj_forward(self.mj.model, d)
        self._t0 = float(t0)
        self._steps = 0
        self._queue = _Queue()
        self._integral = np.zeros(6)
        self._hold = np.concatenate([ik.sliders, np.zeros((3, 6))]).reshape(4, 6)
        self._braked = False
        self.brake_reason: str | None = None
        self._saturated_for = np.zeros(6)
        self._brake_target = np.zeros(6)
        self._brake_time: float | None = None
        self._rng = np.random.default_rng(self.config.seed)
        self._measured: tuple[int, Array, Array] | None = None
        self._history = []

    @property
    def now(self) -> float:
        """Plant time [s] (an integer number of physics steps since the reset)."""
        return self._t0 + self._steps * self.config.timestep

    @property
    def covered_until(self) -> float:
        """The end [s] of the time the queued commands cover (−inf with none queued)."""
        qu = self._queue
        return float(qu.t[-1]) + self.config.control_period if len(qu.t) else -math.inf

    @property
    def braked(self) -> bool:
        return self._braked

    @property
    def brake_time(self) -> float | None:
        """When the drives braked [s], or ``None``."""
        return self._brake_time

    def true_sliders(self) -> Array:
        """(6,) true slider positions q [m] now (no noise)."""
        return np.asarray(self.data.qpos[self.mj.slide_qpos] + self.robot.home_sliders)

    def pose(self) -> tuple[Array, Array]:
        """True platform (position (3,) [m], rotation (3, 3)) now, base frame."""
        b = self.mj.platform_body
        return self.data.xpos[b].copy(), self.data.xmat[b].reshape(3, 3).copy()

    def loop_error(self) -> float:
        """Largest rod-tip to platform-joint gap [m] now."""
        return loop_error(self.mj, self.data)

    def measure(self) -> Measurement:
        """The drives' measurement now: true q, q̇ plus noise, drawn once per instant (the
        step that follows uses the same numbers)."""
        q, qd = self._measurement()
        return Measurement(self.now, q.copy(), qd.copy())

    def _measurement(self) -> tuple[Array, Array]:
        if self._measured is None or self._measured[0] != self._steps:
            cfg = self.config
            q = self.data.qpos[self.mj.slide_qpos] + self.robot.home_sliders
            qd = self.data.qvel[self.mj.slide_dof].copy()
            if cfg.noise_q > 0 or cfg.noise_qd > 0:
                n = self._rng.standard_normal(12)
                q = q + cfg.noise_q * n[:6]
                qd = qd + cfg.noise_qd * n[6:]
            self._measured = (self._steps, q, qd)
        return self._measured[1], self._measured[2]

    def history(self) -> PlantTrace:
        """Every step since the last reset (or the last :meth:`clear_history`)."""
        return PlantTrace.concatenate(self._history)

    def clear_history(self) -> None:
        """Forget the recorded steps (a long-running drive node keeps none)."""
        self._history.clear()

    # ---- commands ---------------------------------------------------------------------

    def command(self, samples: SliderSetpoints) -> None:
        """Queue timestamped slider commands (``t`` strictly increasing).

        Samples already queued from the batch's first timestamp on are superseded by the
        batch; earlier ones stay. Samples in the past are kept (the latest one not after a
        step's midpoint is the one in force). Raises :class:`DriveFaultError` when braked.
        """
        if self._braked:
            raise DriveFaultError(
                f"drives braked at t = {self._brake_time:.6g} s; reset to command again",
                brake_time=self._brake_time,
            )
        t = np.asarray(samples.t, dtype=float).reshape(-1)
        n = len(t)
        cols = [np.asarray(getattr(samples, k), dtype=float) for k in ("q", "qd", "qdd", "tau_ff")]
        for name, c in zip(("q", "qd", "qdd", "tau_ff"), cols, strict=True):
            if c.shape != (n, 6):
                raise InvalidRequestError(
                    f"commands.{name}: expected shape ({n}, 6), got {c.shape}", field=name
                )
        if n == 0:
            return
        if not (np.isfinite(t).all() and all(np.isfinite(c).all() for c in cols)):
            raise InvalidRequestError("commands: expected finite numbers, got NaN or inf")
        if n > 1 and not np.all(np.diff(t) > 0):
            raise InvalidRequestError("commands.t: expected strictly increasing timestamps")
        qu = self._queue
        tol = _TIME_TOLERANCE * self.config.timestep
        keep = int(np.searchsorted(qu.t, t[0] - tol, side="left"))  # old samples before t[0]
        if qu.cursor < 0:
            start, cursor = 0, -1  # nothing in force yet: keep every old sample still due
        elif qu.cursor < keep:
            start, cursor = qu.cursor, 0  # the sample in force rules until the batch starts
        else:
            # The sample in force is superseded, so the batch starts at or before now and
            # its first sample is already due: nothing old is needed any more.
            start, cursor = keep, -1
        self._queue = _Queue(
            np.concatenate([qu.t[start:keep], t]),
            np.concatenate([qu.x[start:keep], np.stack(cols, axis=1)]),
            cursor,
        )

    def brake(self, reason: str = "commanded") -> None:
        """Brake now: hold the last measured slider positions with the stiff holding loop,
        zero feedforward, until :meth:`reset` (a watchdog's reaction). ``reason`` is kept
        in :attr:`brake_reason`."""
        if self._braked:
            return
        q, _ = self._measurement()
        self._braked = True
        self.brake_reason = reason
        self._brake_target = q.copy()
        self._brake_time = self.now
        self._integral[:] = 0.0
        self._queue = _Queue()  # a faulted drive forgets its setpoints

    # ---- simulation -------------------------------------------------------------------

    def advance(self, until_t: float, *, loop_errors: bool = True) -> PlantTrace:
        """Step the physics to ``until_t`` [s] (rounded up to whole steps), playing the queue.

        Per step [t, t + dt]: the sample in force is the latest with timestamp ≤ t + dt/2
        (zero-order hold); the watchdog brakes when no sample has covered the time for
        longer than ``watchdog_timeout``; the force is :func:`~control.laws.drive_pd` of
        that sample and the measurement at t (integral term when ``gains.ki`` > 0, not
        integrating while saturated), clipped to ±``force_limit`` and held over the step.
        Returns the steps taken (also kept in :meth:`history`); with ``loop_errors=False``
        their ``loop_error`` is NaN (it costs a fifth of a step: a drive node that does not
        report it skips it).
        """
        cfg = self.config
        dt = cfg.timestep
        tol = _TIME_TOLERANCE * dt
        n = max(0, math.ceil((float(until_t) - self.now) / dt - _TIME_TOLERANCE))
        out = _TraceBuffers(n)
        m, d, mr = self.mj.model, self.data, self.mj
        gains, limit = cfg.gains, self.force_limit
        use_integral = bool(np.any(np.asarray(gains.ki) > 0))
        home = self.robot.home_sliders
        zero6 = np.zeros(6)
        for j in range(n):
            t = self.now
            t_mid = t + 0.5 * dt
            q, qd = self._measurement()
            qu = self._queue
            while qu.cursor + 1 < len(qu.t) and qu.t[qu.cursor + 1] <= t_mid + tol:
                qu.cursor += 1
            active = qu.cursor >= 0
            covered = active and t_mid < qu.t[qu.cursor] + cfg.control_period + tol
            # The watchdog arms with the first command, as a drive's does once its master has
            # enabled it: before that the drive holds where it was reset, waiting.
            if not covered and not self._braked and active:
                since = qu.t[qu.cursor] + cfg.control_period
                if t_mid - since > cfg.watchdog_timeout + tol:
                    self.brake(f"watchdog: no setpoint for {t_mid - since:.3f} s")
            # Until its first command a drive stands on its brake, as drives power up: it
            # does not sag under the platform's weight, and no integral winds up that the
            # first command's feedforward would then have to undo (measured: a 0.5 mm sag
            # and a 0.37 mm following error on the first move when holding with the motor).
            holding = self._braked or not active
            if holding:
                ref, ff = (self._brake_target if self._braked else self._hold[0]), zero6
                tau = drive_pd(ref, zero6, zero6, q, qd, self._brake_gains)
            else:
                x = qu.x[qu.cursor]
                ref, ff = x[0], x[3]
                if use_integral:
                    tau = drive_pd(ref, x[1], ff, q, qd, gains, integral=self._integral)
                else:
                    tau = drive_pd(ref, x[1], ff, q, qd, gains)
            # A braked drive holds with its mechanical brake, which is stronger than the motor.
            cap = self._brake_force if holding else limit
            force = np.clip(tau, -cap, cap)
            sat = force != tau
            # Like a real drive's overload protection: saturated for too long, it brakes.
            self._saturated_for = np.where(sat, self._saturated_for + dt, 0.0)
            if not holding and self._saturated_for.max() > cfg.saturation_timeout:
                i = int(np.argmax(self._saturated_for))
                self.brake(f"overload: drive {i + 1} saturated for {self._saturated_for[i]:.3f} s")
            if use_integral and not holding:
                # Conditional integration (anti-windup): a saturated drive stops integrating
                # the error that pushes it further into its limit.
                e = ref - q
                grow = ~sat | (e * tau < 0)
                self._integral += np.where(grow, e * dt, 0.0)
            if self._dist_fn is not None:
                d.xfrc_applied[mr.platform_body] = np.asarray(self._dist_fn(t_mid), dtype=float)
            elif self._dist_const is not None:
                d.xfrc_applied[mr.platform_body] = self._dist_const
            out.row(
                j,
                t=t,
                q=q,
                qd=qd,
                q_true=d.qpos[mr.slide_qpos] + home,
                qd_true=d.qvel[mr.slide_dof],
                q_ref=ref,
                tau_ff=ff,
                force=force,
                saturated=sat,
                position=d.xpos[mr.platform_body],
                rotation=d.xmat[mr.platform_body],
                loop_error=loop_error(mr, d) if loop_errors else math.nan,
                covered=covered,
                braking=self._braked,
            )
            d.ctrl[:] = force
            mujoco.mj_step(m, d)
            self._steps += 1
            # After mj_step the derived fields describe an RK4 stage, not the new state:
            # refresh positions so pose(), loop_error() and the next row read the present.
            mujoco.mj_kinematics(m, d)
        trace = out.freeze()
        self._history.append(trace)
        return trace


class _TraceBuffers:
    """Preallocated rows of a :class:`PlantTrace` being filled by :meth:`MujocoPlant.advance`."""

    def __init__(self, n: int) -> None:
        self.t = np.empty(n)
        names = ("q", "qd", "q_true", "qd_true", "q_ref", "tau_ff", "force")
        self.six = {k: np.empty((n, 6)) for k in names}
        self.saturated = np.empty((n, 6), dtype=bool)
        self.position = np.empty((n, 3))
        self.rotation = np.empty((n, 3, 3))
        self.loop_error = np.empty(n)
        self.covered = np.empty(n, dtype=bool)
        self.braking = np.empty(n, dtype=bool)

    def row(
        self,
        j: int,
        *,
        t: float,
        q: Array,
        qd: Array,
        q_true: Array,
        qd_true: Array,
        q_ref: Array,
        tau_ff: Array,
        force: Array,
        saturated: BoolArray,
        position: Array,
        rotation: Array,
        loop_error: float,
        covered: bool,
        braking: bool,
    ) -> None:
        self.t[j] = t
        six = self.six
        six["q"][j], six["qd"][j], six["q_true"][j], six["qd_true"][j] = q, qd, q_true, qd_true
        six["q_ref"][j], six["tau_ff"][j], six["force"][j] = q_ref, tau_ff, force
        self.saturated[j] = saturated
        self.position[j] = position
        self.rotation[j] = rotation.reshape(3, 3)
        self.loop_error[j] = loop_error
        self.covered[j] = covered
        self.braking[j] = braking

    def freeze(self) -> PlantTrace:
        return PlantTrace(
            t=self.t,
            saturated=self.saturated,
            position=self.position,
            rotation=self.rotation,
            loop_error=self.loop_error,
            covered=self.covered,
            braking=self.braking,
            **self.six,
        )
