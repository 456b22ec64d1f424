"""The networked ``prrs`` commands: serve, sim, move, path, trajectory, check, stop, reset,
status, config, travel, watch.

Each takes ``--robot-id``, ``--zenoh-config FILE``, ``--listen`` and ``--connect``
(:mod:`service.network`). Human output by default, ``--json`` for scripts.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import zenoh

from control.errors import InvalidRequestError
from control.robot import load_robot
from service.client import Client
from service.network import add_network_args, config_from_args, open_session
from service.realtime import freeze_heap, set_nice

if TYPE_CHECKING:
    from control.plant import PlantConfig


def _wait_for_signal() -> None:
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    while not done.is_set():
        done.wait(0.5)


def cmd_serve(args: argparse.Namespace) -> int:
    from service.node import MotionService, ServiceConfig
    from service.outcomes import GoalTolerance

    set_nice(-15)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    robot = load_robot(args.robot)
    recorder = None
    if args.rerun_save or args.rerun_connect or args.rerun_spawn:
        from service.diagnostics import recorder_from_args

        recorder = recorder_from_args(
            save=args.rerun_save,
            connect=args.rerun_connect,
            spawn=args.rerun_spawn,
            robot_file=args.robot,
            name=f"prrs serve {args.robot_id}",
        )
    observers: list[Callable[[str, dict[str, Any]], None]] = [] if recorder is None else [recorder]
    try:
        with open_session(config_from_args(args, "service")) as session:
            cfg = ServiceConfig(
                feedback_timeout=args.feedback_timeout,
                following_error_limit=args.following_error_limit,
                clock=args.clock,
                sim_timeout=args.sim_timeout,
                goal=GoalTolerance(position=args.goal_tolerance, time=args.goal_time),
            )
            svc = MotionService(robot, session, args.robot_id, cfg, observers=observers)
            if recorder is not None:  # time 0 of the recording is now on the service clock
                recorder.set_clock(svc.now)
            freeze_heap()
            svc.start()
            if recorder is not None:  # queued from the first message on; its writer
                recorder.start()  # process starts once the stream runs (see diagnostics)
            print(f"prrs service for robot {args.robot_id} running; Ctrl-C to stop", flush=True)
            _wait_for_signal()
            svc.close()
    finally:
        if recorder is not None:  # after the service: writes all it saw, completes the file
            recorder.close()
    return 0


def _disturbance(wrench: list[float] | None, after: float, clock: str) -> Any:
    """A constant wrench on the platform, switched on ``after`` seconds from the start."""
    if not wrench:
        return None
    origin = 0.0 if clock == "sim" else time.monotonic()  # sim time starts at 0
    w, zero, t_on = np.asarray(wrench, dtype=float), np.zeros(6), origin + after
    return lambda t: w if t >= t_on else zero


def plant_config_from_args(args: argparse.Namespace) -> PlantConfig:
    """The plant of ``prrs sim`` / ``prrs run`` from the flags of :func:`add_plant_args`."""
    from control.plant import Friction, Payload, PlantConfig

    return PlantConfig(
        mass_scale=args.mass_scale,
        payload=Payload(args.payload, tuple(args.payload_offset)) if args.payload else None,
        friction=Friction(*args.friction),
        noise_q=args.noise[0],
        noise_qd=args.noise[1],
        force_limit=args.force_limit,
        disturbance=_disturbance(args.disturbance, args.disturbance_after, args.clock),
        seed=args.seed,
    )


def cmd_sim(args: argparse.Namespace) -> int:
    from service.drives.lockstep import LockstepConfig, LockstepDrives
    from service.drives.wall_clock import SimConfig, SimulatedDrives

    set_nice(-15)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    robot = load_robot(args.robot)
    plant = plant_config_from_args(args)
    with open_session(config_from_args(args, "client")) as session:
        sim: SimulatedDrives | LockstepDrives
        if args.clock == "sim":
            lcfg = LockstepConfig(sim_timeout=args.sim_timeout, until=args.until, pace=args.pace)
            sim = LockstepDrives(robot, session, args.robot_id, lcfg, plant)
        else:
            scfg = SimConfig(watchdog_timeout=args.watchdog)
            sim = SimulatedDrives(robot, session, args.robot_id, scfg, plant)
        freeze_heap()
        sim.start()
        print(f"simulated drives for robot {args.robot_id} running; Ctrl-C to stop", flush=True)
        _wait_for_signal()
        sim.close()
    return 0


def _client(args: argparse.Namespace) -> Client:
    return Client(robot_id=args.robot_id, config=config_from_args(args, "client"))


def _print(args: argparse.Namespace, obj: dict[str, Any], human: str) -> None:
    print(json.dumps(obj, indent=2) if args.json else human)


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
    with _client(args) as c:
        reply = c.request("check" if check else "motion", body, timeout=timeout)
        if check or args.no_wait:
            _print(args, reply, f"{'valid' if check else 'accepted'}: {reply['kind']} of "
                   f"{reply['duration']:.3f} s, binding limit {reply['binding_limit']}"
                   + ("" if check else f", motion {reply['motion_id']}"))  # fmt: skip
            return 0
        end = _wait(args, c, reply)
        status = c.status()
    ok = end["event"] == "motion_finished"
    _print(args, {"ok": ok, "reply": reply, "end": end, "status": status},
           f"{end['event']}: {reply['motion_id']} ({reply['duration']:.3f} s planned); "
           f"pose now {status.get('pose')}")  # fmt: skip
    return 0 if ok else 1


def _units(args: argparse.Namespace) -> tuple[float, float]:
    """(metres per typed length unit, radians per typed angle unit) of --mm / --deg."""
    return (1e-3 if getattr(args, "mm", False) else 1.0), (
        np.pi / 180 if getattr(args, "deg", False) else 1.0
    )


def _typed_pose(args: argparse.Namespace, v: list[float]) -> dict[str, list[float]]:
    """[x, y, z, r, p, y] as typed (--mm / --deg) → a protocol pose (SI)."""
    length, angle = _units(args)
    return {"position": [x * length for x in v[:3]], "rpy": [a * angle for a in v[3:]]}


def _with_frames(args: argparse.Namespace, body: dict[str, Any]) -> dict[str, Any]:
    """``--tool`` and ``--work`` (typed poses) into a motion body."""
    for name in ("tool", "work"):
        v = getattr(args, name, None)
        if v is not None:
            body[name] = _typed_pose(args, v)
    return body


def _target_body(args: argparse.Namespace) -> dict[str, Any]:
    length, angle = _units(args)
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
    return _with_frames(args, body)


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
    body = _with_frames(args, _file_body(args.file))
    if args.speed is not None:
        body["speed"] = args.speed
    return _motion(args, body, check=False)


def cmd_check(args: argparse.Namespace) -> int:
    body = _with_frames(args, _file_body(args.file)) if args.file else _target_body(args)
    return _motion(args, body, check=True)


def trajectory_body(args: argparse.Namespace) -> dict[str, Any]:
    """A timed trajectory from a CSV file of rows ``t,x,y,z,roll,pitch,yaw`` (a header line
    is skipped; SI unless --mm / --deg, t always in seconds)."""
    length, angle = _units(args)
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
    return _with_frames(args, body)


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
    length, angle = _units(args)
    scale = np.array([length] * 3 + [angle] * 3)
    if (args.soft_min is None) != (args.soft_max is None):
        raise InvalidRequestError("--soft-min and --soft-max go together", field="soft_limits")
    with _client(args) as c:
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
    _print(args, r, human)
    return 0


def cmd_travel(args: argparse.Namespace) -> int:
    length, angle = _units(args)
    direction = [d * length for d in args.direction[:3]] + [d * angle for d in args.direction[3:]]
    start = None
    if args.position is not None:
        start = _typed_pose(args, [*args.position, *args.rpy])
    with _client(args) as c:
        r = c.travel(direction, start)
    d = np.asarray(args.direction[:3]), np.asarray(args.direction[3:])
    if not d[1].any():
        shown = f"{r['distance'] / length:.6g} {'mm' if args.mm else 'm'}"
    elif not d[0].any():
        shown = f"{r['distance'] / angle:.6g} {'deg' if args.deg else 'rad'}"
    else:
        shown = f"{r['distance']:.6g} (SI, along the normalised direction)"
    _print(args, r, f"travel {shown}; stopped by {r['reason']}")
    return 0


def cmd_stop(args: argparse.Namespace) -> int:
    with _client(args) as c:
        r = c.stop()
    _print(args, r, f"stopping: {r['duration']:.3f} s")
    return 0


def cmd_reset(args: argparse.Namespace) -> int:
    with _client(args) as c:
        r = c.reset()
    _print(args, r, "fault cleared" if r.get("cleared") else "no fault to clear")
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
    with _client(args) as c:
        s = c.status()
    _print(args, s, _status_line(s))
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


def plant_argv(args: argparse.Namespace) -> list[str]:
    """The flags of :func:`add_plant_args` again, for a ``prrs sim`` child process."""
    out = ["--mass-scale", repr(args.mass_scale), "--seed", str(args.seed)]
    if args.payload:
        out += ["--payload", repr(args.payload)]
        out += ["--payload-offset", *map(repr, args.payload_offset)]
    out += ["--friction", *map(repr, args.friction), "--noise", *map(repr, args.noise)]
    if args.disturbance:
        out += ["--disturbance", *map(repr, args.disturbance)]
        out += ["--disturbance-after", repr(args.disturbance_after)]
    if args.force_limit is not None:
        out += ["--force-limit", repr(args.force_limit)]
    return out


def cmd_run(args: argparse.Namespace) -> int:
    """``prrs run SCRIPT.json``: the script headless on the simulated clock."""
    import tempfile

    from service.runner import SimRun, format_report, run_script
    from service.script import load_script

    steps = load_script(args.script)  # a bad script: exit 2 before anything starts
    robot = load_robot(args.robot)
    tmp = Path(tempfile.mkdtemp(prefix="prrs-run-"))
    serve = ["--rerun-save", str(Path(args.rerun_save).resolve())] if args.rerun_save else []
    try:
        with SimRun(tmp, robot_file=args.robot, sim_args=plant_argv(args),
                    serve_args=serve) as run:  # fmt: skip
            report = run_script(run, steps, robot)
    except KeyboardInterrupt:  # the stack is down (SimRun.__exit__): say so, no traceback
        print("prrs run: interrupted; every process it started is stopped", file=sys.stderr)
        return 130
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
        print(format_report(report))
        print(f"logs in {tmp}")
    return 0 if report.ok else 1


def add_clock(p: argparse.ArgumentParser, default: str) -> None:
    """``--clock`` and ``--sim-timeout``: which clock a process runs on."""
    p.add_argument("--clock", choices=("wall", "sim"), default=default,
                   help="wall: real time; sim: the simulated drives own time "
                   f"(default: {default})")  # fmt: skip
    p.add_argument("--sim-timeout", type=float, default=5.0, metavar="S",
                   help="sim clock: wall seconds without a sign of the peer before it counts "
                   "as dead (the drives brake; the service latches feedback_lost)")  # fmt: skip


def add_plant_args(p: argparse.ArgumentParser) -> None:
    """What the physics knows and the model does not: ``prrs sim`` and ``prrs run``."""
    g = p.add_argument_group("what the physics knows and the model does not (SI units)")
    g.add_argument("--mass-scale", type=float, default=1.0, help="factor on every body's mass")
    g.add_argument("--payload", type=float, default=0.0, metavar="KG", help="mass on the platform")
    g.add_argument("--payload-offset", type=float, nargs=3, default=[0.0, 0.0, 0.0], metavar="M")
    g.add_argument("--friction", type=float, nargs=2, default=[0.0, 0.0],
                   metavar=("VISCOUS", "COULOMB"), help="slider friction [N s/m] [N]")  # fmt: skip
    g.add_argument("--noise", type=float, nargs=2, default=[0.0, 0.0], metavar=("Q", "QD"),
                   help="measurement noise std [m] [m/s]")  # fmt: skip
    g.add_argument("--disturbance", type=float, nargs=6, metavar="W",
                   help="constant wrench on the platform [fx fy fz mx my mz]")  # fmt: skip
    g.add_argument("--disturbance-after", type=float, default=0.0, metavar="S",
                   help="switch the wrench on this long after start [s]")  # fmt: skip
    g.add_argument("--force-limit", type=float, help="drive saturation [N] (default: the robot's)")
    g.add_argument(
        "--watchdog",
        type=float,
        default=0.02,
        help="wall clock: brake after the setpoint buffer has been empty this long [s]",
    )
    g.add_argument("--seed", type=int, default=0)


def add_frames(p: argparse.ArgumentParser) -> None:
    """``--tool`` and ``--work``: the request's frames, typed with --mm / --deg."""
    p.add_argument("--tool", nargs=6, type=float, metavar="V",
                   help="tool frame in platform coordinates [x y z roll pitch yaw] (its origin "
                   "is the pivot point)")  # fmt: skip
    p.add_argument("--work", nargs=6, type=float, metavar="V",
                   help="work frame in base coordinates [x y z roll pitch yaw]")  # fmt: skip


def add_commands(sub: Any, add_robot: Any, add_units: Any) -> None:
    """Register the networked subcommands on the ``prrs`` parser."""

    def net(name: str, helptext: str, func: Any) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=helptext)
        add_network_args(p)
        p.add_argument("--json", action="store_true", help="machine-readable output")
        p.set_defaults(func=func)
        return p

    p = net("serve", "run the motion service", cmd_serve)
    add_robot(p)
    add_clock(p, default="wall")
    p.add_argument("--goal-tolerance", type=float, default=50e-6, metavar="M",
                   help="a motion is finished once every slider is this close to its final "
                   "setpoint, at rest [m]")  # fmt: skip
    p.add_argument("--goal-time", type=float, default=0.5, metavar="S",
                   help="...within this long after the commanded end, else motion_failed "
                   "[s]")  # fmt: skip
    p.add_argument("--following-error-limit", type=float, default=0.005, metavar="M",
                   help="fault when any slider's following error exceeds this [m]")  # fmt: skip
    p.add_argument("--feedback-timeout", type=float, default=0.25, metavar="S",
                   help="fault when the drives' feedback is older than this [s]")  # fmt: skip
    p.add_argument("--rerun-save", metavar="FILE.rrd", help="record diagnostics to a file")
    p.add_argument("--rerun-connect", metavar="URL",
                   help="stream diagnostics to a viewer: rerun+http://HOST:9876/proxy")  # fmt: skip
    p.add_argument("--rerun-spawn", action="store_true",
                   help="start a rerun viewer and stream to it (needs a display)")  # fmt: skip
    p = net("sim", "run the MuJoCo plant as simulated drives", cmd_sim)
    add_robot(p)
    add_clock(p, default="wall")
    p.add_argument("--until", type=float, metavar="T",
                   help="sim clock: start with a time budget of T seconds (a runner raises it "
                   "through {ns}/sim/run); default: run freely")  # fmt: skip
    p.add_argument("--pace", type=float, default=0.0, metavar="X",
                   help="sim clock: at most X simulated seconds per wall second (1: real "
                   "time); 0: as fast as possible")  # fmt: skip
    add_plant_args(p)

    for name, func, helptext in (
        ("move", cmd_move, "point-to-point move, waits with a progress bar"),
        ("check", cmd_check, "plan and validate a motion; nothing moves"),
    ):
        p = net(name, helptext, func)
        add_units(p)
        if name == "check":
            p.add_argument("file", nargs="?", help="a motion request (JSON) instead of --position")
        p.add_argument("--position", nargs=3, type=float, metavar=("X", "Y", "Z"),
                       required=name == "move")  # fmt: skip
        p.add_argument(
            "--rpy", nargs=3, type=float, default=[0.0, 0.0, 0.0], metavar=("R", "P", "Y")
        )
        p.add_argument("--speed", type=float, default=1.0, help="scale on the limits, [0.01, 1]")
        p.add_argument("--tag")
        p.add_argument("--no-wait", action="store_true", help="return once accepted")
        p.add_argument("--relative", action="store_true",
                       help="--position/--rpy are a displacement of the tool frame in work axes "
                       "from the commanded pose")  # fmt: skip
        add_frames(p)
    p = net("path", "a smooth path through waypoints from a JSON file", cmd_path)
    add_units(p)
    p.add_argument("file", metavar="FILE.json", help='{"waypoints": [POSE, ...]} or a request')
    p.add_argument("--speed", type=float)
    p.add_argument("--no-wait", action="store_true")
    add_frames(p)
    p = net("trajectory", "a timed trajectory from a CSV file, waits like move", cmd_trajectory)
    add_units(p)
    p.add_argument("file", metavar="FILE.csv",
                   help="rows t,x,y,z,roll,pitch,yaw (t in s from 0 on the 1 ms grid; the first "
                   "pose the commanded one; a header line is skipped)")  # fmt: skip
    p.add_argument("--tag")
    p.add_argument("--check", action="store_true", help="plan and validate only")
    p.add_argument("--no-wait", action="store_true", help="return once accepted")
    add_frames(p)
    p = net("config", "the service's settings; set or clear the soft limits", cmd_config)
    add_units(p)
    p.add_argument("--soft-min", nargs=6, type=float, metavar="V",
                   help="lower corner of the box on the platform pose [x y z roll pitch yaw], "
                   "base frame")  # fmt: skip
    p.add_argument("--soft-max", nargs=6, type=float, metavar="V", help="upper corner")
    p.add_argument("--clear-soft-limits", action="store_true")
    p = net("travel", "how far the platform can go along a direction", cmd_travel)
    add_units(p)
    p.add_argument("--direction", nargs=6, type=float, required=True, metavar="D",
                   help="[dx dy dz wx wy wz], base frame (normalised by the service)")  # fmt: skip
    p.add_argument("--position", nargs=3, type=float, metavar=("X", "Y", "Z"),
                   help="from this pose (default: the commanded pose)")  # fmt: skip
    p.add_argument("--rpy", nargs=3, type=float, default=[0.0, 0.0, 0.0], metavar=("R", "P", "Y"))
    p = sub.add_parser("run", help="run a script headless on the simulated clock")
    add_robot(p)
    p.add_argument("script", metavar="SCRIPT.json", help='{"steps": [STEP, ...]} (see README)')
    p.add_argument("--json", action="store_true", help="the report as JSON")
    p.add_argument("--rerun-save", metavar="FILE.rrd", help="record the run's diagnostics")
    p.set_defaults(func=cmd_run, clock="sim")
    add_plant_args(p)
    net("stop", "jerk-limited stop from whatever state", cmd_stop)
    net("reset", "clear a fault after a stop", cmd_reset)
    net("status", "the service's state and fault", cmd_status)
    from service.router import cmd_router  # the router's whole addition to this file

    net("router", "a zenoh router (TLS, authentication, access control: deploy/)", cmd_router)
    p = net("watch", "live state and events", cmd_watch)
    p.add_argument("--duration", type=float, help="seconds to watch (default: until Ctrl-C)")
    p.add_argument("--every", type=float, default=0.2, help="seconds between state lines")
