"""Smooth analytic platform motions with exact twist and acceleration, for the tests.

:func:`sinusoidal`: position home + Σ sinusoids, orientation R(t) = Rx(a)·Ry(b)·Rz(c)·
R_home (axes fixed in the base, applied in that order), so ω and ω̇ follow in closed form
from the angle rates. :func:`quintic`: one rest-to-rest move along a fixed screw.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from control.robot import Robot
from control.screws import exp_so3, rotation_about_axis

E = np.eye(3)


@dataclass(frozen=True)
class Motion:
    t: np.ndarray  # (N,)
    position: np.ndarray  # (N, 3)
    rotation: np.ndarray  # (N, 3, 3)
    twist: np.ndarray  # (N, 6) [v; ω], base frame
    accel: np.ndarray  # (N, 6) [v̇; ω̇]

    def __getitem__(self, k: slice) -> Motion:
        return Motion(self.t[k], self.position[k], self.rotation[k], self.twist[k], self.accel[k])

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(position, rotation, twist, accel), the arguments of ``slider_commands``."""
        return self.position, self.rotation, self.twist, self.accel


def sinusoidal(
    robot: Robot,
    t: np.ndarray,
    seed: int = 0,
    amp: float = 0.02,
    ang: float = 0.05,
    freq: tuple[float, float] = (0.5, 2.0),
) -> Motion:
    """Six independent sinusoids (random amplitude, frequency, phase) around home."""
    rng = np.random.default_rng(seed)
    A = rng.uniform(0.3, 1.0, 6) * np.array([amp, amp, amp, ang, ang, ang])
    w = 2 * np.pi * rng.uniform(*freq, 6)
    ph = rng.uniform(0, 2 * np.pi, 6)
    arg = np.outer(t, w) + ph
    x, xd, xdd = A * np.sin(arg), A * w * np.cos(arg), -A * w**2 * np.sin(arg)
    p = np.asarray(robot.home.position) + x[:, :3]
    (a, b, c), (ad, bd, cd), (add, bdd, cdd) = x[:, 3:].T, xd[:, 3:].T, xdd[:, 3:].T
    R1, R2, R3 = (rotation_about_axis(E[k], s) for k, s in enumerate((a, b, c)))
    R = R1 @ R2 @ R3 @ robot.home.rotation
    e2 = R1 @ E[1]  # the second axis after the first rotation (base frame)
    e3 = R1 @ R2 @ E[2]
    w1 = ad[:, None] * E[0]
    w12 = w1 + bd[:, None] * e2
    omega = w12 + cd[:, None] * e3
    alpha = (
        add[:, None] * E[0]
        + bdd[:, None] * e2
        + bd[:, None] * np.cross(w1, e2)
        + cdd[:, None] * e3
        + cd[:, None] * np.cross(w12, e3)
    )
    return Motion(
        t=t,
        position=p,
        rotation=R,
        twist=np.concatenate([xd[:, :3], omega], axis=1),
        accel=np.concatenate([xdd[:, :3], alpha], axis=1),
    )


def quintic(
    robot: Robot,
    t: np.ndarray,
    duration: float = 0.5,
    travel: float = 0.03,
    angle: float = np.radians(5),
) -> Motion:
    """Rest-to-rest quintic s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, τ = t / duration: ``travel`` [m]
    along each of x, y, z and a rotation vector of ``angle`` [rad] about each base axis,
    centred on home: p = home + (s − ½) d, R = exp((s − ½) φ) R_home, so the twist is
    ṡ [d; φ] and the acceleration s̈ [d; φ]. At rest at either end outside [0, duration]."""
    d, phi = np.full(3, travel), np.full(3, angle)
    screw = np.concatenate([d, phi])
    u = np.clip(t / duration, 0.0, 1.0)
    on = (t >= 0) & (t <= duration)
    s = u**3 * (10 - 15 * u + 6 * u**2)
    sd = on * 30 * u**2 * (1 - u) ** 2 / duration
    sdd = on * 60 * u * (1 - u) * (1 - 2 * u) / duration**2
    p = np.asarray(robot.home.position) + (s[:, None] - 0.5) * d
    R = exp_so3((s[:, None] - 0.5) * phi) @ robot.home.rotation
    return Motion(
        t=t, position=p, rotation=R, twist=sd[:, None] * screw, accel=sdd[:, None] * screw
    )


def central_difference(f, t: np.ndarray, h: float, order: int = 1) -> np.ndarray:
    """Fourth-order central difference of f(t) (array-valued, batch axis first)."""
    if order == 1:
        return (f(t - 2 * h) - 8 * f(t - h) + 8 * f(t + h) - f(t + 2 * h)) / (12 * h)
    return (-f(t - 2 * h) + 16 * f(t - h) - 30 * f(t) + 16 * f(t + h) - f(t + 2 * h)) / (12 * h * h)
