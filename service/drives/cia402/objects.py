"""CiA 402 and CiA 301 object indices the master and the simulated drives use, and the
scaling between SI slider values and a drive's integers.

Counts exist only here and in the drive configuration: the rest of prrs speaks metres,
metres per second and newtons.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# CiA 301 communication objects
DEVICE_TYPE = 0x1000
ERROR_REGISTER = 0x1001
SYNC_COB_ID = 0x1005
SYNC_PERIOD = 0x1006  # communication cycle period [µs]
SYNC_WINDOW = 0x1007  # [µs]
CONSUMER_HEARTBEAT = 0x1016
PRODUCER_HEARTBEAT = 0x1017  # [ms]
IDENTITY = 0x1018  # sub 1 vendor, 2 product, 3 revision, 4 serial
SYNC_COUNTER_OVERFLOW = 0x1019
RPDO_COMM = 0x1400  # + n for RPDO n+1
RPDO_MAP = 0x1600
TPDO_COMM = 0x1800
TPDO_MAP = 0x1A00

# CiA 402 drive objects
ERROR_CODE = 0x603F
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
ABORT_CONNECTION = 0x6007  # reaction to a lost master heartbeat
QUICK_STOP_OPTION = 0x605A
DISABLE_OPERATION_OPTION = 0x605C
MODES = 0x6060
MODES_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
FOLLOWING_ERROR_WINDOW = 0x6065  # [counts]
FOLLOWING_ERROR_TIMEOUT = 0x6066  # [ms]
VELOCITY_ACTUAL = 0x606C  # [counts/s]
MAX_TORQUE = 0x6072  # per mille of rated torque
RATED_TORQUE = 0x6076  # [mN m]
TARGET_POSITION = 0x607A
SOFTWARE_POSITION_LIMIT = 0x607D  # sub 1 min, 2 max [counts]
VELOCITY_OFFSET = 0x60B1  # [counts/s]
TORQUE_OFFSET = 0x60B2  # per mille of rated torque
INTERPOLATION_PERIOD = 0x60C2  # sub 1 value, sub 2 index: period = value · 10^index s
FOLLOWING_ERROR_ACTUAL = 0x60F4  # [counts]
SUPPORTED_MODES = 0x6502  # bit 7: cyclic synchronous position

#: Modes of operation (0x6060).
MODE_CSP = 8
#: 0x6502 bit of cyclic synchronous position.
SUPPORTS_CSP = 1 << 7
#: 0x1000 low word of a CiA 402 drive.
PROFILE_402 = 402

#: The byte size of each object a PDO may map here (type as its signed-ness and width).
PDO_OBJECTS: dict[int, tuple[bool, int]] = {
    CONTROLWORD: (False, 16),
    STATUSWORD: (False, 16),
    TARGET_POSITION: (True, 32),
    POSITION_ACTUAL: (True, 32),
    TORQUE_OFFSET: (True, 16),
    VELOCITY_OFFSET: (True, 32),
    VELOCITY_ACTUAL: (True, 32),
    FOLLOWING_ERROR_ACTUAL: (True, 32),
}

#: Emergency error codes (0x603F and EMCY) the simulated drives raise.
ERR_FOLLOWING = 0x8611
ERR_HEARTBEAT = 0x8130
ERR_GENERIC = 0x1000


def interpolation_period_record(period: float) -> tuple[int, int]:
    """0x60C2 as (value, index) with period = value · 10^index s, the largest index that
    makes value a whole number (4 ms → (4, -3), not (40, -4))."""
    for index in range(0, -7, -1):
        value = period / 10.0**index
        if abs(value - round(value)) < 1e-6 and 1 <= round(value) <= 255:
            return round(value), index
    raise ValueError(f"interpolation period {period!r} s has no 0x60C2 record")


def interpolation_period(value: int, index: int) -> float:
    """The period [s] a 0x60C2 record means."""
    return value * 10.0**index


@dataclass(frozen=True)
class Scaling:
    """One slider's drive: SI slider coordinate q [m] ↔ position counts, force [N] ↔ per
    mille of rated torque. ``counts = sign · (q − offset) · counts_per_metre``, so an
    absolute encoder reads the slider coordinate wherever the drive powers up."""

    counts_per_metre: float
    sign: int  # +1 or -1: the drive's positive direction along the slider's +q
    offset: float  # [m], the slider coordinate at zero counts
    rated_force: float  # [N], the force at rated torque on this slider

    def counts(self, q: float) -> int:
        return round(self.sign * (q - self.offset) * self.counts_per_metre)

    def metres(self, counts: int) -> float:
        return self.sign * counts / self.counts_per_metre + self.offset

    def counts_per_second(self, qd: float) -> int:
        return round(self.sign * qd * self.counts_per_metre)

    def metres_per_second(self, counts_per_s: float) -> float:
        return self.sign * counts_per_s / self.counts_per_metre

    def per_mille(self, force: float) -> int:
        """A force on the slider as a torque per mille of rated (int16, saturated)."""
        v = round(self.sign * force / self.rated_force * 1000.0)
        return max(-32768, min(32767, v))

    def newtons(self, per_mille: int) -> float:
        return self.sign * per_mille * self.rated_force / 1000.0

    def limits_counts(self, q_min: float, q_max: float) -> tuple[int, int]:
        """0x607D (min, max) in counts for a stroke [q_min, q_max] m."""
        a, b = self.counts(q_min), self.counts(q_max)
        return min(a, b), max(a, b)


def rated_force(rated_torque: float, screw_lead: float, efficiency: float) -> float:
    """The slider force [N] of a motor at rated torque [N m] on a screw of ``screw_lead``
    [m per turn] with ``efficiency``: F = 2π η T / lead."""
    return 2.0 * math.pi * efficiency * rated_torque / screw_lead
