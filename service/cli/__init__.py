"""The ``prrs`` command line: ``prrs COMMAND [flags]`` (``python -m service.cli`` too).

The commands come in five groups, one module each: :mod:`~service.cli.offline` (the robot
model and the planner, no service needed), :mod:`~service.cli.processes` (the service, the
simulated drives, a router, headless runs, the demo), :mod:`~service.cli.canopen` (the
CiA 402 master over CANopen), :mod:`~service.cli.requests` (asking a running service) and
:mod:`~service.cli.servo` (streaming targets to it). What they share is
:mod:`~service.cli.arguments`.

JSON in and out is SI (m, rad). ``--mm`` and ``--deg`` change only what a person types and
the tables printed for people; ``--json`` output stays SI whatever the flags.
"""

from __future__ import annotations

import os
import signal
import sys


def _quit(signum: int, frame: object) -> None:
    sys.exit(128 + signum)


# A Ctrl-C or SIGTERM while the imports of the command run ends the process quietly; main()
# then turns both into KeyboardInterrupt, which unwinds and is caught there.
signal.signal(signal.SIGINT, _quit)
signal.signal(signal.SIGTERM, _quit)

import argparse  # noqa: E402
import importlib  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from typing import Any  # noqa: E402

from control.errors import PrrsError  # noqa: E402
from service.cli.arguments import print_json  # noqa: E402

#: Every command, in the order ``prrs --help`` lists them: its module in :mod:`service.cli`
#: (whose ``ARGUMENTS`` add its arguments and its function) and its line of help. Only the
#: module of the command that runs is imported: a process of a stack pays for no other's
#: imports, and ``prrs run`` starts its children before it imports numpy or zenoh.
COMMANDS: dict[str, tuple[str, str]] = {
    "robot": ("offline", "show the loaded robot description"),
    "ik": ("offline", "complete inverse kinematics of one pose"),
    "fk": ("offline", "forward kinematics of six slider positions"),
    "workspace": ("offline", "workspace slice picture and travel along a direction"),
    "plan": ("offline", "plan a motion request offline (no robot moves)"),
    "paper-cases": ("offline", "the paper's two cases: forces of both models"),
    "inspect": ("offline", "summary of a recording of `prrs serve --rerun-save`"),
    "serve": ("processes", "run the motion service"),
    "sim": ("processes", "run the MuJoCo plant as simulated drives"),
    "canopen": ("canopen", "the CiA 402 master over CANopen (--simulate: simulated drives)"),
    "run": ("processes", "run a script headless on the simulated clock"),
    "router": ("processes", "a zenoh router (TLS, authentication, access control: deploy/)"),
    "demo": ("processes", "the main demo: service, simulated robot, client, rerun"),
    "move": ("requests", "point-to-point move, waits with a progress bar"),
    "check": ("requests", "plan and validate a motion; nothing moves"),
    "path": ("requests", "a smooth path through waypoints from a JSON file"),
    "trajectory": ("requests", "a timed trajectory from a CSV file, waits like move"),
    "config": ("requests", "the service's settings; set or clear the soft limits"),
    "travel": ("requests", "how far the platform can go along a direction"),
    "stop": ("requests", "jerk-limited stop from whatever state"),
    "reset": ("requests", "clear a fault after a stop"),
    "status": ("requests", "the service's state and fault"),
    "watch": ("requests", "live state and events"),
    "servo": ("servo", "stream a CSV file of targets to servo mode"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``prrs`` parser: every command listed, with the arguments of ``command`` only
    (None: of every command)."""
    ap = argparse.ArgumentParser(prog="prrs", description="6-PRRS parallel robot motion control")
    sub = ap.add_subparsers(dest="command", required=True)
    for name, (module, helptext) in COMMANDS.items():
        p = sub.add_parser(name, help=helptext)
        if command is None or command == name:
            importlib.import_module(f"service.cli.{module}").ARGUMENTS[name](p)
    return ap


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    program = argv is None  # this process's own command line, not a caller's list
    argv = sys.argv[1:] if argv is None else list(argv)
    # The command is the first word that is no flag (``prrs`` itself has only --help).
    command = next((a for a in argv if not a.startswith("-")), "")
    args = build_parser(command).parse_args(argv)
    code = _run(args)
    if program and args.command == "run":
        # Its children are stopped and its session closed (SimRun's exit), its report is
        # printed: what is left is the interpreter's teardown of zenoh, numpy and the
        # rest (0.1 s), which nothing needs. A caller's main([...]) returns as ever.
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        except OSError:  # a closed pipe: Python reports it on the way out, as it always did
            return code
        os._exit(code)
    return code


def _run(args: argparse.Namespace) -> int:
    """The command's exit status; an error it raises becomes a message and a status."""
    # SIGTERM unwinds like a Ctrl-C (the finally blocks close sessions, recorders and
    # children) until a command that waits for a signal installs its own handlers; neither
    # prints a traceback.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `prrs ik --json ... | head`: the reader has all it wanted
        # Python would report the pipe again when it flushes stdout on the way out.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE  # what a shell reports for a tool the pipe stopped
    except (PrrsError, TimeoutError) as exc:
        if not isinstance(exc, PrrsError):
            exc = PrrsError(str(exc))
        if getattr(args, "json", False):
            print_json({"ok": False, "error": exc.to_dict()})
        else:
            print(f"prrs: error [{exc.code}]: {exc.message}", file=sys.stderr)
        return 2 if exc.code == "invalid_request" else 1
