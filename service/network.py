"""Zenoh session configuration shared by every networked ``prrs`` command.

Default: peer mode, multicast and gossip scouting off, the service listening on
``tcp/127.0.0.1:7447`` and the drives and clients connecting there, so nothing leaves the
machine unless a config file (JSON5) or ``--listen`` / ``--connect`` says otherwise.
Explicit flags override what the file says.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

import zenoh

from control.errors import PrrsError
from service.protocol import DEFAULT_ENDPOINT, DEFAULT_ROBOT_ID


class NetworkError(PrrsError):
    """Zenoh refused a configuration or a session (a bad config file, a refused link)."""

    code = "network"


def open_session(conf: zenoh.Config) -> zenoh.Session:
    """``zenoh.open`` with zenoh's errors as :class:`NetworkError` (a sentence, no trace)."""
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        raise NetworkError(f"zenoh could not open a session: {_first_line(exc)}") from None


def _first_line(exc: BaseException) -> str:
    # zenoh appends the Rust source location: a person needs the sentence only.
    return str(exc).split(" at /", 1)[0].strip()


def add_network_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot-id", default=DEFAULT_ROBOT_ID, help="robot id (key prefix prrs/ID)")
    p.add_argument("--zenoh-config", metavar="FILE", help="zenoh configuration file (JSON5)")
    p.add_argument("--listen", action="append", metavar="ENDPOINT", help="zenoh listen endpoint")
    p.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh connect endpoint")


def make_config(
    *,
    config_file: str | None = None,
    listen: Sequence[str] | None = None,
    connect: Sequence[str] | None = None,
    role: str = "client",
    wait_for_peers: bool = True,
) -> zenoh.Config:
    """A zenoh config for ``role`` "service" (listens) or "client" (connects).

    Without a file and without flags, the service listens on :data:`DEFAULT_ENDPOINT` and
    everything else connects to it. ``wait_for_peers=False`` (without a file): opening the
    session does not wait for its connections (zenoh's scouting delay, often the whole
    0.5 s of it), for a node that does not need them the moment it opens: the simulated
    drives, which publish all along, and a stack's recorder, which asks until it is answered.
    """
    try:
        conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    except zenoh.ZError as exc:
        raise NetworkError(f"zenoh config {config_file}: {_first_line(exc)}") from None
    if not config_file:
        conf.insert_json5("mode", json.dumps("peer"))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
        # A peer that connects before the other side listens (processes of a stack start
        # together) retries after 10 ms, then 1.5 times as long each time up to 50 ms, so
        # it finds the other side at most 50 ms late: zenoh's 1 s, then up to 4 s, is
        # longer than a stack's whole start-up (a service that takes seconds to warm up was
        # found up to 3 s after it listened; with a 0.5 s cap, up to 0.4 s). A refused
        # connect on loopback costs microseconds, 20 a second nothing.
        conf.insert_json5(
            "connect/retry",
            json.dumps({"period_init_ms": 10, "period_max_ms": 50, "period_increase_factor": 1.5}),
        )
        if listen is None and connect is None:
            if role == "service":
                listen = [DEFAULT_ENDPOINT]
            else:
                connect = [DEFAULT_ENDPOINT]
        if listen is None:
            listen = []  # clients and drives open no port of their own by default
        if not wait_for_peers:
            conf.insert_json5("scouting/delay", "0")
    if listen is not None:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect is not None:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return conf


def config_from_args(
    args: argparse.Namespace, role: str, *, wait_for_peers: bool = True
) -> zenoh.Config:
    return make_config(
        config_file=args.zenoh_config,
        listen=args.listen,
        connect=args.connect,
        role=role,
        wait_for_peers=wait_for_peers,
    )
