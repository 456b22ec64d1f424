"""Typed errors of the CANopen master: each names the node and, where there is one, the
object, so a failed bring-up says which drive and what it answered."""

from __future__ import annotations

from control.errors import InvalidRequestError, PrrsError


class DrivesConfigError(InvalidRequestError):
    """A drive configuration (``DRIVES.toml``) that cannot configure the drives: names
    the field, the value and what was expected."""


class BringUpError(PrrsError):
    """A drive that cannot be brought up: missing, the wrong device, an SDO abort, no CSP,
    a fault. No drive is enabled after it."""

    code = "drive_bringup"


class BusRunError(PrrsError):
    """The cyclic exchange broke in a way a real bus would not: on the simulated clock a
    frame the devices sent did not arrive (a run failure naming the cycle, never retried)."""

    code = "drive_run_failed"
