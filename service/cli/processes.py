"""The process commands of ``prrs``: the motion service (``serve``), the simulated drives
(``sim``), a zenoh router (``router``), a script headless on the simulated clock (``run``)
and the demo (``demo``). Each runs until it is done or stopped: Ctrl-C and SIGTERM end it
cleanly."""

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

from service.cli.arguments import (
    add_clock,
    add_drives,
    add_networked,
    add_plant_args,
    add_robot,
    plant_argv,
)
from service.realtime import freeze_heap, set_nice

# numpy, zenoh and the robot model are imported by the commands that use them: ``prrs run``
# starts its children before it imports any of them (they boot while it does).
if TYPE_CHECKING:
    import zenoh

    from control.plant import PlantConfig
    from control.robot import Robot
    from service.drives.lockstep import LockstepDrives
    from service.drives.wall_clock import SimulatedDrives

    Drives = SimulatedDrives | LockstepDrives
    #: Drives on an open zenoh session.
    OnSession = Callable[[zenoh.Session], Drives]

log = logging.getLogger("prrs.router")  # the router's (the service and the drives log their own)


def wait_for_signal(announce: str | None = None) -> None:
    """Block until Ctrl-C or SIGTERM; ``announce`` is printed once the handlers are in
    place (a parent that signals on seeing it then ends the process cleanly)."""
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    if announce:
        print(announce, flush=True)
    while not done.is_set():
        done.wait(0.5)


def cmd_serve(args: argparse.Namespace) -> int:
    from control import load_robot
    from service.network import config_from_args, open_session
    from service.node import MotionService, ServiceConfig
    from service.node.outcomes import GoalTolerance
    from service.node.planning import prepare

    set_nice(-15)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    robot = load_robot(args.robot)
    cfg = ServiceConfig(
        feedback_timeout=args.feedback_timeout,
        following_error_limit=args.following_error_limit,
        clock=args.clock,
        sim_timeout=args.sim_timeout,
        goal=GoalTolerance(position=args.goal_tolerance, time=args.goal_time),
    )
    # Forked from this warm process while it has no other thread: before the zenoh session
    # and the recorder start theirs (service.node.planning).
    planners = prepare(robot, cfg, fork=True)
    recorder = None
    if args.rerun_save or args.rerun_connect or args.rerun_spawn:
        from service.diagnostics.recorder import recorder_from_args

        recorder = recorder_from_args(
            save=args.rerun_save,
            connect=args.rerun_connect,
            spawn=args.rerun_spawn,
            robot_file=args.robot,
            name=f"prrs serve {args.robot_id}",
        )
    observers: list[Callable[[str, dict[str, Any]], None]] = [] if recorder is None else [recorder]
    try:
        # The service needs no connection the moment it opens (peers that connect later
        # learn its queryables then, and it holds until the drives' first feedback): not
        # waiting saves zenoh's scouting delay, 0.16 s of every start measured.
        with open_session(config_from_args(args, "service", wait_for_peers=False)) as session:
            svc = MotionService(
                robot, session, args.robot_id, cfg, observers=observers, planners=planners
            )
            if recorder is not None:  # time 0 of the recording is now on the service clock
                recorder.set_clock(svc.now)
            freeze_heap()
            svc.start()
            if recorder is not None:  # queued from the first message on; its writer
                recorder.start()  # process starts once the stream runs (see diagnostics)
            print(f"prrs service for robot {args.robot_id} running; Ctrl-C to stop", flush=True)
            wait_for_signal()
            svc.close()
    finally:
        if recorder is not None:  # after the service: writes all it saw, completes the file
            recorder.close()
    return 0


def _disturbance(wrench: list[float] | None, after: float, origin: float) -> Any:
    """A constant wrench on the platform, switched on ``after`` seconds from ``origin``
    (the drives' clock at their start)."""
    if not wrench:
        return None
    import numpy as np

    w, zero, t_on = np.asarray(wrench, dtype=float), np.zeros(6), origin + after
    return lambda t: w if t >= t_on else zero


def plant_config_from_args(args: argparse.Namespace, origin: float) -> PlantConfig:
    """The plant of ``prrs sim`` from the flags of :func:`add_plant_args`; ``origin``: the
    drives' clock when they start [s]."""
    from control.plant import Friction, Payload, PlantConfig

    return PlantConfig(
        mass_scale=args.mass_scale,
        payload=Payload(args.payload, tuple(args.payload_offset)) if args.payload else None,
        friction=Friction(*args.friction),
        noise_q=args.noise[0],
        noise_qd=args.noise[1],
        force_limit=args.force_limit,
        disturbance=_disturbance(args.disturbance, args.disturbance_after, origin),
        seed=args.seed,
    )


def _real_time_drives(args: argparse.Namespace, robot: Robot) -> OnSession:
    from service.drives.wall_clock import SimConfig, SimulatedDrives

    cfg = SimConfig(watchdog_timeout=args.watchdog)

    def on(session: zenoh.Session) -> Drives:
        plant = plant_config_from_args(args, origin=time.monotonic())
        return SimulatedDrives(robot, session, args.robot_id, cfg, plant)

    return on


def _lockstep_drives(args: argparse.Namespace, robot: Robot) -> OnSession:
    from service.drives.lockstep import LockstepConfig, LockstepDrives

    plant = plant_config_from_args(args, origin=0.0)  # simulated time starts at 0
    cfg = LockstepConfig(sim_timeout=args.sim_timeout, until=args.until, pace=args.pace)
    return lambda session: LockstepDrives(robot, session, args.robot_id, cfg, plant)


#: The simulated drives by the clock they run on (``prrs sim --clock``), in two steps: the
#: imports (the plant: MuJoCo, 0.5 s), then the drives on a session.
DRIVES: dict[str, Callable[[argparse.Namespace, Robot], OnSession]] = {
    "wall": _real_time_drives,
    "sim": _lockstep_drives,
}


def cmd_sim(args: argparse.Namespace) -> int:
    import os

    from control import load_robot
    from service.network import config_from_args, open_session

    # The drives never render: MuJoCo need not load its OpenGL window library (0.1 s).
    os.environ.setdefault("MUJOCO_GL", "disable")
    set_nice(-15)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    robot = load_robot(args.robot)
    # Imported before the session connects: a peer that connects before the service
    # listens waits 0.5 s in zenoh.open and then for a retry; the service is usually up by
    # the time the imports are done.
    drives = DRIVES[args.clock](args, robot)
    with open_session(config_from_args(args, "client", wait_for_peers=False)) as session:
        sim = drives(session)
        freeze_heap()
        sim.start()
        print(f"simulated drives for robot {args.robot_id} running; Ctrl-C to stop", flush=True)
        wait_for_signal()
        sim.close()
    return 0


def router_config(args: argparse.Namespace) -> zenoh.Config:
    """The config from ``--zenoh-config`` / ``--listen`` / ``--connect``, always in router
    mode: a file written for clients must not silently turn this process into one."""
    from service.network import config_from_args

    conf = config_from_args(args, "service")
    conf.insert_json5("mode", json.dumps("router"))
    return conf


def cmd_router(args: argparse.Namespace) -> int:
    """Run a zenoh router until SIGINT or SIGTERM."""
    import zenoh

    from service.network import open_session

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    # zenoh's own log, filtered by RUST_LOG (default: warnings). The clients see only a
    # timeout, so this log is where a refusal is explained: refused certificates at WARN,
    # failed logins at DEBUG (zenoh_transport::unicast::establishment), denied messages at
    # TRACE (zenoh::net::routing::interceptor::access_control); see docs/deploy.md.
    zenoh.init_log_from_env_or("warn")
    conf = router_config(args)
    acl = json.loads(conf.get_json("access_control"))
    if not acl.get("enabled"):
        # Allowed (a plain relay between sites is useful) but worth a line in the log:
        # without access control anyone who can connect may move the robot.
        log.warning("access control is disabled: every connected client may send motions")
    with open_session(conf) as session:
        endpoints = json.loads(conf.get_json("listen/endpoints"))
        print(f"zenoh router {session.zid()} listening on {endpoints}", flush=True)
        wait_for_signal()
    return 0


def _load_robot(robot_file: str | None) -> Robot:
    # ``from control import load_robot`` at the top of cmd_run would import the robot model
    # (numpy, pydantic: 0.3 s) before the children start.
    from control import load_robot

    return load_robot(robot_file)


def cmd_run(args: argparse.Namespace) -> int:
    """``prrs run SCRIPT.json``: the script headless on the simulated clock."""
    import tempfile

    from service.stack.runner import SimRun, format_report, run_script
    from service.stack.script import load_script

    steps = load_script(args.script)  # a bad script: exit 2 before anything starts
    # A robot file is checked before anything starts too (a bad one: exit 2); the built-in
    # robot, which needs no checking, is not loaded here: its imports (pydantic) would only
    # take a core from the children while they start (the report asks the service).
    robot = _load_robot(args.robot) if args.robot is not None else None
    tmp = Path(tempfile.mkdtemp(prefix="prrs-run-"))
    serve = ["--rerun-save", str(Path(args.rerun_save).resolve())] if args.rerun_save else []
    try:
        with SimRun(tmp, robot_file=args.robot, sim_args=plant_argv(args), serve_args=serve,
                    drives=args.drives, drives_config=args.drives_config) as run:  # fmt: skip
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


def cmd_demo(args: argparse.Namespace) -> int:
    import numpy as np

    from control import inverse_kinematics, load_robot, matrix_from_rpy
    from service.cli.offline import ik_table
    from service.stack.demo import format_table, run_demo

    robot = load_robot(args.robot)
    x = np.array([*robot.home.position, *robot.home.rpy]) + [0.02, 0.10, 0.03, 0.05, -0.03, 0.08]
    res = inverse_kinematics(robot, x[:3], matrix_from_rpy(x[3:]))
    pos, rpy = np.round(x[:3] * 1e3, 3).tolist(), np.round(np.degrees(x[3:]), 3).tolist()
    print(f"robot {robot.name} ({robot.source}); complete inverse kinematics of the pose")
    print(f"  position {pos} mm, rpy {rpy}°")
    print(ik_table(res, 1e-3, np.pi / 180))
    print()
    out = Path(args.out)
    run = run_demo(robot, out, clock=args.clock, drives=args.drives,
                   drives_config=args.drives_config)  # fmt: skip
    results = run.results
    print()
    print(format_table(results))
    print(f"\n{run.clock} clock: {run.sim_time:.2f} s of service time in {run.wall_time:.2f} s "
          f"of wall time ({run.speed:.2f} simulated seconds per wall second)")  # fmt: skip
    rrd = out / "demo.rrd"
    if rrd.exists():
        print(f"\nrerun recording: {rrd} ({rrd.stat().st_size / 1e6:.1f} MB); open it with "
              f"`rerun {rrd}` or summarize it with `prrs inspect {rrd}`")  # fmt: skip
    ok = len(results) == 5 and all(
        r.ended == "motion_finished"
        and r.final_position_error < 1e-4
        and np.degrees(r.final_angle_error) < 0.01
        for r in results
    )
    print("demo " + ("finished: every motion reached its target" if ok else "FAILED"))
    return 0 if ok else 1


def _serve_args(p: argparse.ArgumentParser) -> None:
    add_networked(p, cmd_serve)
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


def _sim_args(p: argparse.ArgumentParser) -> None:
    add_networked(p, cmd_sim)
    add_robot(p)
    add_clock(p, default="wall")
    p.add_argument("--until", type=float, metavar="T",
                   help="sim clock: start with a time budget of T seconds (a runner raises it "
                   "through {ns}/sim/run); default: run freely")  # fmt: skip
    p.add_argument("--pace", type=float, default=0.0, metavar="X",
                   help="sim clock: at most X simulated seconds per wall second (1: real "
                   "time); 0: as fast as possible")  # fmt: skip
    add_plant_args(p)


def _run_args(p: argparse.ArgumentParser) -> None:
    add_robot(p)
    p.add_argument(
        "script", metavar="SCRIPT.json", help='{"steps": [STEP, ...]} (see docs/clocks.md)'
    )
    p.add_argument("--json", action="store_true", help="the report as JSON")
    p.add_argument("--rerun-save", metavar="FILE.rrd", help="record the run's diagnostics")
    add_drives(p)
    p.set_defaults(func=cmd_run, clock="sim")
    add_plant_args(p)


def _demo_args(p: argparse.ArgumentParser) -> None:
    add_robot(p)
    p.add_argument("--out", default="demo_out", metavar="DIR", help="recording and logs")
    p.add_argument("--clock", choices=("sim", "wall"), default="sim",
                   help="sim (default): the drives own time, exact on any machine; wall: real "
                   "time")  # fmt: skip
    add_drives(p)
    p.set_defaults(func=cmd_demo)


#: The process commands' arguments by command (their help: :data:`service.cli.COMMANDS`).
ARGUMENTS: dict[str, Callable[[argparse.ArgumentParser], object]] = {
    "serve": _serve_args,
    "sim": _sim_args,
    "run": _run_args,
    "router": lambda p: add_networked(p, cmd_router),
    "demo": _demo_args,
}
