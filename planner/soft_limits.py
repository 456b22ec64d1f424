"""Soft limits: a box on the platform pose in base coordinates that every sample must keep.

The box is ``min`` ≤ [x, y, z, roll, pitch, yaw] ≤ ``max`` (SI: m, rad; roll, pitch, yaw
as in :mod:`control.pose`), measured on every control-period sample of a planned
trajectory after the inverse kinematics (the platform pose the sliders are commanded to),
whatever frames the request was written in. A sample outside it is a
:class:`~control.errors.LimitViolationError` naming the axis and the time; nothing is
rescaled or clipped. The service sets the box (``{ns}/config``) and hands it to the
planner inside the request (:attr:`planner.request.MotionRequest.soft_limits`), so motions
and checks alike are held to it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from control.errors import (
    InvalidRequestError,
    LimitViolationError,
    describe,
    json_object,
    number_in_range,
)
from control.pose import ANGLE_RANGE, POSITION_RANGE, rpy_from_matrix

Array = NDArray[np.float64]

AXES = ("x", "y", "z", "roll", "pitch", "yaw")
#: A sample counts as inside the box within this [m or rad] (rounding of the IK and rpy).
TOLERANCE = 1e-9


@dataclass(frozen=True)
class SoftLimits:
    """The box ``low`` ≤ pose ≤ ``high`` on [x, y, z, roll, pitch, yaw] [m, rad]."""

    low: tuple[float, ...]  # (6,) [m, m, m, rad, rad, rad]
    high: tuple[float, ...]  # (6,)

    def to_dict(self) -> dict[str, list[float]]:
        return {"min": list(self.low), "max": list(self.high)}

    @classmethod
    def from_value(cls, v: Any, where: str = "soft_limits") -> SoftLimits | None:
        """``null`` (no box) or ``{"min": [6], "max": [6]}`` with min ≤ max per axis; any
        other value is an :class:`InvalidRequestError` naming ``where``, ``where.min``,
        ``where.max``, ``where.min[i]`` or ``where.max[i]``. Positions lie in
        :data:`control.pose.POSITION_RANGE`, angles in :data:`control.pose.ANGLE_RANGE`."""
        if v is None:
            return None
        v = json_object(v, where, ("min", "max"), "null or an object with min and max")
        out: dict[str, tuple[float, ...]] = {}
        for side in ("min", "max"):
            f = f"{where}.{side}"
            if side not in v:
                raise InvalidRequestError(f"{f}: missing", field=f)
            x = v[side]
            if not isinstance(x, list) or len(x) != 6:
                raise InvalidRequestError(
                    f"{f}: expected 6 numbers [x, y, z, roll, pitch, yaw], got {describe(x)}",
                    field=f,
                )
            bounds = [(POSITION_RANGE, "m")] * 3 + [(ANGLE_RANGE, "rad")] * 3
            out[side] = tuple(
                number_in_range(e, *r, f"{f}[{i}] ({AXES[i]})", unit=u, field=f"{f}[{i}]")
                for i, (e, (r, u)) in enumerate(zip(x, bounds, strict=True))
            )
        for i, (lo, hi) in enumerate(zip(out["min"], out["max"], strict=True)):
            if lo > hi:
                raise InvalidRequestError(
                    f"{where}.min[{i}] ({AXES[i]}): {lo:g} is above max {hi:g}",
                    field=f"{where}.min[{i}]",
                    axis=AXES[i],
                )
        return cls(out["min"], out["max"])

    def outside(self, pose: Array) -> tuple[int, int, str] | None:
        """The first (sample, axis, "min" | "max") of poses (N, 6) outside the box, or None."""
        x = np.atleast_2d(np.asarray(pose, dtype=float))
        lo, hi = np.asarray(self.low), np.asarray(self.high)
        below, above = x < lo - TOLERANCE, x > hi + TOLERANCE
        bad = below | above
        if not bad.any():
            return None
        k = int(np.argmax(bad.any(axis=1)))
        axis = int(np.argmax(bad[k]))
        return k, axis, "min" if below[k, axis] else "max"

    def violation(
        self, t: Array, position: Array, rotation: Array, *, what: str = "the motion"
    ) -> LimitViolationError | None:
        """The error for the first sample of ``t`` (N,), ``position`` (N, 3), ``rotation``
        (N, 3, 3) outside the box, or None. ``details``: ``limit`` "soft_limits", ``axis``,
        ``side`` ("min" or "max"), ``time`` [s] from the motion's start, ``sample``,
        ``value`` and ``bound``."""
        x = np.concatenate([position, rpy_from_matrix(rotation)], axis=1)
        hit = self.outside(x)
        if hit is None:
            return None
        k, i, side = hit
        bound = self.low[i] if side == "min" else self.high[i]
        return LimitViolationError(
            f"{what} leaves the soft limits at t = {t[k]:.3f} s: {AXES[i]} = {x[k, i]:.6g} "
            f"{'below' if side == 'min' else 'above'} its {side} {bound:g}",
            limit="soft_limits",
            axis=AXES[i],
            side=side,
            time=float(t[k]),
            sample=k,
            value=float(x[k, i]),
            bound=float(bound),
        )


__all__ = ["AXES", "SoftLimits"]
