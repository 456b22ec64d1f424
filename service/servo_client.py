"""A servo session from the client's side: arm it, stream targets, end it.

    with client.servo(timeout=0.1) as servo:      # servo/start
        for pose in poses:
            servo.send(pose)                       # {ns}/servo, express, dropped if congested
            time.sleep(0.004)
    # servo/stop: a jerk-limited stop to rest

Targets are published ``express`` (no batching: each goes out at once) with congestion
control DROP: a late target is worth less than the next one, and the service counts a
gap as nothing worse than a lost message. The session holds a zenoh liveliness token
(``{ns}/servo/alive/SESSION``) while it is open: a client that dies ends its session at
once (``servo_ended``, reason ``client_gone``), not after the idle timeout.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import zenoh

if TYPE_CHECKING:
    from service.client import Client, PoseLike


class ServoStream:
    """An open servo session (see the module docstring); :meth:`send` one target at a time."""

    def __init__(self, client: Client, start: dict[str, Any]) -> None:
        self.client = client
        self.reply = client.request("servo_start", start)
        self.session: str = self.reply["session"]
        self.seq = 0
        session = client.session
        self._pub = session.declare_publisher(
            client.keys["servo"], congestion_control=zenoh.CongestionControl.DROP, express=True
        )
        alive = f"{client.keys['servo']}/alive/{self.session}"
        self._token = session.liveliness().declare_token(alive)
        self.stopped: dict[str, Any] | None = None

    def send(
        self,
        pose: PoseLike | None = None,
        *,
        twist: Sequence[float] | None = None,
        t: float | None = None,
    ) -> int:
        """Publish the next target (a pose of the tool in the work frame, or a twist
        [vx, vy, vz, wx, wy, wz] in work axes [m/s, rad/s]); ``t``: the sender's clock [s]
        (default: this process's monotonic clock). Returns its seq."""
        from service.client import pose_body

        self.seq += 1
        msg: dict[str, Any] = {"session": self.session, "seq": self.seq,
                               "t": time.monotonic() if t is None else float(t)}  # fmt: skip
        if twist is not None:
            msg["twist"] = [float(x) for x in twist]
        elif pose is not None:
            msg["pose"] = pose_body(pose)
        else:
            raise ValueError("send: give a pose or a twist")
        self._pub.put(json.dumps(msg).encode())
        return self.seq

    def close(self) -> None:
        """servo/stop (a jerk-limited stop to rest), then let go of the token."""
        try:
            self.stopped = self.client.request("servo_stop", {})
        finally:
            self._pub.undeclare()
            self._token.undeclare()

    def __enter__(self) -> ServoStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
