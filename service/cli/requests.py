"""The request commands of ``prrs``: they ask a running service (move, check, path,
trajectory, config, travel, stop, reset, status) or watch it (watch). Human output by
default, ``--json`` for scripts."""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from control.errors import InvalidRequestError
from service.cli.arguments import (
    add_frames,
    add_networked,
    add_units,
    client,
    print_result,
    typed_pose,
    units,
    with_frames,
)
from service.client import Client
from service.network import config_from_args, open_session


def _wait(args: argparse.Namespace, c: Client, reply: dict[str, Any]) -> dict[str, Any]:
    """Wait for the motion with a progress bar (none with --json)."""
    if args.json:
        return c.wait(reply["motion_id"])
    from tqdm import tqdm

    with tqdm(
        total=100, unit="%", desc=reply["motion_id"], bar_format="{l_bar}{bar}| {elapsed}"
    ) as bar:

        def progress(status: dict[str, Any]) -> None:
            if status.get("motion_id") == reply["motion_id"]:
                bar.n = round(100 * status["progress"])
                bar.refresh()

        end = c.wait(reply["motion_id"], progress=progress)
        if end["event"] == "motion_finished":
            bar.n = 100
            bar.refresh()
    return end


def _motion(
    args: argparse.Namespace, body: dict[str, Any], check: bool, timeout: float | None = None
) -> int:
    with client(args) as c:
        reply = c.request("check" if check else "motion", body, timeout=timeout)
        if check or args.no_wait:
            print_result(args, reply, f"{'valid' if check else 'accepted'}: {reply['kind']} of "
                   f"{reply['duration']:.3f} s, binding limit {reply['binding_limit']}"
                   + ("" if check else f", motion {reply['motion_id']}"))  # fmt: skip
            return 0
        end = _wait(args, c, reply)
        status = c.status()
    ok = end["event"] == "motion_finished"
    print_result(args, {"ok": ok, "reply": reply, "end": end, "status": status},
           f"{end['event']}: {reply['motion_id']} ({reply['duration']:.3f} s planned); "
           f"pose now {status.get('pose')}")  # fmt: skip
    return 0 if ok else 1


def _target_body(args: argparse.Namespace) -> dict[str, Any]:
    length, angle = units(args)
    body: dict[str, Any] = {
        "kind": "ptp",
        "target": {
            "position": [v * length for v in args.position],
            "rpy": [v * angle for v in args.rpy],
        },
        "speed": args.speed,
    }
    if args.relative:
        body["relative"] = True
    if args.tag:
        body["tag"] = args.tag
    return with_frames(args, body)


def _file_body(path: str) -> dict[str, Any]:
    try:
        body = json.loads(Path(path).read_text())
    except (OSError, ValueError, RecursionError) as exc:
        raise InvalidRequestError(f"{path}: {exc}") from None
    if isinstance(body, dict) and "kind" not in body and "waypoints" in body:
        body = {"kind": "path", **body}
    if not isinstance(body, dict):
        raise InvalidRequestError(f"{path}: expected a JSON object")
    return body


def cmd_move(args: argparse.Namespace) -> int:
    return _motion(args, _target_body(args), check=False)


def cmd_path(args: argparse.Namespace) -> int:
    body = with_frames(args, _file_body(args.file))
    if args.speed is not None:
        body["speed"] = args.speed
    return _motion(args, body, check=False)


def cmd_check(args: argparse.Namespace) -> int:
    body = with_frames(args, _file_body(args.file)) if args.file else _target_body(args)
    return _motion(args, body, check=True)


def trajectory_body(args: argparse.Namespace) -> dict[str, Any]:
    """A timed trajectory from a CSV file of rows ``t,x,y,z,roll,pitch,yaw`` (a header line
    is skipped; SI unless --mm / --deg, t always in seconds)."""
    length, angle = units(args)
    try:
        text = Path(args.file).read_text()
    except OSError as exc:
        raise InvalidRequestError(f"{args.file}: {exc.strerror}", field="file") from None
    rows: list[list[float]] = []
    for n, line in enumerate(text.splitlines(), start=1):
        cells = [c.strip() for c in line.split(",")]
        if not line.strip():
            continue
        try:
            row = [float(c) for c in cells]
        except ValueError:
            if not rows and n == 1:  # a header
                continue
            raise InvalidRequestError(f"{args.file}:{n}: not numbers: {line!r}",
                                      field="file", line=n) from None  # fmt: skip
        if len(row) != 7:
            raise InvalidRequestError(
                f"{args.file}:{n}: expected 7 columns t,x,y,z,roll,pitch,yaw, got {len(row)}",
                field="file",
                line=n,
            )
        rows.append(row)
    if not rows:
        raise InvalidRequestError(f"{args.file}: no rows", field="file")
    a = np.asarray(rows)
    body: dict[str, Any] = {
        "kind": "trajectory",
        "times": a[:, 0].tolist(),
        "poses": [
            {"position": (r[1:4] * length).tolist(), "rpy": (r[4:7] * angle).tolist()} for r in a
        ],
    }
    if args.tag:
        body["tag"] = args.tag
    return with_frames(args, body)


def cmd_trajectory(args: argparse.Namespace) -> int:
    body = trajectory_body(args)
    timeout = 10.0 + 5e-4 * len(body["poses"])  # 100,000 poses: ~20 s to send, parse and plan
    return _motion(args, body, check=args.check, timeout=timeout)


def _box_line(box: dict[str, list[float]] | None, length: float, angle: float) -> str:
    if box is None:
        return "none"
    lu, au = ("mm" if length != 1 else "m"), ("deg" if angle != 1 else "rad")
    scale = [length] * 3 + [angle] * 3
    names = ("x", "y", "z", "roll", "pitch", "yaw")
    return ", ".join(
        f"{n} [{lo / s:g}, {hi / s:g}] {lu if i < 3 else au}"
        for i, (n, lo, hi, s) in enumerate(zip(names, box["min"], box["max"], scale, strict=True))
    )


def cmd_config(args: argparse.Namespace) -> int:
    length, angle = units(args)
    scale = np.array([length] * 3 + [angle] * 3)
    if (args.soft_min is None) != (args.soft_max is None):
        raise InvalidRequestError("--soft-min and --soft-max go together", field="soft_limits")
    with client(args) as c:
        if args.clear_soft_limits:
            r = c.clear_soft_limits()
        elif args.soft_min is not None:
            r = c.set_soft_limits(
                (np.asarray(args.soft_min) * scale).tolist(),
                (np.asarray(args.soft_max) * scale).tolist(),
            )
        else:
            r = c.config()
    human = "\n".join(
        [f"soft limits: {_box_line(r.get('soft_limits'), length, angle)}"]
        + [f"{k}: {v}" for k, v in r.items() if k not in ("ok", "soft_limits")]
    )
    print_result(args, r, human)
    return 0


def cmd_travel(args: argparse.Namespace) -> int:
    length, angle = units(args)
    direction = [d * length for d in args.direction[:3]] + [d * angle for d in args.direction[3:]]
    start = None
    if args.position is not None:
        start = typed_pose(args, [*args.position, *args.rpy])
    with client(args) as c:
        r = c.travel(direction, start)
    d = np.asarray(args.direction[:3]), np.asarray(args.direction[3:])
    if not d[1].any():
        shown = f"{r['distance'] / length:.6g} {'mm' if args.mm else 'm'}"
    elif not d[0].any():
        shown = f"{r['distance'] / angle:.6g} {'deg' if args.deg else 'rad'}"
    else:
        shown = f"{r['distance']:.6g} (SI, along the normalised direction)"
    print_result(args, r, f"travel {shown}; stopped by {r['reason']}")
    return 0


def cmd_stop(args: argparse.Namespace) -> int:
    with client(args) as c:
        r = c.stop()
    print_result(args, r, f"stopping: {r['duration']:.3f} s")
    return 0


def cmd_reset(args: argparse.Namespace) -> int:
    with client(args) as c:
        r = c.reset()
    print_result(args, r, "fault cleared" if r.get("cleared") else "no fault to clear")
    return 0


def _status_line(s: dict[str, Any]) -> str:
    pose = s.get("pose") or {}
    p = np.round(np.asarray(pose.get("position", [np.nan] * 3)) * 1e3, 3).tolist()
    r = np.round(np.degrees(pose.get("rpy", [np.nan] * 3)), 3).tolist()
    err = s.get("following_error")
    e = f"{max(abs(x) for x in err) * 1e6:7.1f} µm" if err else "   n/a"
    fault = f"  FAULT {s['fault']['code']}" if s.get("fault") else ""
    return (f"t={s['t']:.3f} {s['mode']:<8} pos {p} mm rpy {r}° err {e} "
            f"motion {s.get('motion_id')} {100 * s.get('progress', 0):5.1f}%{fault}")  # fmt: skip


def cmd_status(args: argparse.Namespace) -> int:
    with client(args) as c:
        s = c.status()
    print_result(args, s, _status_line(s))
    return 0


def cmd_watch(args: argparse.Namespace) -> int:
    from service.protocol import keys

    stop_at = time.monotonic() + args.duration if args.duration else float("inf")
    with open_session(config_from_args(args, "client")) as session:
        last = [0.0]

        def on_state(sample: zenoh.Sample) -> None:
            s = json.loads(sample.payload.to_bytes())
            if args.json:
                print(json.dumps(s), flush=True)
            elif time.monotonic() - last[0] >= args.every:
                last[0] = time.monotonic()
                print(_status_line({**s, "fault": None}), flush=True)

        def on_event(sample: zenoh.Sample) -> None:
            e = json.loads(sample.payload.to_bytes())
            print(json.dumps(e) if args.json else f"event {e['event']} {e.get('motion_id')} "
                  f"{e.get('detail')}", flush=True)  # fmt: skip

        k = keys(args.robot_id)
        subs = [session.declare_subscriber(k["state"], on_state),
                session.declare_subscriber(k["events"], on_event)]  # fmt: skip
        try:
            while time.monotonic() < stop_at:
                time.sleep(0.1)
        except KeyboardInterrupt:
            pass
        for s in subs:
            s.undeclare()
    return 0


def _move_or_check_args(p: argparse.ArgumentParser, check: bool) -> None:
    add_networked(p, cmd_check if check else cmd_move)
    add_units(p)
    if check:
        p.add_argument("file", nargs="?", help="a motion request (JSON) instead of --position")
    p.add_argument("--position", nargs=3, type=float, metavar=("X", "Y", "Z"),
                   required=not check)  # fmt: skip
    p.add_argument("--rpy", nargs=3, type=float, default=[0.0, 0.0, 0.0], metavar=("R", "P", "Y"))
    p.add_argument("--speed", type=float, default=1.0, help="scale on the limits, [0.01, 1]")
    p.add_argument("--tag")
    p.add_argument("--no-wait", action="store_true", help="return once accepted")
    p.add_argument("--relative", action="store_true",
                   help="--position/--rpy are a displacement of the tool frame in work axes "
                   "from the commanded pose")  # fmt: skip
    add_frames(p)


def _path_args(p: argparse.ArgumentParser) -> None:
    add_networked(p, cmd_path)
    add_units(p)
    p.add_argument("file", metavar="FILE.json", help='{"waypoints": [POSE, ...]} or a request')
    p.add_argument("--speed", type=float)
    p.add_argument("--no-wait", action="store_true")
    add_frames(p)


def _trajectory_args(p: argparse.ArgumentParser) -> None:
    add_networked(p, cmd_trajectory)
    add_units(p)
    p.add_argument("file", metavar="FILE.csv",
                   help="rows t,x,y,z,roll,pitch,yaw (t in s from 0 on the 1 ms grid; the first "
                   "pose the commanded one; a header line is skipped)")  # fmt: skip
    p.add_argument("--tag")
    p.add_argument("--check", action="store_true", help="plan and validate only")
    p.add_argument("--no-wait", action="store_true", help="return once accepted")
    add_frames(p)


def _config_args(p: argparse.ArgumentParser) -> None:
    add_networked(p, cmd_config)
    add_units(p)
    p.add_argument("--soft-min", nargs=6, type=float, metavar="V",
                   help="lower corner of the box on the platform pose [x y z roll pitch yaw], "
                   "base frame")  # fmt: skip
    p.add_argument("--soft-max", nargs=6, type=float, metavar="V", help="upper corner")
    p.add_argument("--clear-soft-limits", action="store_true")


def _travel_args(p: argparse.ArgumentParser) -> None:
    add_networked(p, cmd_travel)
    add_units(p)
    p.add_argument("--direction", nargs=6, type=float, required=True, metavar="D",
                   help="[dx dy dz wx wy wz], base frame (normalised by the service)")  # fmt: skip
    p.add_argument("--position", nargs=3, type=float, metavar=("X", "Y", "Z"),
                   help="from this pose (default: the commanded pose)")  # fmt: skip
    p.add_argument("--rpy", nargs=3, type=float, default=[0.0, 0.0, 0.0], metavar=("R", "P", "Y"))


def _watch_args(p: argparse.ArgumentParser) -> None:
    add_networked(p, cmd_watch)
    p.add_argument("--duration", type=float, help="seconds to watch (default: until Ctrl-C)")
    p.add_argument("--every", type=float, default=0.2, help="seconds between state lines")


#: The request commands' arguments by command (their help: :data:`service.cli.COMMANDS`).
ARGUMENTS: dict[str, Callable[[argparse.ArgumentParser], object]] = {
    "move": lambda p: _move_or_check_args(p, check=False),
    "check": lambda p: _move_or_check_args(p, check=True),
    "path": _path_args,
    "trajectory": _trajectory_args,
    "config": _config_args,
    "travel": _travel_args,
    "stop": lambda p: add_networked(p, cmd_stop),
    "reset": lambda p: add_networked(p, cmd_reset),
    "status": lambda p: add_networked(p, cmd_status),
    "watch": _watch_args,
}
