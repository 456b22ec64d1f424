"""Every limit of the robot, measured on every sample of a trajectory.

The slider limits (speed, acceleration, jerk, force) apply to each slider; the platform
limits to the norms of the translational and rotational parts of the twist, acceleration
and jerk; the stroke, the passive joints and the Jacobian's conditioning come from the
inverse kinematics' status of each sample. A limit holds when its ratio (largest |value|
over its bound) is at most 1 + ``TOLERANCE``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from control.kinematics import IKResult
from control.rates import ChainRates
from control.robot import Robot
from planner import fused

Array = NDArray[np.float64]

#: Smallest share of a norm limit given to a coordinate (ruckig needs positive limits).
SHARE_FLOOR = 1e-3


def norm_shares(*directions: Array) -> Array:
    """Per-coordinate shares (3,) of a norm limit with unit 2-norm: Σ c_i² = 1, so
    ‖(c_1 L, c_2 L, c_3 L)‖ = L and any motion inside the per-coordinate limits c_i L keeps
    the norm limit L. c_i = max over the directions d of |d_i| / ‖d‖ (a move's displacement,
    and the velocity and acceleration a retarget must brake), floored at SHARE_FLOOR."""
    c = np.full(3, SHARE_FLOOR)
    for d in directions:
        n = float(np.linalg.norm(d))
        if n > 0.0:
            c = np.maximum(c, np.abs(d) / n)
    out: Array = c / np.linalg.norm(c)
    return out


TOLERANCE = 1e-6  # relative: ruckig keeps its limits to 1e-12, QP solutions to ~1e-7

SLIDER_LIMITS = ("slider_velocity", "slider_acceleration", "slider_jerk", "slider_force")
PLATFORM_LIMITS = (
    "platform_velocity",
    "platform_angular_velocity",
    "platform_acceleration",
    "platform_angular_acceleration",
    "platform_jerk",
    "platform_angular_jerk",
)


def _cross(a: Array, b: Array) -> Array:
    return np.cross(a, b)


def _dot(a: Array, b: Array) -> Array:
    return np.einsum("...k,...k->...", a, b)


def slider_jerk(ik: IKResult, rates: ChainRates, twist: Array, accel: Array, jerk: Array) -> Array:
    """Slider jerks q⃛ (N, 6) [m/s³], exactly, from the platform's jerk [v⃛; ω̈].

    Differentiating n_x q̈ = n · a_A + |ṅ|² (see :mod:`control.rates`) once more:
    q⃛ = (ṅ · a_A + n · j_A + 2 ṅ · n̈ − ṅ_x q̈) / n_x, with the jerk of the spherical joint
    centre j_A = v⃛ + ω̈ × r + 2 ω̇ × (ω × r) + ω × (ω̇ × r) + ω × (ω × (ω × r)).
    """
    w, wd = twist[:, None, 3:], accel[:, None, 3:]
    vddd, wdd = jerk[:, None, :3], jerk[:, None, 3:]
    r = ik.arms
    wxr = _cross(w, r)
    j_A = (
        vddd
        + _cross(wdd, r)
        + 2 * _cross(wd, wxr)
        + _cross(w, _cross(wd, r))
        + _cross(w, _cross(w, wxr))
    )
    n, nd, ndd = ik.rods, rates.rod_dot, rates.rod_ddot
    a_A = rates.joint_point_accel
    num = _dot(nd, a_A) + _dot(n, j_A) + 2 * _dot(nd, ndd) - nd[..., 0] * rates.qdd
    out: Array = num / n[..., 0]
    return out


@dataclass(frozen=True)
class LimitReport:
    """How close a trajectory comes to each limit, and whether every sample is reachable."""

    ratios: dict[str, float]  # limit name → max |value| / bound over all samples
    worst_sample: dict[str, int]  # limit name → index of the sample where the max occurs
    values: dict[str, float]  # limit name → max |value| [SI]
    bounds: dict[str, float]  # limit name → bound [SI]
    first_unreachable: int | None  # first sample the robot cannot take, or None
    unreachable_reasons: tuple[str, ...]  # why, per chain, at that sample

    @property
    def binding(self) -> str:
        """The limit the trajectory comes closest to (ties: the first listed)."""
        return max(self.ratios, key=lambda k: self.ratios[k])

    def violations(self, tol: float = TOLERANCE) -> list[str]:
        """Names of the limits broken by more than ``tol`` (relative)."""
        return [k for k, r in self.ratios.items() if r > 1.0 + tol]

    @property
    def ok(self) -> bool:
        return self.first_unreachable is None and not self.violations()


def evaluate_limits(
    robot: Robot,
    ik: IKResult,
    qd: Array,
    qdd: Array,
    qddd: Array,
    tau: Array,
    twist: Array,
    accel: Array,
    jerk: Array,
) -> LimitReport:
    """Measure every limit on every sample (see the module docstring)."""
    sl, pl = robot.limits.slider, robot.limits.platform
    if fused.available():  # the same maxima in one compiled pass
        top, at = fused.limit_maxima(qd, qdd, qddd, tau, twist, accel, jerk)
        bounds_ = (sl.velocity, sl.acceleration, sl.jerk, sl.force, pl.velocity,
                   pl.angular_velocity, pl.acceleration, pl.angular_acceleration, pl.jerk,
                   pl.angular_jerk)  # fmt: skip
        names = SLIDER_LIMITS + PLATFORM_LIMITS
        ratios = {k: float(top[i] / bounds_[i]) for i, k in enumerate(names)}
        worst = {k: int(at[i]) for i, k in enumerate(names)}
        values = {k: float(top[i]) for i, k in enumerate(names)}
        bounds = {k: float(bounds_[i]) for i, k in enumerate(names)}
        return _report(ik, ratios, worst, values, bounds)
    series: dict[str, tuple[Array, float]] = {
        "slider_velocity": (np.abs(qd).max(axis=1), sl.velocity),
        "slider_acceleration": (np.abs(qdd).max(axis=1), sl.acceleration),
        "slider_jerk": (np.abs(qddd).max(axis=1), sl.jerk),
        "slider_force": (np.abs(tau).max(axis=1), sl.force),
        "platform_velocity": (np.linalg.norm(twist[:, :3], axis=1), pl.velocity),
        "platform_angular_velocity": (np.linalg.norm(twist[:, 3:], axis=1), pl.angular_velocity),
        "platform_acceleration": (np.linalg.norm(accel[:, :3], axis=1), pl.acceleration),
        "platform_angular_acceleration": (
            np.linalg.norm(accel[:, 3:], axis=1),
            pl.angular_acceleration,
        ),
        "platform_jerk": (np.linalg.norm(jerk[:, :3], axis=1), pl.jerk),
        "platform_angular_jerk": (np.linalg.norm(jerk[:, 3:], axis=1), pl.angular_jerk),
    }
    ratios, worst, values, bounds = {}, {}, {}, {}
    for name, (v, bound) in series.items():
        k = int(np.argmax(v))
        ratios[name] = float(v[k] / bound)
        worst[name] = k
        values[name] = float(v[k])
        bounds[name] = float(bound)
    return _report(ik, ratios, worst, values, bounds)


def _report(
    ik: IKResult,
    ratios: dict[str, float],
    worst: dict[str, int],
    values: dict[str, float],
    bounds: dict[str, float],
) -> LimitReport:
    bad = np.flatnonzero(~ik.reachable)
    first = int(bad[0]) if bad.size else None
    reasons = tuple(ik.why(first)) if first is not None else ()
    return LimitReport(ratios, worst, values, bounds, first, reasons)
