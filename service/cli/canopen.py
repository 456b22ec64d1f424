"""``prrs canopen``: the CiA 402 master over CANopen as the service's drive node, or with
``--check`` the bring-up's reading alone (nothing is written or enabled)."""

from __future__ import annotations

import argparse
import json
import logging
from collections.abc import Callable
from typing import Any

from service.cli.arguments import add_clock, add_networked, add_plant_args, add_robot

#: ``--inject KIND:NODE@T[:CODE]``, for tests and demonstrations of supervision.
INJECT_HELP = (
    "simulated drives: inject a fault, KIND:NODE@T[:CODE] with KIND die, fault (CODE the "
    "0x603F error code, e.g. 0x7121), lose_tpdos (CODE how many), lose_heartbeat (CODE "
    "beats, 0 all), late_sync (NODE 0: CODE SYNCs from T late), stall (wall clock, NODE "
    "0: the cycle stands still CODE ms); repeatable"
)


def parse_injection(text: str) -> Any:
    from service.drives.canopen.rack import INJECTIONS, Injection

    master = ("late_sync", "stall")  # the master's own (service.drives.canopen.node)
    try:
        kind, rest = text.split(":", 1)
        node, rest = rest.split("@", 1)
        at, _, code = rest.partition(":")
        if kind not in (*INJECTIONS, *master):
            raise ValueError(f"kind {kind!r} is not one of {(*INJECTIONS, *master)}")
        default = {"fault": 0x1000, "stall": 50, "lose_heartbeat": 0}.get(kind, 1)
        return Injection(float(at), kind, int(node), int(code, 0) if code else default)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: expected KIND:NODE@T[:CODE] ({exc})") from None


def cmd_canopen(args: argparse.Namespace) -> int:
    from control import load_robot
    from control.errors import PrrsError
    from service.cli.processes import plant_config_from_args, wait_for_signal
    from service.drives.canopen.config import load_drives_config
    from service.network import config_from_args, open_session
    from service.realtime import set_nice

    # Ahead of ordinary work, as prrs sim: every thread that may hold the interpreter
    # lock the cycle thread waits for (zenoh's, the publisher) must get a core soon.
    set_nice(-15)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    try:
        robot = load_robot(args.robot)
        drives = load_drives_config(args.drives_config)
        if args.check:
            return _check(args, robot, drives)
        if args.clock == "sim" and not args.simulate:
            raise PrrsError("--clock sim needs --simulate: real drives run on the wall clock")
        from service.drives.canopen.node import CanopenDrives, CanopenNodeConfig

        cfg = CanopenNodeConfig(
            clock=args.clock,
            simulate=args.simulate,
            sim_timeout=args.sim_timeout,
            watchdog=args.watchdog,
            until=args.until,
            candump=args.candump,
            injections=tuple(args.inject or ()),
        )
        with open_session(config_from_args(args, "client")) as session:
            plant = plant_config_from_args(args, origin=0.0)  # the rack's plant starts at 0
            node = CanopenDrives(robot, session, args.robot_id, drives, cfg, plant)
            node.start()
            try:
                wait_for_signal(f"CANopen drives for robot {args.robot_id} running; Ctrl-C to stop")
            finally:
                node.close()  # disables the drives and sets them pre-operational
    except PrrsError as exc:
        print(json.dumps({"ok": False, "error": exc.to_dict()}) if args.json else f"error: {exc}")
        return 1
    return 0


def _check(args: argparse.Namespace, robot: Any, drives: Any) -> int:
    """Bring-up's reading of every drive; prints what each one is."""
    from service.drives.canopen.bringup import BringUp
    from service.drives.canopen.device import SimulatedDrive
    from service.drives.canopen.master_bus import MasterBus
    from service.drives.canopen.rack import DeviceRack

    rack = None
    if args.simulate:
        drives = drives.with_channel("virtual", "prrs-canopen-check")
        devices = [SimulatedDrive(e.node_id, e.scaling, serial=0x5000 + e.node_id)
                   for e in drives.drives]  # fmt: skip
        rack = DeviceRack(robot, devices, drives.channel)
        rack.start()
    bus = MasterBus(drives)
    try:
        reports = BringUp(bus, drives, robot).check()
    finally:
        bus.close()
        if rack is not None:
            rack.close()
    if args.json:
        print(json.dumps({"ok": True, "drives": [r.to_dict() for r in reports]}, indent=2))
    else:
        print(f"{'slider':>6} {'node':>4} {'vendor':>10} {'product':>10} {'serial':>10} "
              f"{'position':>11}  state")  # fmt: skip
        for r in reports:
            print(f"{r.slider:>6} {r.node_id:>4} 0x{r.vendor_id:08X} 0x{r.product_code:08X} "
                  f"{r.serial:>10} {r.position:>11}  {r.state}")  # fmt: skip
        print("check: every drive answered, is the configured device, has CSP and no fault")
    return 0


def _canopen_args(p: argparse.ArgumentParser) -> None:
    add_networked(p, cmd_canopen)
    add_robot(p)
    add_clock(p, default="sim")
    p.add_argument("--drives-config", metavar="FILE",
                   help="DRIVES.toml (default: the shipped one for the default robot)")  # fmt: skip
    p.add_argument("--simulate", action="store_true",
                   help="six simulated CiA 402 drives on a python-can virtual bus in this "
                   "process, driving the MuJoCo plant (the plant flags below)")  # fmt: skip
    p.add_argument("--check", action="store_true",
                   help="read every drive (identity, modes, state, position) and exit; "
                   "nothing is written or enabled")  # fmt: skip
    p.add_argument("--until", type=float, metavar="T",
                   help="sim clock: start with a time budget of T seconds")  # fmt: skip
    p.add_argument("--candump", metavar="FILE", help="simulated drives: log every frame here")
    p.add_argument("--inject", type=parse_injection, action="append", metavar="SPEC",
                   help=INJECT_HELP)  # fmt: skip
    add_plant_args(p)


#: The command's arguments (its help: :data:`service.cli.COMMANDS`).
ARGUMENTS: dict[str, Callable[[argparse.ArgumentParser], object]] = {"canopen": _canopen_args}
