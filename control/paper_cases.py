"""The paper's two simulation cases (Liu, Zhao, Cai 2008, §3.4), placed on a robot.

1. A Y sweep from −150 mm to +150 mm at home height, from rest at a constant 0.2 m/s²
   (√(2·0.3/0.2) = 1.732 s; it ends at 0.346 m/s).
2. A 200 mm lift along +Z from 100 mm below home, from rest at 0.2 m/s² (1.414 s).

The paper gives the sweep at Z = −200 mm and the lift from Z = +200 mm. Those cannot be
heights from one origin: 400 mm apart, they are more than a platform on 320 mm rods
travels in Z (the default robot reaches 125 mm below its home and 148 mm above), so both
cases are placed relative to this robot's home pose instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from control.errors import InvalidRequestError
from control.robot import Robot

Array = NDArray[np.float64]

ACCELERATION = 0.2  # [m/s²]
CASES = {1: ("Y sweep −150 → +150 mm", 1, -0.15, 0.30), 2: ("Z lift 200 mm", 2, -0.10, 0.20)}


@dataclass(frozen=True, eq=False)
class SampledMotion:
    """Platform motion sampled in time (base frame, SI)."""

    name: str
    t: Array  # (N,) [s]
    position: Array  # (N, 3) [m]
    rotation: Array  # (N, 3, 3)
    twist: Array  # (N, 6) [v; ω]
    accel: Array  # (N, 6) [v̇; ω̇]


def paper_case(robot: Robot, case: int, dt: float = 1e-3) -> SampledMotion:
    """Case 1 or 2 sampled every ``dt`` seconds from t = 0 to the end of the travel."""
    if case not in CASES:
        raise InvalidRequestError(f"paper case: got {case!r}; expected 1 or 2")
    name, axis, start, travel = CASES[case]
    duration = float(np.sqrt(2.0 * travel / ACCELERATION))
    t = np.arange(0.0, duration + 1e-12, dt)
    n = len(t)
    position = np.tile(np.asarray(robot.home.position, dtype=float), (n, 1))
    position[:, axis] += start + 0.5 * ACCELERATION * t**2
    twist, accel = np.zeros((n, 6)), np.zeros((n, 6))
    twist[:, axis] = ACCELERATION * t
    accel[:, axis] = ACCELERATION
    rotation = np.broadcast_to(robot.home.rotation, (n, 3, 3))
    return SampledMotion(name, t, position, rotation, twist, accel)
