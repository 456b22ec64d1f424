"""``prrs router``: a zenoh router in a Python process, for deployments through routers.

``zenohd`` is not packaged on PyPI or Debian, but a zenoh session opened in mode
``"router"`` runs the same Rust routing, with TLS, user/password authentication and access
control taken from its config (see ``deploy/router.json5`` and ``deploy/README.md``). So a
machine that has ``prrs`` installed can be the router without a separate build.

    prrs router --zenoh-config deploy/router.json5 [--listen tls/0.0.0.0:7447]
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import threading

import zenoh

from service.network import config_from_args, open_session

log = logging.getLogger("prrs.router")


def router_config(args: argparse.Namespace) -> zenoh.Config:
    """The config from ``--zenoh-config`` / ``--listen`` / ``--connect``, always in router
    mode: a file written for clients must not silently turn this process into one."""
    conf = config_from_args(args, "service")
    conf.insert_json5("mode", json.dumps("router"))
    return conf


def cmd_router(args: argparse.Namespace) -> int:
    """Run a zenoh router until SIGINT or SIGTERM."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    # zenoh's own log, filtered by RUST_LOG (default: warnings). The clients see only a
    # timeout, so this log is where a refusal is explained: refused certificates at WARN,
    # failed logins at DEBUG (zenoh_transport::unicast::establishment), denied messages at
    # TRACE (zenoh::net::routing::interceptor::access_control); see deploy/README.md.
    zenoh.init_log_from_env_or("warn")
    conf = router_config(args)
    acl = json.loads(conf.get_json("access_control"))
    if not acl.get("enabled"):
        # Allowed (a plain relay between sites is useful) but worth a line in the log:
        # without access control anyone who can connect may move the robot.
        log.warning("access control is disabled: every connected client may send motions")
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    with open_session(conf) as session:
        endpoints = json.loads(conf.get_json("listen/endpoints"))
        print(f"zenoh router {session.zid()} listening on {endpoints}", flush=True)
        while not done.is_set():
            done.wait(0.5)
    return 0
