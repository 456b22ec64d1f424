"""``prrs servo FILE.csv``: stream a file of targets to the service's servo mode.

Each row ``t,x,y,z[,roll,pitch,yaw]`` (a header line first; lengths in m or, with
``--mm``, mm; angles in rad or, with ``--deg``, degrees) is sent at its ``t`` from the
start (``--rate HZ``: the rows resampled at that rate), through
:meth:`service.client.Client.servo`; at the end, or on Ctrl-C, a jerk-limited stop to
rest ends the session. The summary says what the service received, dropped and found
stale.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

from service.cli.arguments import (
    add_frames,
    add_networked,
    add_units,
    client,
    print_result,
    typed_pose,
)


def cmd_servo(args: argparse.Namespace) -> int:
    from service.stack.servo_stream import check_targets, read_csv, resample

    times, poses = check_targets(*read_csv(args.file, mm=args.mm, deg=args.deg))
    if args.rate is not None:
        times, poses = resample(times, poses, args.rate)
    tool = typed_pose(args, args.tool) if args.tool is not None else None
    work = typed_pose(args, args.work) if args.work is not None else None
    with client(args) as c:
        with c.servo(timeout=args.timeout, tool=tool, work=work, speed=args.speed) as stream:
            began = time.monotonic()
            for t, p in zip(times, poses, strict=True):
                wait = began + (t - times[0]) - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                stream.send({"position": p[:3], "rpy": p[3:6]}, t=t)
            sent = stream.seq
        counts = c.status().get("servo", {})
    out = {"ok": True, "session": stream.session, "sent": sent, "stop": stream.stopped,
           **{k: counts.get(k) for k in ("received", "dropped", "stale")}}  # fmt: skip
    human = (f"servo session {stream.session}: sent {sent} targets; the service has received "
             f"{counts.get('received')}, dropped {counts.get('dropped')} "
             f"({counts.get('stale')} stale)")  # fmt: skip
    print_result(args, out, human)
    return 0


def _servo_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="CSV of targets: t,x,y,z[,roll,pitch,yaw] with a header")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="resample the rows at this rate (default: each row at its t)")  # fmt: skip
    p.add_argument("--timeout", type=float, default=0.1, metavar="S",
                   help="no target for this long: a stop (default 0.1)")  # fmt: skip
    p.add_argument("--speed", type=float, default=1.0, help="limits' time scale, 0.01..1")
    add_units(p)
    add_frames(p)
    add_networked(p, cmd_servo)


ARGUMENTS: dict[str, Callable[[argparse.ArgumentParser], object]] = {"servo": _servo_args}

__all__ = ["ARGUMENTS", "cmd_servo"]
