"""The service's ``{ns}/cmd`` as the drive cycle takes it: the 1 ms setpoints by time, and
the brake and its release as switches in force from a SYNC on.

A batch with ``"brake": true`` (the service's fault stop has ended) disables the drives
from the first SYNC at or after its first sample; a batch that starts at rest re-enables
them there, if they are disabled and it starts within ``REENABLE_TOLERANCE`` of where
they stand (as :mod:`service.drives.plant_drives` has it). Switches count by the
batch's own time, never by when it arrived, so on the simulated clock a run does the
same whatever the messages' timing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from control.plant import DriveSamples
from service.drives.cia402.cycle import CycleTiming, SetpointBuffer
from service.drives.plant_drives import REENABLE_TOLERANCE

Array = np.ndarray
#: Setpoints this close [m] are one position (the service's hold repeats it exactly).
STILL = 1e-9


@dataclass(frozen=True)
class Switch:
    """A brake (``hold`` None) or a hold that may release it, from the SYNC at or after
    ``t`` on."""

    t: float
    brake: bool
    hold: Array | None


class SetpointInbox:
    def __init__(self, timing: CycleTiming) -> None:
        self.timing = timing
        self.buffer = SetpointBuffer(timing.dt)
        self._switches: list[Switch] = []
        self.braked = False  # the service's brake is on

    def put(self, batch: DriveSamples, brake: bool) -> None:
        if not len(batch.t):
            return
        t0 = float(batch.t[0])
        # A batch supersedes what was sent for its time on (a reset's hold replaces the
        # braked batches already sent ahead): their switches too.
        self._switches = [s for s in self._switches if s.t < t0 - 1e-9]
        if brake:
            self._switches.append(Switch(t0, True, None))
        elif float(np.abs(batch.qd[0]).max()) == 0.0:
            # A batch that starts at rest where the drives stand releases the brake; what
            # follows in it (a move planned right after the reset) plays on from there.
            self._switches.append(Switch(t0, False, batch.q[0].copy()))
        self.buffer.put(batch.t, batch.q, batch.tau_ff)

    def setpoints(self, k: int) -> tuple[Array, Array] | None:
        """The target position [m] latched at SYNC k and the torque offset [N] held over
        the cycle after it, or None if the service's setpoints do not cover them yet."""
        row = self.buffer.get(self.timing.target_index(k))
        tau = self.buffer.get(self.timing.torque_index(k))
        if row is None or tau is None:
            return None
        return row[0], tau[1]

    def still(self, k: int, cycles: int) -> bool:
        """Whether the targets of SYNC k to k + ``cycles`` are all the same position
        (the service holds the robot still there), or none is buffered yet (before the
        service's first setpoints the cycle holds its targets): skipping those SYNCs
        moves nothing."""
        if self.buffer.covered_index < 0:
            return True
        first = self.buffer.get(self.timing.target_index(k))
        if first is None:
            return False
        for j in range(self.timing.target_index(k), self.timing.target_index(k + cycles) + 1):
            row = self.buffer.get(j)
            if row is None or float(np.abs(row[0] - first[0]).max()) > STILL:
                return False
        return True

    def done_with(self, k: int) -> None:
        """Forget the setpoints no cycle from k on needs."""
        self.buffer.drop_before(self.timing.torque_index(k))

    def switch(self, k: int, here: Array) -> bool | None:
        """What the service's switches say at SYNC k, the drives standing at ``here``:
        True brake, False release (re-enable), None no change."""
        t = self.timing.sync_time(k)
        due = [s for s in self._switches if s.t <= t + 1e-9]
        self._switches = [s for s in self._switches if s.t > t + 1e-9]
        change: bool | None = None
        for s in due:
            if s.brake and not self.braked:
                self.braked, change = True, True
            elif not s.brake and self.braked and s.hold is not None:
                if np.abs(s.hold - here).max() <= REENABLE_TOLERANCE:
                    self.braked, change = False, False
        return change
