"""The ``{ns}/cmd`` message as the drives take it, and when a braked drive re-enables.

A batch with ``"brake": true`` (the service's fault stop has ended) puts the drives on
their brakes; they stay there until a batch without it holds still where they stand."""

from __future__ import annotations

import numpy as np

from control.plant import DriveSamples
from service.protocol import decode

#: A braked drive re-enables on a hold setpoint within this distance of where it is [m].
REENABLE_TOLERANCE = 1e-3


def parse_setpoints(payload: bytes) -> tuple[DriveSamples, bool]:
    """A ``{ns}/cmd`` message as drive samples and its brake flag; KeyError, TypeError or
    ValueError if bad."""
    msg = decode(payload)
    rows = msg["samples"]
    cols = {k: np.asarray([r[k] for r in rows], dtype=float) for k in ("q", "qd", "qdd", "tau_ff")}
    t = np.asarray([r["t"] for r in rows], dtype=float)
    return DriveSamples(t=t, **cols), msg.get("brake") is True
