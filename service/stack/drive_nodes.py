"""Which drive node a stack starts beside the service: ``prrs sim`` (the MuJoCo plant as
simulated drives) or ``prrs canopen --simulate`` (the CiA 402 master over CANopen with
simulated CiA 402 drives, driving the same plant)."""

from __future__ import annotations

import math

#: ``--drives`` on ``prrs demo`` and ``prrs run``, ``drives=`` on the stack.
DRIVES = ("sim", "canopen")


def drive_node_argv(drives: str, drives_config: str | None = None) -> list[str]:
    """The ``prrs`` command and flags of the drive node ``drives`` (one of
    :data:`DRIVES`); ``drives_config``: a DRIVES.toml for ``canopen``."""
    if drives == "sim":
        if drives_config is not None:
            raise ValueError("drives_config is for drives='canopen'")
        return ["sim"]
    if drives == "canopen":
        config = [] if drives_config is None else ["--drives-config", str(drives_config)]
        return ["canopen", "--simulate", *config]
    raise ValueError(f"drives: {drives!r}, expected one of {DRIVES}")


def snapped(t: float, period: float) -> float:
    """``t`` [s] on the drives' cycle grid: the first SYNC instant at or after it (a
    runner's instants, so that the drives can stop exactly there)."""
    return round(math.ceil(round(t, 9) / period - 1e-6) * period, 9)
