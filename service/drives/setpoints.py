"""The ``{ns}/cmd`` message as the drives take it, and when a braked drive re-enables."""

from __future__ import annotations

import json

import numpy as np

from control.plant import DriveSamples

#: A braked drive re-enables on a hold setpoint within this distance of where it is [m].
REENABLE_TOLERANCE = 1e-3


def parse_setpoints(payload: bytes) -> DriveSamples:
    """A ``{ns}/cmd`` message as drive samples; KeyError, TypeError or ValueError if bad."""
    rows = json.loads(payload)["samples"]
    cols = {k: np.asarray([r[k] for r in rows], dtype=float) for k in ("q", "qd", "qdd", "tau_ff")}
    t = np.asarray([r["t"] for r in rows], dtype=float)
    return DriveSamples(t=t, **cols)
