"""The ``prrs`` command line: ``prrs COMMAND [flags]`` (``python -m service.cli`` too).

The commands come in three groups, one module each: :mod:`~service.cli.offline` (the robot
model and the planner, no service needed), :mod:`~service.cli.processes` (the service, the
simulated drives, a router, headless runs, the demo) and :mod:`~service.cli.requests`
(asking a running service). What they share is :mod:`~service.cli.arguments`.

JSON in and out is SI (m, rad). ``--mm`` and ``--deg`` change only what a person types and
the tables printed for people; ``--json`` output stays SI whatever the flags.
"""

from __future__ import annotations

import os
import signal
import sys


def _quit(signum: int, frame: object) -> None:
    sys.exit(128 + signum)


# A Ctrl-C or SIGTERM while the imports below run (about a second) ends the process quietly;
# main() then turns both into KeyboardInterrupt, which unwinds and is caught there.
signal.signal(signal.SIGINT, _quit)
signal.signal(signal.SIGTERM, _quit)

import argparse  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from typing import Any  # noqa: E402

from control import PrrsError  # noqa: E402
from service.cli.arguments import print_json  # noqa: E402
from service.cli.canopen import add_canopen_command  # noqa: E402
from service.cli.offline import add_offline_commands  # noqa: E402
from service.cli.processes import add_process_commands  # noqa: E402
from service.cli.requests import add_request_commands  # noqa: E402


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="prrs", description="6-PRRS parallel robot motion control")
    sub = ap.add_subparsers(dest="command", required=True)
    add_offline_commands(sub)
    add_process_commands(sub)
    add_canopen_command(sub)
    add_request_commands(sub)
    return ap


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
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
