"""How a motion ended, told from the feedback, not from the commanded timeline.

A motion whose commanded timeline has ended is *settling*; it is ``motion_finished``
only once the measured sliders are within the goal tolerance of its final setpoint and at
rest, within the goal time (ros2 JointTrajectoryController's goal tolerances, PI's
on-target state). Otherwise it is ``motion_failed`` with code ``goal_tolerance`` and the
service faults. The detail of either says how far off the robot is: ``slider_error``
(largest |q − q_final|), and ``position_error`` / ``angle_error`` of the forward
kinematics of the measured sliders against the target pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from control.errors import PrrsError
from control.kinematics import forward_kinematics
from control.robot import Robot
from control.screws import log_so3

Array = NDArray[np.float64]

#: (event, motion id, detail) for the node to emit.
Outcome = tuple[str, str, dict[str, Any]]


@dataclass(frozen=True)
class GoalTolerance:
    position: float = 50e-6  # [m] on every slider
    velocity: float = 5e-3  # [m/s] on every slider: "at rest"
    time: float = 0.5  # [s] after the commanded end


@dataclass
class _Settling:
    motion_id: str
    q_final: Array  # (6,)
    target: tuple[Array, Array]  # platform position (3,), rotation (3, 3)
    commanded_end: float
    duration: float


@dataclass
class GoalMonitor:
    """Settling motions and each motion's largest following error (see the module)."""

    robot: Robot
    tolerance: GoalTolerance = field(default_factory=GoalTolerance)
    _settling: list[_Settling] = field(default_factory=list)
    _following: dict[str, float] = field(default_factory=dict)

    def note_following(self, motion_id: str | None, error: float) -> None:
        """The following error [m] seen while ``motion_id`` was commanded (or settling)."""
        mid = motion_id or (self._settling[-1].motion_id if self._settling else None)
        if mid is not None:
            self._following[mid] = max(self._following.get(mid, 0.0), error)

    def max_following(self, motion_id: str) -> float:
        return self._following.get(motion_id, 0.0)

    @property
    def settling(self) -> list[str]:
        return [s.motion_id for s in self._settling]

    def settle(
        self,
        motion_id: str,
        q_final: Array,
        target: tuple[Array, Array],
        end: float,
        duration: float,
    ) -> None:
        """The commanded timeline of ``motion_id`` ended at ``end``: watch it arrive."""
        self._settling.append(_Settling(motion_id, q_final, target, end, duration))

    def check(self, now: float, q: Array, qd: Array) -> list[Outcome]:
        """Feedback (q, q̇) at ``now``: the settling motions it decides."""
        out: list[Outcome] = []
        for s in list(self._settling):
            if self._on_target(s, q, qd):
                out.append(self._end(s, "motion_finished", now, q))
            elif now > s.commanded_end + self.tolerance.time:
                detail = {"code": "goal_tolerance", "message": self._miss(s, q, qd)}
                out.append(self._end(s, "motion_failed", now, q, **detail))
        return out

    def resolve(
        self, now: float, q: Array | None, qd: Array | None, *, event: str, **why: Any
    ) -> list[Outcome]:
        """Something new takes over (a motion, a stop, a fault): each settling motion ends
        finished if it is on target now (``q``, ``q̇``; None: never), else with ``event``
        (``motion_replaced`` for a new motion or a stop, ``motion_failed`` for a fault),
        whose detail ``why`` adds to."""
        out: list[Outcome] = []
        for s in list(self._settling):
            if q is not None and qd is not None and self._on_target(s, q, qd):
                out.append(self._end(s, "motion_finished", now, q))
            else:
                out.append(self._end(s, event, now, q, **why))
        return out

    def forget(self, motion_id: str) -> None:
        """A motion replaced before its commanded end: nothing more to tell of it."""
        self._following.pop(motion_id, None)

    def _on_target(self, s: _Settling, q: Array, qd: Array) -> bool:
        tol = self.tolerance
        return bool(
            np.abs(q - s.q_final).max() <= tol.position and np.abs(qd).max() <= tol.velocity
        )

    def _miss(self, s: _Settling, q: Array, qd: Array) -> str:
        e, v = np.abs(q - s.q_final), np.abs(qd)
        i = int(np.argmax(e))
        return (
            f"not on target {self.tolerance.time:g} s after the commanded end: slider {i + 1} "
            f"{e[i] * 1e6:.1f} µm off (tolerance {self.tolerance.position * 1e6:.1f} µm), "
            f"speed up to {v.max() * 1e3:.2f} mm/s (at rest: {self.tolerance.velocity * 1e3:.2f})"
        )

    def _end(self, s: _Settling, event: str, now: float, q: Array | None, **extra: Any) -> Outcome:
        self._settling.remove(s)
        detail: dict[str, Any] = {
            "duration": s.duration,
            "settle_time": max(0.0, now - s.commanded_end),
            "max_following_error": self._following.pop(s.motion_id, 0.0),
            **extra,
        }
        if q is not None:
            detail["slider_error"] = float(np.abs(q - s.q_final).max())
            try:
                fk = forward_kinematics(self.robot, q, s.target)
                detail["position_error"] = float(np.linalg.norm(fk.position - s.target[0]))
                detail["angle_error"] = float(np.linalg.norm(log_so3(fk.rotation @ s.target[1].T)))
            except PrrsError:
                detail["position_error"] = detail["angle_error"] = None
        return event, s.motion_id, detail
