"""What the commands of ``prrs`` share: the flags of units, robot, clock, plant and frames,
and how a result is printed.

JSON in and out is SI (m, rad). ``--mm`` and ``--deg`` change only what a person types and
the tables printed for people; ``--json`` output stays SI whatever the flags.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from service.client import Client


def add_units(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mm", action="store_true", help="lengths typed and shown in millimetres")
    p.add_argument("--deg", action="store_true", help="angles typed and shown in degrees")


def add_robot(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", metavar="FILE", help="robot description (TOML); default: hit6")


def add_networked(p: argparse.ArgumentParser, func: Any) -> argparse.ArgumentParser:
    """A subcommand that talks to the service: network flags (:mod:`service.network`) and
    ``--json``."""
    # Here, not at the top: service.network imports zenoh, which only the networked
    # commands need (not ``prrs run``'s launcher before it starts its children).
    from service.network import add_network_args

    add_network_args(p)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=func)
    return p


def units(args: argparse.Namespace) -> tuple[float, float]:
    """(metres per typed length unit, radians per typed angle unit) of --mm / --deg."""
    return (1e-3 if getattr(args, "mm", False) else 1.0), (
        math.pi / 180 if getattr(args, "deg", False) else 1.0
    )


def print_json(obj: Any) -> None:
    print(json.dumps(obj, indent=2))


def print_result(args: argparse.Namespace, obj: dict[str, Any], human: str) -> None:
    print(json.dumps(obj, indent=2) if args.json else human)


def client(args: argparse.Namespace) -> Client:
    from service.client import Client
    from service.network import config_from_args

    return Client(robot_id=args.robot_id, config=config_from_args(args, "client"))


def typed_pose(args: argparse.Namespace, v: list[float]) -> dict[str, list[float]]:
    """[x, y, z, r, p, y] as typed (--mm / --deg) → a protocol pose (SI)."""
    length, angle = units(args)
    return {"position": [x * length for x in v[:3]], "rpy": [a * angle for a in v[3:]]}


def with_frames(args: argparse.Namespace, body: dict[str, Any]) -> dict[str, Any]:
    """``--tool`` and ``--work`` (typed poses) into a motion body."""
    for name in ("tool", "work"):
        v = getattr(args, name, None)
        if v is not None:
            body[name] = typed_pose(args, v)
    return body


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


def add_drives(p: argparse.ArgumentParser) -> None:
    """``--drives`` and ``--drives-config``: which drive node runs beside the service."""
    p.add_argument("--drives", choices=("sim", "canopen"), default="sim",
                   help="sim (default): the MuJoCo plant as simulated drives; canopen: the "
                   "CiA 402 master over CANopen with simulated CiA 402 drives on the same "
                   "plant (docs/drives.md)")  # fmt: skip
    p.add_argument("--drives-config", metavar="FILE",
                   help="canopen: DRIVES.toml (default: the shipped one)")  # fmt: skip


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


def add_frames(p: argparse.ArgumentParser) -> None:
    """``--tool`` and ``--work``: the request's frames, typed with --mm / --deg."""
    p.add_argument("--tool", nargs=6, type=float, metavar="V",
                   help="tool frame in platform coordinates [x y z roll pitch yaw] (its origin "
                   "is the pivot point)")  # fmt: skip
    p.add_argument("--work", nargs=6, type=float, metavar="V",
                   help="work frame in base coordinates [x y z roll pitch yaw]")  # fmt: skip
