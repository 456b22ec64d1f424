"""A service and simulated drives in real processes on loopback, with a client and a
recorder of everything published: what ``prrs demo``, the tests and the benchmarks run.

``prrs serve`` and ``prrs sim`` start as child processes of this one, each with its log
file; the service listens on its endpoint, the drives connect to it and listen on their
own (zenoh peers do not route for each other, so the recorder connects to both). With
``router=True`` a ``prrs router`` process is the one endpoint everyone connects to, as in
a deployment across machines (docs/deploy.md).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from control.errors import PrrsError
from service.realtime import die_with_parent
from service.stack.drive_nodes import drive_node_argv

# numpy, zenoh and the client are imported once the children are started (they take a
# second to boot, in which this process imports them): see LocalStack._start_all.
if TYPE_CHECKING:
    import numpy as np
    import zenoh


class StackFailedError(PrrsError):
    """A process of the stack died while it started."""

    code = "stack_failed"


def _wait_listening(endpoint: str, timeout: float = 60.0) -> None:
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as sock:
            if sock.connect_ex((host, int(port))) == 0:
                return
        time.sleep(0.005)
    raise TimeoutError(f"nothing listens on {endpoint} after {timeout:g} s")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def stamp(msg: dict[str, Any]) -> float:
    """The time a recorded message is stamped with: a setpoint batch's first sample's, any
    other's ``t`` (−inf when it has none: a malformed message a test published)."""
    samples = msg.get("samples")
    first = samples[0] if isinstance(samples, list) and samples else None
    t = first.get("t") if isinstance(first, dict) else msg.get("t")
    return float(t) if isinstance(t, int | float) and not isinstance(t, bool) else -math.inf


class LocalStack:
    """One service, one simulated robot, one client, one recorder (see the module)."""

    def __init__(
        self,
        tmp: Path,
        *,
        serve_args: tuple[str, ...] = (),
        sim_args: tuple[str, ...] = (),
        endpoint: str | None = None,
        robot_id: str | None = None,
        router: bool = False,
        clock: str = "wall",
        record: bool = True,
        drives: str = "sim",
        drives_config: str | None = None,
    ):
        """``clock="sim"`` runs both on the simulated clock (the drives run freely unless
        ``sim_args`` give ``--until``); ``record=False`` keeps no messages (long runs);
        ``drives="canopen"`` runs ``prrs canopen --simulate`` (the CiA 402 master and
        simulated CiA 402 drives, ``drives_config`` its DRIVES.toml) in place of
        ``prrs sim``, with the same ``sim_args``."""
        self.tmp = tmp
        tmp.mkdir(parents=True, exist_ok=True)
        self.endpoint = endpoint or f"tcp/127.0.0.1:{free_port()}"
        # Peers do not route for each other: the recorder also connects to the simulated
        # drives directly to see their feedback (the service's peers see only the service).
        self.sim_endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.router = router
        self.robot_id = robot_id or f"t{uuid.uuid4().hex[:8]}"
        self.clock, self.record = clock, record
        self.serve_args, self.sim_args = serve_args, sim_args
        self.drive_node = drive_node_argv(drives, drives_config)  # checked before any start
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.cmd: list[dict[str, Any]] = []
        self.events: list[dict[str, Any]] = []
        self.feedback: list[dict[str, Any]] = []
        self.states: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self._since = -math.inf  # messages stamped earlier are not kept (forget_before)
        try:
            self._start_all(tmp, router)
        except BaseException:  # nothing started may outlive a stack that never came up
            for which in list(self.procs):
                self.kill(which, signal.SIGKILL)
            raise

    def _start_all(self, tmp: Path, router: bool) -> None:
        if router:
            # Behind a router everyone is a zenoh client: a router does not forward
            # between peers (it expects peers to reach each other directly).
            self._client_conf = tmp / "client.json5"
            self._client_conf.write_text(
                json.dumps({"mode": "client", "connect": {"endpoints": [self.endpoint]}})
            )
            self.start("router")
            _wait_listening(self.endpoint)
        self.start("serve")
        self.start("sim")
        # Imported now, while the children boot (a second each), not before they start.
        import zenoh

        from service.client import Client
        from service.network import make_config
        from service.protocol import keys

        self.keys: dict[str, str] = keys(self.robot_id)
        listening = [self.endpoint] if router else [self.endpoint, self.sim_endpoint]
        for ep in listening:  # a peer does not retry a refused connect soon enough:
            _wait_listening(ep)  # open the recorder once all listen
        conf = (
            zenoh.Config.from_file(str(self._client_conf))
            if router
            else make_config(connect=listening, wait_for_peers=False)  # wait_ready asks
        )
        self.session = zenoh.open(conf)
        self._stores = {"cmd": self.cmd, "events": self.events, "feedback": self.feedback,
                        "state": self.states}  # fmt: skip
        self._subs = {
            k: self.session.declare_subscriber(self.keys[k], self._recorder(store))
            for k, store in (self._stores.items() if self.record else ())
        }
        self.client = Client(robot_id=self.robot_id, session=self.session, timeout=10.0)
        self.wait_ready()

    def _recorder(self, store: list[dict[str, Any]]) -> Callable[[zenoh.Sample], None]:
        from service.protocol import decode

        def on(sample: zenoh.Sample) -> None:
            msg = decode(sample.payload.to_bytes())
            msg["_received"] = time.monotonic()  # for lateness and jitter measurements
            with self._lock:
                if stamp(msg) >= self._since:
                    store.append(msg)

        return on

    # ---- what the stack saw ------------------------------------------------------------

    def seen(self, kind: str, since: int = 0) -> list[dict[str, Any]]:
        """A copy of the messages received on ``{ns}/<kind>`` ("cmd", "events",
        "feedback" or "state"), oldest first, from the ``since``-th on. Each carries
        ``_received``, this process's CLOCK_MONOTONIC when it came."""
        with self._lock:
            return self._stores[kind][since:]

    def count(self, kind: str) -> int:
        """How many messages of ``kind`` were received (an index for :meth:`seen`)."""
        with self._lock:
            return len(self._stores[kind])

    def latest(self, kind: str) -> dict[str, Any] | None:
        """The newest message of ``kind``, or None."""
        with self._lock:
            store = self._stores[kind]
            return store[-1] if store else None

    def forget_before(self, t: float) -> None:
        """Drop the messages stamped before time ``t`` [s] (a setpoint batch by its first
        sample), and keep none that comes later stamped before it: the old world's, after
        a world reset (:meth:`service.stack.runner.SimRun.reset_world`)."""
        with self._lock:
            self._since = t - 1e-9
            for store in self._stores.values():
                store[:] = [m for m in store if stamp(m) >= self._since]

    def stop_recording(self, *kinds: str) -> None:
        """Keep no more messages of ``kinds`` (a benchmark that must not parse a kHz of
        JSON in its own process while it measures the others)."""
        for kind in kinds:
            sub = self._subs.pop(kind, None)
            if sub is not None:
                sub.undeclare()

    # ---- processes -----------------------------------------------------------------------

    def start(self, which: str) -> None:
        """Start "serve", "sim" or (with ``router=True``) "router"."""
        if which == "router":
            net = ["--listen", self.endpoint]
        elif self.router:
            net = ["--zenoh-config", str(self._client_conf)]
        elif which == "serve":
            net = ["--listen", self.endpoint]
        else:
            net = ["--connect", self.endpoint, "--listen", self.sim_endpoint]
        extra = {"serve": self.serve_args, "sim": self.sim_args}.get(which, ())
        if which != "router":
            extra = ("--clock", self.clock, *extra)
        log = open(self.tmp / f"{which}.log", "ab")
        command = self.drive_node if which == "sim" else [which]
        self.procs[which] = subprocess.Popen(
            [sys.executable, "-m", "service.cli", *command, *self._id(which), *net, *extra],
            preexec_fn=die_with_parent,
            stdout=log,
            stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            start_new_session=True,  # Ctrl-C reaches the launcher, which stops them in order
        )

    def _id(self, which: str) -> list[str]:
        return [] if which == "router" else ["--robot-id", self.robot_id]

    def kill(self, which: str, sig: int = signal.SIGKILL) -> None:
        p = self.procs.pop(which)
        p.send_signal(sig)
        p.wait(timeout=10)

    def wait_ready(self, timeout: float = 90.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            dead = [w for w, p in self.procs.items() if p.poll() is not None]
            if dead:  # no use waiting for a process that is gone: say which, at once
                raise StackFailedError(
                    f"{', '.join(dead)} exited with status "
                    f"{', '.join(str(self.procs[w].returncode) for w in dead)} while the "
                    f"stack started; logs in {self.tmp}"
                )
            try:
                s = self.client.status()
                if s.get("pose") is not None and s.get("q_cmd") is not None:
                    return s
            except Exception:  # not answering yet (the client's session is still connecting)
                pass
            time.sleep(0.01)
        raise TimeoutError(f"stack not ready; logs in {self.tmp}")

    def wait_event(
        self, name: str, motion_id: str | None = None, timeout: float = 10.0
    ) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for e in self.seen("events"):
                if e["event"] == name and (motion_id is None or e["motion_id"] == motion_id):
                    return e
            time.sleep(0.01)
        raise TimeoutError(f"no {name} event for {motion_id}")

    def stream(self) -> dict[str, np.ndarray]:
        """The setpoints the drives play: each batch supersedes earlier samples from its
        first timestamp on. Also checks that seq strictly increases."""
        import numpy as np

        msgs = self.seen("cmd")
        seqs = [m["seq"] for m in msgs]
        if not all(b > a for a, b in itertools.pairwise(seqs)):
            raise RuntimeError("cmd seq did not strictly increase")
        t: list[float] = []
        rows: list[list[list[float]]] = []
        for m in msgs:
            first = m["samples"][0]["t"]
            while t and t[-1] >= first - 1e-9:
                t.pop()
                rows.pop()
            for s in m["samples"]:
                t.append(s["t"])
                rows.append([s["q"], s["qd"], s["qdd"], s["tau_ff"]])
        a = np.asarray(rows).reshape(-1, 4, 6)
        return {"t": np.asarray(t), "q": a[:, 0], "qd": a[:, 1], "qdd": a[:, 2], "tau_ff": a[:, 3]}

    def true_pose(self) -> tuple[np.ndarray, np.ndarray]:
        import numpy as np

        fb = self.latest("feedback")
        assert fb is not None, "no feedback from the simulated drives yet"
        return np.asarray(fb["true_position"]), np.asarray(fb["true_rotation"]).reshape(3, 3)

    def close(self) -> None:
        # All at once, then wait: each process takes its time to stop, in parallel.
        procs = [self.procs.pop(which) for which in list(self.procs)]
        for p in procs:
            p.send_signal(signal.SIGTERM)
        for p in procs:
            p.wait(timeout=10)
        for s in self._subs.values():
            s.undeclare()
        self.client.close()
        self.session.close()
