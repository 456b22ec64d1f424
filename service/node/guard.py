"""The last-line guard: every outgoing slider setpoint is checked against the robot's
limits and against its predecessor, independently of the planner that made it.

A planner bug, a splice in the wrong place or a corrupted trajectory must not reach the
drives. The guard knows only the robot's slider limits and the sample period: each sample
must be finite, inside the stroke, within speed, acceleration and force limits, and
continuous with the previous sample: |Δq̇| ≤ a_max·dt, |Δq̈| ≤ j_max·dt, and the position
and speed steps must agree with the trapezoidal integral of the speeds and accelerations,
|Δq − ½(q̇⁻ + q̇)dt| ≤ j_max dt³/6 and |Δq̇ − ½(q̈⁻ + q̈)dt| ≤ j_max dt²/2 (a jerk-limited
setpoint is piecewise cubic, whose trapezoid error is j dt³/12; twice that is allowed).
A position jump at rest is caught by the first even when it is under v_max·dt.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from control.robot import Robot
from service.node.timeline import Samples

Array = NDArray[np.float64]

#: Relative slack on every bound: ruckig keeps limits to 1e-12, QP-made paths to ~1e-7.
SLACK = 1e-6


class Guard:
    """Checks setpoints in the order they are sent; remembers the last one sent."""

    def __init__(self, robot: Robot, dt: float) -> None:
        self.robot, self.dt = robot, dt
        self.last: tuple[Array, Array, Array] | None = None

    def check(self, run: Samples) -> str | None:
        """None when every sample of ``run`` is acceptable, else what is wrong (first one)."""
        sl, lo, hi = self.robot.limits.slider, self.robot.stroke[:, 0], self.robot.stroke[:, 1]
        k = 1.0 + SLACK
        arrays = (run.q, run.qd, run.qdd, run.tau_ff)
        if not all(np.isfinite(a).all() for a in arrays):
            return "a setpoint is not finite"
        checks = [
            ((run.q < lo) | (run.q > hi), "slider outside its stroke"),
            (np.abs(run.qd) > sl.velocity * k, "slider speed over its limit"),
            (np.abs(run.qdd) > sl.acceleration * k, "slider acceleration over its limit"),
            (np.abs(run.tau_ff) > sl.force * k, "feedforward force over its limit"),
        ]
        if self.last is not None:
            q = np.vstack([self.last[0], run.q])
            qd = np.vstack([self.last[1], run.qd])
            qdd = np.vstack([self.last[2], run.qdd])
        else:
            q, qd, qdd = run.q, run.qd, run.qdd
        dt, j = self.dt, sl.jerk
        dq, dqd = np.diff(q, axis=0), np.diff(qd, axis=0)
        q_step = np.abs(dq - 0.5 * (qd[1:] + qd[:-1]) * dt)
        qd_step = np.abs(dqd - 0.5 * (qdd[1:] + qdd[:-1]) * dt)
        jump = [
            (q_step > j * dt**3 / 6 + 1e-9, "position jump"),
            (qd_step > j * dt**2 / 2 + 1e-9, "speed jump"),
            (np.abs(dqd) > sl.acceleration * dt * k + 1e-12, "speed jump"),
            (np.abs(np.diff(qdd, axis=0)) > j * dt * k + 1e-9, "acceleration jump"),
        ]
        for bad, what in checks + jump:
            if bad.any():
                i, j = (int(x) for x in np.unravel_index(int(np.argmax(bad)), bad.shape))
                return f"{what} at slider {j + 1} (sample t = {self._time(run, i, bad):.3f} s)"
        self.last = (run.q[-1], run.qd[-1], run.qdd[-1])
        return None

    def _time(self, run: Samples, i: int, bad: NDArray[np.bool_]) -> float:
        # Jump checks index the pairs (previous, current): pair i ends at run sample i or i-1.
        if len(bad) == len(run.t):
            return float(run.t[i])
        return float(run.t[i + 1 if self.last is None else i])

    def rewind(self, last: tuple[Array, Array, Array] | None) -> None:
        """Continue from an earlier sent setpoint (q, q̇, q̈): a splice replaced the rest."""
        self.last = last

    def accept_anyway(self, run: Samples) -> None:
        """Remember ``run`` as sent even though it failed (a fault stop is sent regardless)."""
        self.last = (run.q[-1], run.qd[-1], run.qdd[-1])
