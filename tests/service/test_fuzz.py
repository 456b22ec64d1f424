"""Fuzzing every queryable of a running service (real processes, loopback) with random
bytes, random JSON, near-valid requests and type-confused ones (a valid request with one
value, at any depth, of another JSON type): each case gets exactly one reply with a
documented code other than ``internal`` (a bug), the stream keeps its rate, and no case
starts a motion it did not ask for. 5,000 cases in all, or ``PRRS_FUZZ_SCALE`` times as
many (``PRRS_FUZZ_SCALE=4``: 20,000). Most of the type confusion runs without a service,
in tests/planner/test_request.py (about 41,000 cases)."""

from __future__ import annotations

import copy
import json
import os
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from control import load_robot
from service.protocol import ERROR_CODES
from service.stack.launch import LocalStack

ROBOT = load_robot()
HOME = list(ROBOT.home.position)
QUERYABLES = ("motion", "check", "stop", "reset", "status")
#: Cases per test are these times PRRS_FUZZ_SCALE (the suite runs 1: about 2 minutes here).
SCALE = float(os.environ.get("PRRS_FUZZ_SCALE", "1"))
FUZZ = settings(
    max_examples=round(1250 * SCALE),  # per test; fewer for random bytes and JSON, which
    # the first checks (JSON, an object, a kind) answer
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    derandomize=True,
)


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LocalStack]:
    s = LocalStack(tmp_path_factory.mktemp("fuzz"))
    yield s
    s.close()


class Ledger:
    """What was sent and what came back, to check the stack afterwards."""

    def __init__(self) -> None:
        self.accepted: list[str] = []  # motion ids from ok replies to motion queries
        self.cases = 0


LEDGER = Ledger()


def _ask(stack: LocalStack, name: str, payload: bytes) -> dict[str, Any]:
    """Send one query; return its single reply (asserting there is exactly one)."""
    replies = list(stack.session.get(stack.keys[name], payload=payload, timeout=10.0))
    oks = [r.ok for r in replies if r.ok is not None]
    assert len(oks) == 1, f"{len(oks)} replies to {name} {payload[:80]!r}"
    msg: dict[str, Any] = json.loads(oks[0].payload.to_bytes())
    if msg.get("ok"):
        if name == "motion":
            LEDGER.accepted.append(msg["motion_id"])
    else:
        assert msg["error"]["code"] in ERROR_CODES, msg
        assert msg["error"]["code"] != "internal", f"{name} {payload[:200]!r}: {msg}"
        assert isinstance(msg["error"]["message"], str) and msg["error"]["message"]
    LEDGER.cases += 1
    return msg


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=20),
    lambda children: (
        st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=10), children, max_size=5)
    ),
    max_leaves=20,
)
names = st.sampled_from(QUERYABLES)
number = st.one_of(
    st.floats(-1.0, 1.0),
    st.sampled_from([1e308, -1e308, 1e-320, 0.0, -0.0]),
    st.integers(-(10**30), 10**30),
)
bad_number = st.sampled_from(
    ["NaN", "Infinity", "-Infinity", "1e400", "1" + "0" * 400, "true", '"0.1"', "null", "[]"]
)


@st.composite
def pose_json(draw: st.DrawFn) -> str:
    """A pose as JSON text, sometimes with a non-number or a missing/extra field."""
    p = [json.dumps(HOME[i] + draw(st.floats(-0.05, 0.05))) for i in range(3)]
    r = [json.dumps(draw(st.floats(-0.1, 0.1))) for _ in range(3)]
    if draw(st.booleans()):
        (p if draw(st.booleans()) else r)[draw(st.integers(0, 2))] = draw(bad_number)
    parts = [f'"position": [{", ".join(p)}]', f'"rpy": [{", ".join(r)}]']
    if draw(st.integers(0, 9)) == 0:
        parts.append('"quaternion": [1, 0, 0, 0]')
    if draw(st.integers(0, 9)) == 0:
        parts.pop(0)
    return "{" + ", ".join(parts) + "}"


@st.composite
def near_valid(draw: st.DrawFn) -> bytes:
    """Requests one mutation away from valid (or valid, rarely)."""
    kind = draw(st.sampled_from(['"ptp"', '"path"', '"fly"', "3", "null"]))
    fields = [f'"kind": {kind}']
    if draw(st.booleans()):
        fields.append(f'"target": {draw(pose_json())}')
    else:
        n = draw(st.sampled_from([0, 1, 2, 3, 65, 2000]))
        one = draw(pose_json())
        fields.append(f'"waypoints": [{", ".join([one] * n)}]')
    extra = draw(st.integers(0, 6))
    if extra == 0:
        fields.append(f'"speed": {draw(st.sampled_from(["0", "-1", "2", "NaN", "0.5", "true"]))}')
    elif extra == 1:
        fields.append(f'"tag": {draw(st.sampled_from(["1", "null", json.dumps("x" * 300), "[]"]))}')
    elif extra == 2:
        fields.append(f'"{draw(st.text(min_size=1, max_size=8).filter(str.isalpha))}": 1')
    elif extra == 3:
        fields.append('"start": {"position": [0, 0, -0.12]}')
    return ("{" + ", ".join(fields) + "}").encode()


finite = st.floats(allow_nan=False, allow_infinity=False)  # json.dumps writes Infinity
finite_json = st.recursive(
    st.none() | st.booleans() | st.integers() | finite | st.text(max_size=10),
    lambda children: (
        st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=8), children, max_size=3)
    ),
    max_leaves=8,
)
JSON_TYPES = {
    "null": st.none(),
    "boolean": st.booleans(),
    "number": st.integers() | finite,
    "string": st.text(max_size=10),
    "array": st.lists(finite_json, max_size=3),
    "object": st.dictionaries(st.text(max_size=8), finite_json, max_size=3),
}


def _json_type(v: Any) -> str:
    types = ((type(None), "null"), (bool, "boolean"), (int | float, "number"), (str, "string"),
             (list, "array"), (dict, "object"))  # fmt: skip
    return next(name for t, name in types if isinstance(v, t))


@st.composite
def type_confused(draw: st.DrawFn) -> tuple[bytes, str]:
    """A valid motion request with one place (at any depth) given a value of another JSON
    type, and the field the reply must name."""

    def pose() -> dict[str, Any]:
        return {"position": [HOME[i] + draw(st.floats(-0.02, 0.02)) for i in range(3)],
                "rpy": [draw(st.floats(-0.05, 0.05)) for _ in range(3)]}  # fmt: skip

    body: dict[str, Any] = {"kind": draw(st.sampled_from(["ptp", "path"]))}
    if body["kind"] == "ptp":
        body["target"] = pose()
    else:
        body["waypoints"] = [pose() for _ in range(draw(st.integers(1, 3)))]
    if draw(st.booleans()):
        body["speed"] = draw(st.floats(0.1, 1.0))
    if draw(st.booleans()):
        body["tag"] = draw(st.text(max_size=20))
    places: list[tuple[Any, ...]] = [()]
    for k, v in body.items():
        places.append((k,))
        if k == "target":
            places += [(k, f) for f in v] + [(k, f, i) for f in v for i in range(3)]
        elif k == "waypoints":
            for j, w in enumerate(v):
                places += [(k, j)] + [(k, j, f) for f in w] + [(k, j, f, i) for f in w
                                                               for i in range(3)]  # fmt: skip
    path = draw(st.sampled_from(places))
    old: Any = body
    for key in path:
        old = old[key]
    new = draw(JSON_TYPES[draw(st.sampled_from([t for t in JSON_TYPES if t != _json_type(old)]))])
    if path:
        out = copy.deepcopy(body)
        parent: Any = out
        for key in path[:-1]:
            parent = parent[key]
        parent[path[-1]] = new
    else:
        out = new
    if not path:
        field = "body"
    elif path[0] == "waypoints" and len(path) > 1:
        field = f"waypoints[{path[1]}]" + (f".{path[2]}" if len(path) > 2 else "")
    else:
        field = ".".join(str(k) for k in path[:2])
    return json.dumps(out).encode(), field


@settings(FUZZ, max_examples=round(750 * SCALE))
@given(name=names, payload=st.binary(max_size=3000))
def test_random_bytes(stack: LocalStack, name: str, payload: bytes) -> None:
    """Random bytes: exactly one reply with a documented code."""
    _ask(stack, name, payload)


@settings(FUZZ, max_examples=round(750 * SCALE))
@given(name=names, value=json_values)
def test_random_json(stack: LocalStack, name: str, value: Any) -> None:
    """Random JSON values: exactly one reply with a documented code."""
    _ask(stack, name, json.dumps(value).encode())


@FUZZ
@given(name=st.sampled_from(("motion", "check")), payload=near_valid())
def test_near_valid_requests(stack: LocalStack, name: str, payload: bytes) -> None:
    """One mutation from valid: exactly one reply; valid ones are accepted or planned."""
    _ask(stack, name, payload)


@settings(FUZZ, max_examples=round(1000 * SCALE))
@given(name=st.sampled_from(("motion", "check")), case=type_confused())
def test_type_confused_requests(stack: LocalStack, name: str, case: tuple[bytes, str]) -> None:
    """A valid request with one value of the wrong JSON type (a list or an object where a
    string or number belongs, at any depth): invalid_request naming that field."""
    payload, field = case
    msg = _ask(stack, name, payload)
    assert not msg["ok"] and msg["error"]["code"] == "invalid_request", msg
    assert msg["error"]["details"].get("field") == field, (payload[:200], msg)


@FUZZ
@given(
    name=st.sampled_from(("motion", "check")),
    case=st.sampled_from(["deep", "huge", "far", "singular", "high", "many"]),
    depth=st.integers(100, 200_000),
)
def test_hostile_requests(stack: LocalStack, name: str, case: str, depth: int) -> None:
    """Deep nesting, oversized bodies, unreachable and singular targets, 2,000 waypoints:
    one reply each, with the right code."""
    bodies = {
        "deep": b"[" * depth + b"]" * depth,
        "huge": b'{"kind": "ptp", "tag": "' + b"x" * (64 * 1024 + depth % 5000) + b'"}',
        "far": json.dumps({"kind": "ptp", "target": {"position": [0.0, 0.0, 0.5]}}).encode(),
        "singular": json.dumps(
            {"kind": "ptp", "target": {"position": [0.0, 0.17, -0.0], "rpy": [0.0, 0.0, 0.4]}}
        ).encode(),
        "high": json.dumps({"kind": "ptp", "target": {"position": [0.0, 0.0, 1e300]}}).encode(),
        "many": json.dumps({"kind": "path", "waypoints": [{"position": HOME}] * 2000}).encode(),
    }
    msg = _ask(stack, name, bodies[case])
    assert not msg["ok"]
    expect = {"deep": "invalid_request", "huge": "invalid_request", "many": "invalid_request"}
    if case in expect:
        assert msg["error"]["code"] == expect[case]
    else:  # a fault latched meanwhile (e.g. by an accepted fuzz motion) answers first
        assert msg["error"]["code"] in ("unreachable", "singular", "fault_active")


def test_after_the_fuzz_the_service_streamed_and_started_only_what_was_asked(
    stack: LocalStack,
) -> None:
    """Runs last in this module: the stream kept the drives' buffer full, every motion_started event
    belongs to an accepted motion request, and the service still answers."""
    assert LEDGER.cases >= round(5000 * SCALE)
    with stack._lock:
        started = [e["motion_id"] for e in stack.events if e["event"] == "motion_started"]
        msgs = list(stack.cmd)
        late = stack.feedback[-1]["late_samples"]
        brakes = stack.feedback[-1]["brakes"]
    assert set(started) <= set(LEDGER.accepted)
    assert len(started) == len(LEDGER.accepted)
    # The drives' own count of setpoints that reached them after their timestamp (this
    # process's receive times would also measure its own stalls while it generates cases).
    # The stream kept the drives' buffer full: every millisecond from the first setpoint
    # to the last is covered, and the drives never braked.
    t = stack.stream()["t"]
    span = t[-1] - t[0]
    assert np.diff(t).max() < 1.5e-3, np.diff(t).max()
    assert brakes == 0
    print(f"\nfuzz: {LEDGER.cases} cases, {len(msgs)} setpoint messages over {span:.1f} s, "
          f"{late} setpoints late at the drives")  # fmt: skip
    # Late setpoints are reported, not asserted: under this query load on a 2-core machine
    # they are many (measured by benchmarks/bench_load.py).
    status = stack.client.status()
    assert status["ok"]
