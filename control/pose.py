"""Platform poses and the fixed-axis roll-pitch-yaw convention.

A pose is the platform frame in the base frame: position [m] and rotation
R = Rz(yaw)·Ry(pitch)·Rx(roll) (fixed axes X, Y, Z, in that order). Batches of poses are
``(N, 6)`` arrays ``[x, y, z, roll, pitch, yaw]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from control.errors import InvalidRequestError, describe, json_object, number_in_range

Array = NDArray[np.float64]

#: What a pose (or a frame offset, or a displacement) may hold, per element [m]: far
#: beyond any robot this controls, near enough that no arithmetic on it overflows.
POSITION_RANGE = (-10.0, 10.0)
#: Roll, pitch and yaw [rad]: one turn either way.
ANGLE_RANGE = (-2 * math.pi, 2 * math.pi)


def matrix_from_rpy(rpy: ArrayLike) -> Array:
    """Rotation matrices ``(..., 3, 3)`` from fixed-axis roll, pitch, yaw ``(..., 3)`` [rad].

    .. math:: R = R_z(\\psi) R_y(\\theta) R_x(\\phi)

    (Craig, *Introduction to Robotics*, 3rd ed., eq. 2.64: X-Y-Z fixed angles.)
    """
    a = np.asarray(rpy, dtype=float)
    cr, sr = np.cos(a[..., 0]), np.sin(a[..., 0])
    cp, sp = np.cos(a[..., 1]), np.sin(a[..., 1])
    cy, sy = np.cos(a[..., 2]), np.sin(a[..., 2])
    R = np.empty((*a.shape[:-1], 3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def rpy_from_matrix(R: ArrayLike) -> Array:
    """Fixed-axis roll, pitch, yaw ``(..., 3)`` of rotation matrices ``(..., 3, 3)``.

    Inverse of :func:`matrix_from_rpy` for |pitch| < π/2 (Craig eq. 2.66). At pitch = ±π/2
    only roll − yaw (or roll + yaw) is defined; yaw is then set to 0.
    """
    M = np.asarray(R, dtype=float)
    pitch = np.arctan2(-M[..., 2, 0], np.hypot(M[..., 0, 0], M[..., 1, 0]))
    # Away from gimbal lock use the textbook formulas; at lock fall back to yaw = 0.
    lock = np.hypot(M[..., 0, 0], M[..., 1, 0]) < 1e-12
    yaw = np.where(lock, 0.0, np.arctan2(M[..., 1, 0], M[..., 0, 0]))
    roll = np.where(
        lock,
        np.arctan2(np.sign(-M[..., 2, 0]) * M[..., 0, 1], M[..., 1, 1]),
        np.arctan2(M[..., 2, 1], M[..., 2, 2]),
    )
    return np.stack([roll, pitch, yaw], axis=-1)


@dataclass(frozen=True)
class Pose:
    """One platform pose: position [m] in the base frame, fixed-axis rpy [rad]."""

    position: tuple[float, float, float]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def from_array(cls, x: ArrayLike) -> Pose:
        a = np.asarray(x, dtype=float).reshape(6)
        return cls((float(a[0]), float(a[1]), float(a[2])), (float(a[3]), float(a[4]), float(a[5])))

    @classmethod
    def from_dict(cls, d: Any, where: str = "pose") -> Pose:
        """A pose from the protocol's ``{"position": [3], "rpy": [3]}`` (SI units; ``rpy``
        defaults to zeros).

        Raises :class:`InvalidRequestError` whatever ``d`` is, with ``details["field"]``
        naming the wrong field: ``where`` itself, ``where.position``, ``where.rpy`` or the
        first unknown field. Positions lie in :data:`POSITION_RANGE`, angles in
        :data:`ANGLE_RANGE` (``details["range"]`` says which).
        """
        d = json_object(d, where, ("position", "rpy"), "an object with position and rpy")
        if "position" not in d:
            raise InvalidRequestError(f"{where}.position: missing", field=f"{where}.position")
        vals = [
            *_vector3(d["position"], f"{where}.position", POSITION_RANGE, "m"),
            *_vector3(d.get("rpy", [0.0, 0.0, 0.0]), f"{where}.rpy", ANGLE_RANGE, "rad"),
        ]
        return cls.from_array(vals)

    def to_dict(self) -> dict[str, list[float]]:
        return {"position": list(self.position), "rpy": list(self.rpy)}

    def as_array(self) -> Array:
        return np.array([*self.position, *self.rpy])

    @property
    def rotation(self) -> Array:
        return matrix_from_rpy(np.array(self.rpy))


def _vector3(v: Any, where: str, bounds: tuple[float, float], unit: str) -> list[float]:
    """Three JSON numbers within ``bounds`` (booleans are not numbers here), or a typed
    error naming ``where`` (and, in the message, which element is wrong)."""
    if not isinstance(v, list) or len(v) != 3:
        got = f"{len(v)} elements" if isinstance(v, list) else describe(v)
        raise InvalidRequestError(
            f"{where}: expected an array of 3 finite numbers, got {got}", field=where
        )
    return [number_in_range(e, *bounds, f"{where}[{i}]", unit=unit, field=where)
            for i, e in enumerate(v)]  # fmt: skip
