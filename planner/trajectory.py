"""The planner's output: a platform trajectory sampled at the control period, with the
slider commands it maps to and the check of every limit on every sample.

Whatever made the motion (ruckig, toppra + OSQP, a stop), :func:`build_trajectory` maps
its samples through the inverse kinematics, the chain rates and the dynamics model, then
measures each limit on each sample (:mod:`planner.limits`). Nothing downstream trusts the
generator: the samples are the acceptance test, and :func:`require_in_workspace` is the
error every planner gives for the first sample the robot cannot take.

A long motion that leaves the workspace early need not be mapped whole to find out:
:func:`screen_workspace` takes every :data:`SCREEN_STRIDE`-th sample up to the first one
outside, then every sample up to that one, and raises the error
:func:`require_in_workspace` would raise after the full build, at a cost that grows with
how soon the motion leaves rather than with how long it lasts.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from control.dynamics import MODELS
from control.errors import SingularError, UnreachableError
from control.kinematics import IKResult, inverse_kinematics
from control.pose import Pose, rpy_from_matrix
from control.rates import ChainRates, chain_rates
from control.robot import Robot
from planner import fused
from planner.limits import LimitReport, evaluate_limits, slider_jerk

Array = NDArray[np.float64]

#: :func:`screen_workspace` takes every this many samples first (32 ms at 1 ms): a motion
#: that leaves the workspace and comes back between two of them passes the screen, and the
#: full build finds it, as without the screen.
SCREEN_STRIDE = 32
#: Samples per call of the inverse kinematics in the screen (about 40 ms of work each).
_SCREEN_CHUNK = 4096

CSV_COLUMNS = (
    ["t", "x", "y", "z", "roll", "pitch", "yaw"]
    + [f"q{i}" for i in range(1, 7)]
    + [f"qd{i}" for i in range(1, 7)]
    + [f"qdd{i}" for i in range(1, 7)]
    + [f"tau{i}" for i in range(1, 7)]
)


@dataclass(frozen=True)
class PlatformState:
    """The platform's commanded state at one instant (base frame, SI)."""

    position: Array  # (3,) [m]
    rotation: Array  # (3, 3)
    twist: Array  # (6,) [v; ω] [m/s, rad/s]
    accel: Array  # (6,) [v̇; ω̇] [m/s², rad/s²]

    @classmethod
    def at_rest(cls, pose: Pose) -> PlatformState:
        return cls(np.array(pose.position), pose.rotation, np.zeros(6), np.zeros(6))

    @property
    def pose(self) -> Pose:
        return Pose.from_array([*self.position, *rpy_from_matrix(self.rotation)])

    @property
    def at_rest_now(self) -> bool:
        return bool(np.all(self.twist == 0.0) and np.all(self.accel == 0.0))


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A sampled platform trajectory and its slider commands.

    t:        (N,) [s] from 0, one sample per control period
    position: (N, 3), rotation: (N, 3, 3), twist / accel / jerk: (N, 6) (base frame;
              jerk = [v⃛; ω̈])
    q, qd, qdd, qddd, tau_ff: (N, 6) slider commands [m, m/s, m/s², m/s³, N]
    """

    kind: str
    t: Array
    position: Array
    rotation: Array
    twist: Array
    accel: Array
    jerk: Array
    q: Array
    qd: Array
    qdd: Array
    qddd: Array
    tau_ff: Array
    ik: IKResult | None = field(repr=False)  # None once shipped off its planner process
    limits: LimitReport
    model: str = "complete"
    info: dict[str, object] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    @property
    def binding_limit(self) -> str:
        return self.limits.binding

    @property
    def rpy(self) -> Array:
        return rpy_from_matrix(self.rotation)

    def state(self, k: int) -> PlatformState:
        """The commanded state at sample ``k`` (to retarget or stop from)."""
        return PlatformState(
            self.position[k].copy(),
            self.rotation[k].copy(),
            self.twist[k].copy(),
            self.accel[k].copy(),
        )

    def csv_table(self) -> Array:
        """Rows of ``t,x,y,z,roll,pitch,yaw,q1..q6,qd1..qd6,qdd1..qdd6,tau1..tau6``."""
        return np.column_stack(
            [self.t, self.position, self.rpy, self.q, self.qd, self.qdd, self.tau_ff]
        )

    def summary(self) -> dict[str, object]:
        """The plan summary as plain JSON values."""
        return {
            "kind": self.kind,
            "duration": round(self.duration, 9),
            "binding_limit": self.binding_limit,
            "samples": len(self.t),
            "limit_ratios": {k: round(v, 6) for k, v in self.limits.ratios.items()},
            **self.info,
        }


def build_trajectory(
    robot: Robot,
    kind: str,
    t: ArrayLike,
    position: ArrayLike,
    rotation: ArrayLike,
    twist: ArrayLike,
    accel: ArrayLike,
    jerk: ArrayLike,
    *,
    model: str = "complete",
    info: dict[str, object] | None = None,
) -> Trajectory:
    """Map platform samples to slider commands and measure every limit on every sample.

    The complete model runs through the compiled kernel of :mod:`planner.fused` when it is
    available (one pass, no Python per sample); otherwise, and for other models, through
    the numpy kernels of :mod:`control`, which the tests hold the compiled one to.
    """
    ts = np.asarray(t, dtype=float)
    tw = np.asarray(twist, dtype=float)
    ac = np.asarray(accel, dtype=float)
    jk = np.asarray(jerk, dtype=float)
    if model == "complete" and fused.available():
        m = fused.map_samples(robot, np.asarray(position), np.asarray(rotation), tw, ac, jk)
        ik, qd, qdd, qddd, tau = m.ik, m.qd, m.qdd, m.qddd, m.tau
    else:
        ik = inverse_kinematics(robot, position, rotation)
        rates: ChainRates = chain_rates(robot, ik, tw, ac)
        tau = MODELS[model](robot, ik, tw, ac, rates=rates)
        qddd = slider_jerk(ik, rates, tw, ac, jk)
        qd, qdd = rates.qd, rates.qdd
    report = evaluate_limits(robot, ik, qd, qdd, qddd, tau, tw, ac, jk)
    return Trajectory(
        kind=kind,
        t=ts,
        position=ik.position,
        rotation=ik.rotation,
        twist=tw,
        accel=ac,
        jerk=jk,
        q=ik.sliders,
        qd=qd,
        qdd=qdd,
        qddd=qddd,
        tau_ff=tau,
        ik=ik,
        limits=report,
        model=model,
        info=dict(info or {}),
    )


def require_in_workspace(traj: Trajectory, what: str) -> None:
    """Return when the robot can take every sample of ``traj``, else raise for the first
    sample k it cannot (``traj.limits.first_unreachable``).

    :class:`SingularError` when every chain reaches that pose and only the Jacobian's
    conditioning fails there, :class:`UnreachableError` otherwise. The message is "the
    {what} leaves the workspace at t = t_k s: " and the per-chain reasons; ``details``:
    ``sample`` k, ``time`` t_k [s] and ``reasons`` (list of str). ``traj`` must still carry
    its inverse kinematics (fresh from :func:`build_trajectory`).
    """
    rep = traj.limits
    k = rep.first_unreachable
    if k is None:
        return
    assert traj.ik is not None
    raise _leaves_workspace(what, k, traj.t[k], rep.unreachable_reasons, traj.ik.status[k])


def screen_workspace(
    robot: Robot,
    t: Array,
    poses_at: Callable[[NDArray[np.intp]], tuple[Array, Array]],
    what: str,
    *,
    model: str = "complete",
    stride: int = SCREEN_STRIDE,
) -> None:
    """Raise the error :func:`require_in_workspace` will raise for a motion once it is
    built, when a screen of its samples finds it leaving the workspace; else return, and
    the full build decides as before.

    ``t`` (N,) [s] are the motion's sample times; ``poses_at(idx)`` gives the platform
    positions (len(idx), 3) [m] and rotations (len(idx), 3, 3) of the samples ``idx``
    (ascending) by the same arithmetic, sample by sample, as the full build's, so the same
    poses to the bit, and :func:`build_trajectory` with ``model`` will solve them with the
    inverse kinematics the screen uses (:func:`_reach`). The screen takes every
    ``stride``-th sample, in time order and
    :data:`_SCREEN_CHUNK` at a time, up to the first the robot cannot take; then every
    sample up to that one, in time order, for the first of all, which is the sample
    :func:`require_in_workspace` names: the same error (class, message, details), found by
    the inverse kinematics of at most N / stride + k + 1 samples instead of N, k the sample
    (fewer when k is in an early chunk of the screened ones).
    """
    n = len(t)
    coarse = np.arange(0, n, stride)
    hit = None
    for s in range(0, len(coarse), _SCREEN_CHUNK):
        idx = coarse[s : s + _SCREEN_CHUNK]
        ok = _reach(robot, *poses_at(idx), model).reachable
        if not ok.all():
            hit = int(idx[int(np.argmin(ok))])
            break
    if hit is None:
        return
    for s in range(0, hit + 1, _SCREEN_CHUNK):
        idx = np.arange(s, min(s + _SCREEN_CHUNK, hit + 1))
        ik = _reach(robot, *poses_at(idx), model)
        bad = np.flatnonzero(~ik.reachable)
        if bad.size:
            i = int(bad[0])
            raise _leaves_workspace(what, s + i, t[s + i], tuple(ik.why(i)), ik.status[i])
    # Not reached with the compiled kernel (the same pose gives the same flags in any
    # batch); should numpy's ever differ in the last bit, the full build decides.


def _reach(robot: Robot, position: Array, rotation: Array, model: str) -> IKResult:
    """The inverse kinematics :func:`build_trajectory` gives the poses with ``model``: the
    compiled kernel's for the complete model when it is available, else numpy's (the two
    agree to rounding, which at the edge of the workspace can flip a flag)."""
    if model == "complete" and fused.available():
        return fused.reach(robot, position, rotation)
    return inverse_kinematics(robot, position, rotation)


def _leaves_workspace(
    what: str, k: int, t_k: float, reasons: Sequence[str], status: NDArray[np.uint8]
) -> SingularError | UnreachableError:
    """The error for sample ``k`` at ``t_k`` [s] with the IK's ``reasons`` and chain
    ``status`` (6,) there (:func:`require_in_workspace`)."""
    # No chain at fault there, only the conditioning: singular, not out of reach.
    err = SingularError if not status.any() else UnreachableError
    return err(
        f"the {what} leaves the workspace at t = {t_k:.3f} s: " + "; ".join(reasons),
        sample=k,
        time=float(t_k),
        reasons=list(reasons),
    )
