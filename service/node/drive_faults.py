"""A drive's own fault as its feedback reports it (``drive_fault``: the CANopen master's
EMCY, statusword fault bit or supervision), as the service's ``fault`` event carries it.

The drive node sends ``drive_fault`` once, in the frame where it found the fault:
``{"kind", "slider", "node", "error_code", "error_register", "emcy", "t"}``; ``kind``
is ``drive_fault`` (EMCY or the fault bit, ``error_code`` being 0x603F) or one of the
master's: ``tpdo_lost``, ``heartbeat_lost``, ``sync_late``, ``underrun``, ``bus_off``,
``error_passive``.
"""

from __future__ import annotations

from typing import Any

#: The fault code the service latches for every kind of drive fault.
CODE = "drive_fault"


def drive_fault_of(msg: dict[str, Any]) -> tuple[str, dict[str, Any]] | None:
    """(message, detail) of the drive fault a feedback message reports, or None. The
    detail is ``{"drive_fault": {...}}`` as the drives sent it (plain JSON values)."""
    df = msg.get("drive_fault")
    if not isinstance(df, dict):
        return None
    kind = str(df.get("kind", "drive_fault"))
    slider, node = df.get("slider"), df.get("node")
    where = "the bus" if node is None else f"slider {slider} (node {node})"
    if kind == "drive_fault":
        code = df.get("error_code")
        code_text = f"0x{code:04X}" if isinstance(code, int) else repr(code)
        how = " by EMCY" if df.get("emcy") else ""
        message = f"drive fault on {where}: error code {code_text}{how}"
    else:
        message = f"{kind.replace('_', ' ')} on {where}"
    return message, {"drive_fault": df}
