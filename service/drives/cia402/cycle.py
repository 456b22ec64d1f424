"""The timing of a cyclic synchronous position (CSP) cycle, and the service's 1 ms
setpoints as the cycle takes them.

SYNC k is at ``t_k = k · period``. A target the drive latches at SYNC j is interpolated
by the drive over the cycle that follows, so it is reached at ``t_{j+1}``: the target
sent for SYNC j is the service's position at ``t_j + lead`` (``lead`` one cycle by
default), and the torque offset held over that cycle is the service's feedforward at
the cycle's middle. The feedback a drive sends at SYNC k is stamped ``t_k``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class CycleTiming:
    """SYNC period and lead, both whole multiples of the setpoint period ``dt`` [s]."""

    period: float = 4e-3
    lead_cycles: int = 1
    dt: float = 1e-3

    def __post_init__(self) -> None:
        n = self.period / self.dt
        if not (self.period > 0 and abs(n - round(n)) < 1e-9 and round(n) >= 1):
            raise ValueError(f"cycle period {self.period!r} s is not a whole number of {self.dt} s")
        if self.lead_cycles < 0:
            raise ValueError(f"lead_cycles {self.lead_cycles!r}: expected ≥ 0")

    @property
    def steps(self) -> int:
        """Setpoint periods per cycle (the drives' interpolation steps)."""
        return round(self.period / self.dt)

    def sync_time(self, k: int) -> float:
        return k * self.steps * self.dt

    def target_index(self, k: int) -> int:
        """The setpoint index (``t / dt``) of the position latched at SYNC k."""
        return (k + self.lead_cycles) * self.steps

    def torque_index(self, k: int) -> int:
        """The setpoint index of the feedforward held over the cycle after SYNC k: the
        middle of the interpolation that ends at the target (rounded down)."""
        return self.target_index(k) - (self.steps + 1) // 2

    def cycle_at_or_before(self, t: float) -> int:
        """The last SYNC at or before ``t`` (a runner's instants snap to this grid)."""
        return math.floor(t / self.period + 1e-9)


class SetpointBuffer:
    """The service's setpoints by their 1 ms index; a batch supersedes the buffer from
    its first sample on (as the service's stop or retarget does)."""

    def __init__(self, dt: float = 1e-3) -> None:
        self.dt = dt
        self._rows: dict[int, tuple[Array, Array]] = {}  # index → (q, tau_ff)
        self._last = -1  # highest index held

    def put(self, t: Array, q: Array, tau_ff: Array) -> None:
        if len(t) == 0:
            return
        first = round(float(t[0]) / self.dt)
        for i in range(first, self._last + 1):
            self._rows.pop(i, None)
        for j in range(len(t)):
            self._rows[round(float(t[j]) / self.dt)] = (q[j], tau_ff[j])
        self._last = round(float(t[-1]) / self.dt)

    @property
    def covered_index(self) -> int:
        """The highest setpoint index held (−1 with none)."""
        return self._last

    def get(self, index: int) -> tuple[Array, Array] | None:
        return self._rows.get(index)

    def drop_before(self, index: int) -> None:
        for i in [i for i in self._rows if i < index]:
            del self._rows[i]


def velocity_from_positions(q_prev: Array, q: Array, period: float) -> Array:
    """q̇ [m/s] of a drive that reports no velocity: the difference of two position
    samples one cycle apart (a backward difference, half a cycle late)."""
    return (q - q_prev) / period
