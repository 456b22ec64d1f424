"""Which drive node a stack starts beside the service: ``prrs sim`` (the MuJoCo plant as
simulated drives) or ``prrs canopen --simulate`` (the CiA 402 master over CANopen with
simulated CiA 402 drives, driving the same plant)."""

from __future__ import annotations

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
