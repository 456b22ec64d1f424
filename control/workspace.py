"""Workspace queries a hexapod user expects: reachable or why not, how far along a direction,
the working volume the default layout is designed for, and slices (the pictures are drawn
by ``prrs workspace --png``).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from control.errors import InvalidRequestError
from control.kinematics import IKResult, explain, inverse_kinematics, jacobian_condition
from control.pose import matrix_from_rpy
from control.robot import Robot
from control.screws import exp_so3

Array = NDArray[np.float64]


def working_volume(
    robot: Robot,
    *,
    box: float = 0.03,
    angle: float = np.radians(5.0),
    sweep: float = 0.15,
    lift: float = 0.10,
    steps: int = 5,
) -> Array:
    """Grid ``(N, 6)`` of poses [x, y, z, r, p, y] the robot is designed to serve well.

    The union of the paper's Y sweep (±``sweep`` along Y at home height), a Z lift of
    2·``lift`` through home (the paper's 200 mm case) and a ±``box`` / ±``angle`` volume
    around home (every combination of grid values on all six axes).
    """
    home = np.array([*robot.home.position, *robot.home.rpy])
    lines = []
    for axis, half in ((1, sweep), (2, lift)):
        for s in np.linspace(-half, half, 4 * steps + 1):
            x = home.copy()
            x[axis] += s
            lines.append(x)
    g = np.linspace(-1.0, 1.0, steps)
    cube = np.array(list(itertools.product(g, g, g)))
    rot = np.array(list(itertools.product([-1.0, 0.0, 1.0], repeat=3)))
    vol = np.concatenate(
        [np.repeat(cube * box, len(rot), axis=0), np.tile(rot * angle, (len(cube), 1))], axis=1
    )
    return np.concatenate([np.array(lines), vol + home])


def reachability(robot: Robot, poses: ArrayLike) -> IKResult:
    """Complete inverse kinematics of ``(N, 6)`` poses; ``.reachable`` and ``.why(n)`` answer."""
    x = np.atleast_2d(np.asarray(poses, dtype=float))
    if x.ndim != 2 or x.shape[1] != 6:
        raise InvalidRequestError(f"poses: expected shape (N, 6), got {x.shape}")
    return inverse_kinematics(robot, x[:, :3], matrix_from_rpy(x[:, 3:]))


@dataclass(frozen=True)
class Travel:
    """How far the platform can go from a pose along a direction (PI's ``TRA?``)."""

    distance: float  # along the unit direction: [m] for translation, [rad] for rotation
    limiting_chain: int | None  # None when the search bound was reached first
    reason: str


def travel_range(
    robot: Robot,
    position: ArrayLike,
    rotation: ArrayLike,
    direction: ArrayLike,
    *,
    max_distance: float = 1.0,
    samples: int = 400,
    tol: float = 1e-7,
) -> Travel:
    """Largest s ≥ 0 such that every pose from s' = 0 to s keeps the robot reachable.

    ``direction`` is a 6-vector [d_v; d_ω] in the base frame, normalised to unit length;
    the pose at s is (p + s·d_v, exp(s·d_ω)·R): a straight line and a geodesic rotation.
    The line is sampled densely first (so a gap in the workspace is not jumped over), then
    the first failure is bracketed by bisection to ``tol``.
    """
    d = np.asarray(direction, dtype=float).reshape(6)
    norm = float(np.linalg.norm(d))
    if not np.isfinite(norm) or norm == 0.0:
        raise InvalidRequestError(f"direction: expected a non-zero finite 6-vector, got {d}")
    d = d / norm
    p0 = np.asarray(position, dtype=float).reshape(3)
    R0 = np.asarray(rotation, dtype=float).reshape(3, 3)

    def ik_at(s: Array) -> IKResult:
        return inverse_kinematics(robot, p0 + s[:, None] * d[:3], exp_so3(s[:, None] * d[3:]) @ R0)

    start = ik_at(np.zeros(1))
    if not start.reachable[0]:
        raise InvalidRequestError("start pose is not reachable: " + "; ".join(start.why(0)))
    s = np.linspace(0.0, max_distance, samples + 1)
    ok = ik_at(s).reachable
    if ok.all():
        return Travel(max_distance, None, "search bound reached")
    hi_i = int(np.argmin(ok))
    lo, hi = float(s[hi_i - 1]), float(s[hi_i])
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ik_at(np.array([mid])).reachable[0] else (lo, mid)
    fail = ik_at(np.array([hi]))
    flags = fail.full_status[0]
    chain = int(np.argmax(flags != 0))
    return Travel(lo, chain, f"chain {chain}: {explain(int(flags[chain]))}")


_AXES = {"x": 0, "y": 1, "z": 2}


def slice_grid(
    robot: Robot,
    plane: str = "xy",
    *,
    extent: tuple[tuple[float, float], tuple[float, float]] = ((-0.6, 0.6), (-0.25, 0.25)),
    n: int = 161,
) -> tuple[Array, Array, Array]:
    """Condition number over a plane through home (home orientation).

    ``plane`` names the two varied axes ("xy", "yz" or "xz"); ``extent`` their ranges
    relative to home [m]. Returns (u (n,), v (n,), condition (n, n) indexed [iv, iu], NaN
    where unreachable), u and v in base coordinates.
    """
    iu, iv = _AXES[plane[0]], _AXES[plane[1]]
    home = np.array(robot.home.position)
    u = home[iu] + np.linspace(*extent[0], n)
    v = home[iv] + np.linspace(*extent[1], n)
    U, V = np.meshgrid(u, v)
    P = np.tile(home, (U.size, 1))
    P[:, iu], P[:, iv] = U.ravel(), V.ravel()
    R = np.broadcast_to(robot.home.rotation, (len(P), 3, 3))
    res = inverse_kinematics(robot, P, R)
    ok = res.reachable
    cond = np.full(len(P), np.nan)
    cond[ok] = jacobian_condition(res.jacobian[ok], robot.characteristic_length)
    return u, v, cond.reshape(n, n)
