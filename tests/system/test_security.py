"""Who may move the robot: a zenoh router with mutual TLS, user/password authentication
and access control (the configs in ``deploy/``), with the service and the simulated drives
behind it as clients. Real processes on loopback; the certificates are made at test time by
``deploy/make-certs.sh`` (openssl), the passwords are random per run.

Roles (``deploy/router.json5``): an *operator* may query motion, check, stop, reset,
status, config (read and set), config/read and travel and read state and events; an
*observer* may only query status and config/read (the settings, read-only) and read state
and events. Nobody but the service may publish setpoints (``cmd``).
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from control import load_robot
from control.errors import PlanningFailedError
from service.client import Client, ServiceTimeoutError
from service.protocol import FaultActiveError, keys
from service.stack.launch import free_port

pytestmark = pytest.mark.skipif(
    shutil.which("openssl") is None,
    reason="openssl is not installed: the test certificates cannot be made",
)

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
USERS = ("prrs-service", "prrs-drives", "operator", "observer")
CONNECT_TIMEOUT_MS = 1500  # a refused link shows only as a connect timeout: keep it short
HOME = load_robot().home.position
TARGET = (HOME[0] + 0.01, HOME[1] + 0.04, HOME[2] + 0.005)
#: Faults of the robot stack under load (the drives' watchdog, a stalled plant), not of
#: security: the motion tests recover from them and try again.
DRIVE_FAULTS = ("drives_braked", "following_error", "feedback_lost")
SETTLED = 5e-6  # [m] following error of drives at rest (µm or less when nothing stalls)


def make_certs(out: Path, clients: tuple[str, ...]) -> None:
    """Run the deployment's own certificate script (so the test checks it too)."""
    subprocess.run(
        ["sh", str(DEPLOY / "make-certs.sh"), str(out), "router.example"],
        env={**os.environ, "CLIENTS": " ".join(clients)},
        check=True,
        capture_output=True,
        timeout=60,
    )


def write_config(template: str, path: Path, overrides: dict[str, Any]) -> Path:
    """A deploy/ template with some keys replaced, written where a process can read it.

    ``zenoh.Config`` prints as JSON, which is also JSON5, so templates are read and written
    by zenoh itself: what the test runs is exactly what the template says, plus overrides.
    """
    conf = zenoh.Config.from_file(str(DEPLOY / template))
    for key, value in overrides.items():
        conf.insert_json5(key, json.dumps(value))
    path.write_text(str(conf))
    return path


class SecureStack:
    """A router, the service and the drives as processes; operator and observer clients."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.certs = tmp / "certs"
        make_certs(self.certs, USERS)
        self.passwords = {u: secrets.token_urlsafe(16) for u in USERS}
        users = tmp / "users.txt"
        users.write_text("".join(f"{u}:{p}\n" for u, p in self.passwords.items()))
        users.chmod(0o600)
        self.port = free_port()
        self.endpoint = f"tls/127.0.0.1:{self.port}"
        self.robot_id = f"s{uuid.uuid4().hex[:8]}"
        self.keys = keys(self.robot_id)
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.argv: dict[str, tuple[str, ...]] = {}

        router = write_config("router.json5", tmp / "router.json5", {
            "listen/endpoints": [self.endpoint],
            "transport/link/tls/root_ca_certificate": str(self.certs / "ca.pem"),
            "transport/link/tls/listen_certificate": str(self.certs / "router.pem"),
            "transport/link/tls/listen_private_key": str(self.certs / "router.key"),
            "transport/auth/usrpwd/dictionary_file": str(users),
        })  # fmt: skip
        self._clients: list[Client] = []
        try:
            self._start_all(router)
        except BaseException:
            self.close()  # no processes left behind when the stack never came up
            raise

    def _start_all(self, router: Path) -> None:
        self.start("router", "router", "--zenoh-config", str(router))
        self._wait_listening()
        for which, template, user in (
            ("serve", "service.json5", "prrs-service"),
            ("sim", "drives.json5", "prrs-drives"),
        ):
            conf = write_config(template, self.tmp / template, self.client_overrides(user))
            self.start(which, which, "--robot-id", self.robot_id, "--zenoh-config", str(conf))
        self.operator = Client(robot_id=self.robot_id, config=self.config("operator"), timeout=5)
        self._clients.append(self.operator)
        self.observer = Client(robot_id=self.robot_id, config=self.config("observer"), timeout=2)
        self._clients.append(self.observer)
        self.states: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self._sub = self.operator.session.declare_subscriber(self.keys["state"], self._on_state)
        self.wait_ready()

    # ---- configs and processes -------------------------------------------------------

    def client_overrides(self, user: str, cert: str | None = None) -> dict[str, Any]:
        """Endpoint, CA, certificate ``cert`` (default: the user's own) and password."""
        cert = cert or user
        return {
            "connect/endpoints": [self.endpoint],
            "transport/link/tls/root_ca_certificate": str(self.certs / "ca.pem"),
            "transport/link/tls/connect_certificate": str(self.certs / f"{cert}.pem"),
            "transport/link/tls/connect_private_key": str(self.certs / f"{cert}.key"),
            "transport/auth/usrpwd/user": user,
            "transport/auth/usrpwd/password": self.passwords.get(user, "x"),
        }

    def config(self, role: str, **changes: Any) -> zenoh.Config:
        """The deploy/ config of ``role`` ("operator" or "observer") for this stack, with
        ``changes`` (slashes in keys written as "__") applied on top."""
        conf = zenoh.Config.from_file(str(DEPLOY / f"{role}.json5"))
        merged = {**self.client_overrides(role), "connect/timeout_ms": CONNECT_TIMEOUT_MS}
        merged.update({k.replace("__", "/"): v for k, v in changes.items()})
        for key, value in merged.items():
            conf.insert_json5(key, json.dumps(value))
        return conf

    def start(self, name: str, *argv: str) -> None:
        argv = argv or self.argv[name]
        self.argv[name] = argv
        log = open(self.tmp / f"{name}.log", "ab")
        self.procs[name] = subprocess.Popen(
            [sys.executable, "-m", "service.cli", *argv],
            stdout=log,
            stderr=subprocess.STDOUT,
            cwd=ROOT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )

    def _wait_listening(self, timeout: float = 20.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.procs["router"].poll() is not None:
                raise RuntimeError(f"router exited; see {self.tmp / 'router.log'}")
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
                return
            except OSError:
                time.sleep(0.1)
        raise TimeoutError(f"router not listening; see {self.tmp / 'router.log'}")

    def _on_state(self, sample: zenoh.Sample) -> None:
        msg = json.loads(sample.payload.to_bytes())
        msg["_received"] = time.monotonic()
        with self._lock:
            self.states.append(msg)

    # ---- waiting ---------------------------------------------------------------------

    def wait_ready(self, timeout: float = 60.0) -> dict[str, Any]:
        """Until the service answers with a measured pose, no fault, and the drives at
        rest where it commands them (after a reset they may still be settling).

        A fault here is the drives' watchdog, not security: the simulated drives start
        braked and, on a loaded 2-core machine, may brake again while three processes start
        up; the service then latches ``drives_braked`` until a reset, as it should.
        """
        deadline = time.monotonic() + timeout
        s: dict[str, Any] = {}
        while time.monotonic() < deadline:
            try:
                s = self.operator.status()
            except ServiceTimeoutError:  # the service is still starting
                time.sleep(0.1)  # (a denied query would come back at once: do not spin)
                continue
            err = s.get("following_error")
            if s.get("pose") is None or err is None:
                time.sleep(0.2)
            elif s["fault"] is None and s["mode"] == "idle" and np.abs(err).max() < SETTLED:
                return s
            elif s["mode"] == "fault":
                time.sleep(0.3)  # let the drives settle, then take over where they stand
                try:
                    self.operator.reset()
                except Exception:
                    pass
            else:
                time.sleep(0.1)
        alive = {name: p.poll() is None for name, p in self.procs.items()}
        raise TimeoutError(f"not ready (last status {s}, alive {alive}); logs in {self.tmp}")

    def ready(self) -> None:
        """A ready robot, whatever a fault of the drives left behind. A reset is enough
        when they braked at rest. When they braked mid-motion, or settled more than the
        drives' re-enable tolerance (1 mm) away from the hold, the service keeps holding
        where it commanded: every reset trips again on the following error, or the drives
        stay braked and ignore it. Then restart the service: a new one takes over from
        where the drives stand."""
        try:
            self.wait_ready(timeout=8.0)
        except TimeoutError:
            print("restarting the service to take over from the drives", file=sys.stderr)
            self.stop_process("serve")
            self.start("serve")
            self.wait_ready()

    def recover(self, why: str) -> None:
        """Back to a ready robot after a fault of the drives (see :meth:`ready`)."""
        print(f"recovering from a fault of the drives ({why})", file=sys.stderr)
        self.ready()

    def stop_process(self, name: str) -> None:
        p = self.procs.pop(name)
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=10)

    def events_since(self, t0: float) -> list[dict[str, Any]]:
        """The operator's events after monotonic time ``t0`` (the service's clock)."""
        return [e for e in self.operator.events() if e["t"] >= t0]

    def states_since(self, t0: float) -> list[dict[str, Any]]:
        with self._lock:
            return [s for s in self.states if s["_received"] >= t0]

    def close(self) -> None:
        try:
            for client in self._clients:
                client.close()  # also drops the state subscriber
        finally:
            for name in ("sim", "serve", "router"):
                if name in self.procs:
                    self.stop_process(name)


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SecureStack]:
    s = SecureStack(tmp_path_factory.mktemp("secure"))
    yield s
    s.close()


def _move_body() -> bytes:
    return json.dumps({"kind": "ptp", "target": {"position": list(TARGET)}}).encode()


def _pose(stack: SecureStack) -> np.ndarray:
    s = stack.operator.status()
    return np.asarray([*s["pose"]["position"], *s["pose"]["rpy"]])


# ---- the robot stack under load -------------------------------------------------------


class DriveFaultError(Exception):
    """The drives faulted (watchdog brake, following error, lost feedback): the robot stack on
    a loaded 2-core machine, with a router hop in the setpoint path, not what this file
    tests. The motion tests recover and try again."""


def _retry_on_drive_fault(stack: SecureStack, attempt: Callable[[], None], tries: int = 3) -> None:
    for k in range(tries):
        try:
            return attempt()
        except DriveFaultError as exc:
            if k == tries - 1:
                raise
            stack.recover(str(exc))


def _move(stack: SecureStack, target: tuple[float, float, float]) -> dict[str, Any]:
    """An operator's move at half speed (less following error when the machine stalls)."""
    try:
        return stack.operator.move(target, speed=0.5)
    except (FaultActiveError, PlanningFailedError) as exc:  # e.g. the service's own stop
        fault = stack.operator.status()["fault"]
        if fault is not None and fault["code"] in DRIVE_FAULTS:
            raise DriveFaultError(fault) from exc
        raise


def _held_still(stack: SecureStack, t0: float, before: np.ndarray) -> None:
    """No motion started since ``t0`` (the service's clock) and the measured pose is still
    ``before``. A fault of the drives meanwhile (which a forged setpoint, played, would
    also cause) raises :class:`DriveFaultError`: the caller tries again, and fails if
    it keeps happening."""
    events = stack.events_since(t0)
    assert not [e for e in events if e["event"] == "motion_started"], events
    for e in events:
        if e["event"] == "fault" and e["detail"]["code"] in DRIVE_FAULTS:
            raise DriveFaultError(e["detail"])
    assert np.abs(_pose(stack) - before).max() < 2e-5  # [m, rad]: the robot did not move


# ---- who cannot connect ------------------------------------------------------------------

BAD_LINKS = {
    "no user/password": {"transport__auth__usrpwd__user": None},
    "wrong password": {"transport__auth__usrpwd__password": "not-the-password"},
    "unknown user": {"transport__auth__usrpwd__user": "mallory"},
    "no client certificate": {
        "transport__link__tls__enable_mtls": False,
        "transport__link__tls__connect_certificate": None,
        "transport__link__tls__connect_private_key": None,
    },
    "certificate from another CA": "rogue",
    "plain tcp to the TLS port": "tcp",
}


@pytest.mark.parametrize("case", list(BAD_LINKS))
def test_a_client_without_valid_credentials_cannot_connect(
    stack: SecureStack, case: str, tmp_path: Path
) -> None:
    """Each bad link is refused: opening a client session fails within its connect timeout
    (the router says nothing more: a wrong password looks the same as a bad certificate)."""
    change = BAD_LINKS[case]
    if change == "rogue":  # a CA of its own, and a certificate for the same name "operator"
        make_certs(tmp_path / "rogue", ("operator",))
        rogue = tmp_path / "rogue" / "operator"
        change = {
            "transport__link__tls__root_ca_certificate": str(stack.certs / "ca.pem"),
            "transport__link__tls__connect_certificate": f"{rogue}.pem",
            "transport__link__tls__connect_private_key": f"{rogue}.key",
        }
    elif change == "tcp":
        change = {"connect__endpoints": [stack.endpoint.replace("tls/", "tcp/")]}
    assert isinstance(change, dict)
    conf = stack.config("operator", **change)
    t0 = time.monotonic()
    with pytest.raises(zenoh.ZError):
        zenoh.open(conf).close()
    assert time.monotonic() - t0 < CONNECT_TIMEOUT_MS / 1e3 + 5.0


def test_a_peer_without_credentials_gets_no_replies(stack: SecureStack) -> None:
    """A peer-mode session opens even when no link comes up, but it reaches nobody: no
    status reply, and its motion query moves nothing."""

    def attempt() -> None:
        stack.ready()
        t0, before = stack.operator.status()["t"], _pose(stack)
        conf = stack.config(
            "operator", mode="peer", listen__endpoints=[], transport__auth__usrpwd__user=None
        )
        with zenoh.open(conf) as peer:
            assert list(peer.get(stack.keys["status"], timeout=1.0)) == []
            assert list(peer.get(stack.keys["motion"], payload=_move_body(), timeout=1.0)) == []
        _held_still(stack, t0, before)

    _retry_on_drive_fault(stack, attempt)


def test_a_password_is_no_use_without_its_certificate(stack: SecureStack) -> None:
    """The operator's user name and password on the observer's certificate: the link comes
    up (both are valid) but matches no role, so the router drops everything it sends."""
    conf = stack.config(
        "operator",
        transport__link__tls__connect_certificate=str(stack.certs / "observer.pem"),
        transport__link__tls__connect_private_key=str(stack.certs / "observer.key"),
    )
    with Client(robot_id=stack.robot_id, config=conf, timeout=1.0) as mixed:
        with pytest.raises(ServiceTimeoutError):
            mixed.status()
        with pytest.raises(ServiceTimeoutError):
            mixed.request("motion", _move_body())


# ---- what an observer may do -------------------------------------------------------------


def test_an_observer_reads_state_but_cannot_move_the_robot(stack: SecureStack) -> None:
    """An observer gets status, state and events; its motion, check, stop and reset queries
    get no reply (also through a wildcard), its forged setpoints and its fake status
    queryable reach nobody, and the robot stays where it is."""
    stack.ready()
    got_state = threading.Event()
    sub = stack.observer.session.declare_subscriber(stack.keys["state"], lambda _: got_state.set())
    status = stack.observer.status()
    assert status["ok"] and status["pose"] is not None
    assert got_state.wait(5.0), "an observer must be able to watch the state"
    sub.undeclare()

    def attempt() -> None:
        stack.ready()
        t0, before, wall0 = stack.operator.status()["t"], _pose(stack), time.monotonic()
        for name in ("motion", "check", "stop", "reset"):
            a = time.monotonic()
            with pytest.raises(ServiceTimeoutError):
                stack.observer.request(name, _move_body())
            assert time.monotonic() - a < 3.0  # denied: no reply, and no hanging either
        wide = f"prrs/{stack.robot_id}/**"  # includes motion: the router must not let it through
        assert list(stack.observer.session.get(wide, payload=_move_body(), timeout=1.0)) == []

        # Setpoints straight to the drives, 4 mm off where they stand: only the service may
        # publish cmd, so the router drops these.
        q = np.asarray(stack.operator.status()["q"]) + 0.004
        now = time.monotonic()
        forged = {"seq": 10**9, "motion_id": None, "samples": [
            {"t": now + 0.01 + k * 1e-3, "q": q.tolist(), "qd": [0.0] * 6, "qdd": [0.0] * 6,
             "tau_ff": [0.0] * 6} for k in range(200)]}  # fmt: skip
        stack.observer.session.put(stack.keys["cmd"], json.dumps(forged).encode())
        # A queryable posing as the service's status: others must never hear from it.
        fake = stack.observer.session.declare_queryable(
            stack.keys["status"],
            lambda query: query.reply(query.key_expr, b'{"ok": true, "fake": 1}'),
        )
        time.sleep(0.5)
        got = stack.operator.session.get(stack.keys["status"], timeout=2.0)
        replies = [json.loads(r.ok.payload.to_bytes()) for r in got if r.ok]
        fake.undeclare()
        assert replies and not [r for r in replies if "fake" in r]

        _held_still(stack, t0, before)
        after = stack.operator.status()
        states = stack.states_since(wall0)
        # (A loaded host publishes fewer states than the 10 Hz at rest: two to compare.)
        assert len(states) >= 2 and {s["mode"] for s in states} == {"idle"}
        q_seen = np.asarray([s["q"] for s in states])
        assert np.ptp(q_seen, axis=0).max() < 2e-5
        assert after["mode"] == "idle" and after["fault"] is None

    _retry_on_drive_fault(stack, attempt)


def test_an_observer_reads_the_config_but_only_an_operator_sets_it(stack: SecureStack) -> None:
    """The soft limits: an operator sets them and an observer reads them (config/read); the
    observer's own set (or clear) on config and its travel query get no reply, and the box
    stays as the operator set it."""
    stack.ready()
    home = np.asarray(HOME)
    low = [*(home - 0.05), -0.2, -0.2, -0.2]
    high = [*(home + 0.05), 0.2, 0.2, 0.2]
    box = {"min": low, "max": high}
    try:
        assert stack.operator.set_soft_limits(low, high)["soft_limits"] == box
        assert stack.observer.config()["soft_limits"] == box
        for name, body in (
            ("config", {"soft_limits": None}),
            ("config", {}),
            ("travel", {"direction": [0, 1, 0, 0, 0, 0]}),
        ):
            a = time.monotonic()
            with pytest.raises(ServiceTimeoutError):
                stack.observer.request(name, body)
            assert time.monotonic() - a < 3.0
        assert stack.operator.config()["soft_limits"] == box
        assert stack.operator.request("config", {})["soft_limits"] == box
        assert stack.operator.travel([0, 1, 0, 0, 0, 0])["distance"] > 0.1
    finally:
        assert stack.operator.clear_soft_limits()["soft_limits"] is None
    assert stack.observer.config()["soft_limits"] is None


# ---- what an operator may do -------------------------------------------------------------


def _ended(stack: SecureStack, motion_id: str, timeout: float = 15.0) -> dict[str, Any]:
    """The event that ended the motion; a fault of the drives raises :class:`DriveFaultError`."""
    end = stack.operator.wait(motion_id, timeout=timeout)
    if end["event"] == "fault" and end["detail"]["code"] in DRIVE_FAULTS:
        raise DriveFaultError(end["detail"])
    return end


def test_only_an_operator_reaches_the_world_reset(stack: SecureStack) -> None:
    """``sim/reset`` is for operators: theirs reaches the drives, which refuse it on the
    wall clock with a reply; an observer's gets no reply at all."""
    stack.ready()
    key = stack.keys["sim_reset"]
    replies = list(stack.operator.session.get(key, payload=b"{}", timeout=5.0))
    answers = [json.loads(r.ok.payload.to_bytes()) for r in replies if r.ok]
    assert len(answers) == 1 and answers[0]["ok"] is False, answers
    assert answers[0]["error"]["details"]["field"] == "clock"
    assert list(stack.observer.session.get(key, payload=b"{}", timeout=1.0)) == []


def test_an_operator_moves_the_robot(stack: SecureStack) -> None:
    """An operator's motion runs to its end, and an observer sees it happen."""

    def attempt() -> None:
        stack.ready()
        reply = _move(stack, TARGET)
        assert reply["ok"] and reply["duration"] > 0
        end = _ended(stack, reply["motion_id"])
        assert end["event"] == "motion_finished", (end, stack.tmp)
        time.sleep(0.3)
        assert np.abs(_pose(stack)[:3] - np.asarray(TARGET)).max() < 5e-4
        seen = {
            e["event"] for e in stack.observer.events() if e.get("motion_id") == reply["motion_id"]
        }
        assert {"motion_started", "motion_finished"} <= seen

    _retry_on_drive_fault(stack, attempt)


def test_stop_stays_available_to_operators(stack: SecureStack) -> None:
    """Stop answers at rest, while a motion runs (also while an observer keeps sending
    denied motion queries) and while a stop is already running; the robot ends at rest."""

    def attempt() -> None:
        stack.ready()
        assert stack.operator.stop()["ok"]  # at rest
        stack.ready()
        _ended(stack, _move(stack, HOME)["motion_id"])
        move = _move(stack, (HOME[0], HOME[1] - 0.12, HOME[2]))
        assert move["duration"] > 0.4
        done = threading.Event()

        def flood() -> None:
            # Paced: a denied query comes back at once, so an unpaced loop would spin as
            # fast as the router can refuse, and on 2 cores starve the service and drives.
            while not done.wait(0.005):
                try:
                    stack.observer.request("motion", _move_body())
                except ServiceTimeoutError:
                    pass

        flooder = threading.Thread(target=flood, daemon=True)
        flooder.start()
        try:
            deadline = time.monotonic() + 2.0
            while stack.operator.status().get("motion_id") != move["motion_id"]:
                assert time.monotonic() < deadline, "the operator's motion did not start"
                time.sleep(0.02)
            time.sleep(0.1)  # well into the motion
            t = time.monotonic()
            stop = stack.operator.stop()
            latency = time.monotonic() - t
            again = stack.operator.stop()  # while the first stop runs (or just after it)
        finally:
            done.set()
            flooder.join(5)
        assert stop["ok"] and again["ok"] and latency < 1.0
        end = _ended(stack, move["motion_id"], timeout=5)
        assert end["event"] == "motion_replaced" and end["detail"]["by"] == "stop", end
        at_rest = again["starts_at"] + again["duration"]  # the service's clock
        deadline = time.monotonic() + 5
        while True:
            s = stack.operator.status()
            if s["fault"] is not None and s["fault"]["code"] in DRIVE_FAULTS:
                raise DriveFaultError(s["fault"])
            if (s["t"] > at_rest and s["mode"] == "idle") or time.monotonic() > deadline:
                break
            time.sleep(0.05)
        assert s["mode"] == "idle", (s, stack.events_since(move["starts_at"] - 1), stack.tmp)
        assert np.abs(np.asarray(s["q"]) - np.asarray(s["q_cmd"])).max() < 1e-3

    _retry_on_drive_fault(stack, attempt)


def test_only_an_operator_servos(stack: SecureStack) -> None:
    """servo/start and servo/stop answer operators only (an observer's get no reply), and
    the stream of targets reaches the service from operators only: an observer's message
    with the operator's own session is never received, and moves nothing."""

    def attempt() -> None:
        stack.ready()
        for name in ("servo_start", "servo_stop"):
            a = time.monotonic()
            with pytest.raises(ServiceTimeoutError):
                stack.observer.request(name, {})
            assert time.monotonic() - a < 3.0
        session = stack.operator.request("servo_start", {"timeout": 1.0})["session"]
        received = stack.operator.status()["servo"]["received"]
        t0, before = stack.operator.status()["t"], _pose(stack)
        off = {"position": [before[0], before[1] + 0.004, before[2]], "rpy": list(before[3:])}
        forged = json.dumps({"session": session, "seq": 1, "pose": off}).encode()
        for _ in range(5):
            stack.observer.session.put(stack.keys["servo"], forged)
        time.sleep(0.5)
        assert stack.operator.status()["servo"]["received"] == received
        _held_still(stack, t0, before)
        mine = json.dumps({"session": session, "seq": 1, "pose": {
            "position": list(before[:3]), "rpy": list(before[3:])}}).encode()  # fmt: skip
        deadline = time.monotonic() + 5.0
        while stack.operator.status()["servo"]["received"] == received:
            stack.operator.session.put(stack.keys["servo"], mine)
            assert time.monotonic() < deadline, "the operator's servo message never arrived"
            time.sleep(0.1)
        assert stack.operator.request("servo_stop", {})["session"] == session
        ended = [e for e in stack.events_since(t0) if e["event"] == "servo_ended"]
        deadline = time.monotonic() + 5.0
        while not ended and time.monotonic() < deadline:
            time.sleep(0.1)
            ended = [e for e in stack.events_since(t0) if e["event"] == "servo_ended"]
        assert ended and ended[-1]["detail"]["reason"] == "stopped"
        status = stack.operator.status()
        if status["fault"] is not None and status["fault"]["code"] in DRIVE_FAULTS:
            raise DriveFaultError(status["fault"])

    _retry_on_drive_fault(stack, attempt)
