"""Fuzzing every queryable of a running service (real processes, loopback) with random
bytes, random JSON, near-valid requests, type-confused ones (a valid request with one
value, at any depth, of another JSON type) and extreme magnitudes (±1e308, ±1.7e308, the
subnormal 1e-320, -0.0 at any number of a valid body of every endpoint): each case gets
exactly one reply with a documented code other than ``internal`` (a bug), the stream
keeps its rate, and no case starts a motion it did not ask for. About 2,400 cases in all
(``PRRS_FUZZ_SCALE=0.4``, the suite's), or 6,000 per unit of ``PRRS_FUZZ_SCALE``
(``PRRS_FUZZ_SCALE=4``: 24,000, a soak of its own). The drives' own
queryable (``{ns}/sim/run``, on the simulated clock) is fuzzed on a stack of its own.
Most of the type confusion runs without a service, in tests/planner/test_request.py."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from control import load_robot
from control.errors import json_type
from service.protocol import ERROR_CODES
from service.stack.launch import LocalStack
from tests.json_bodies import OF_TYPE, Path, field_of, get, places, replaced

ROBOT = load_robot()
HOME = list(ROBOT.home.position)
QUERYABLES = ("motion", "check", "stop", "reset", "status", "recent", "config",
              "config_read", "travel")  # fmt: skip
#: Cases per test are these times PRRS_FUZZ_SCALE. The suite runs 0.4 (about 20 s here): the
#: same validation meets 12,000 type-confused bodies in-process (tests/planner/test_request.py),
#: and what only the network shows (one reply each, nothing started) needs fewer cases.
SCALE = float(os.environ.get("PRRS_FUZZ_SCALE", "0.4"))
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
#: Magnitudes at the edges of a double: the largest, beyond the ranges; the subnormal and
#: the negative zero, inside them.
EXTREMES = [1e308, -1e308, 1.7e308, -1.7e308, 1e-320, -0.0]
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


@st.composite
def type_confused(draw: st.DrawFn) -> tuple[bytes, str]:
    """A valid motion request with one place (at any depth) given a value of another JSON
    type, and the field the reply must name."""

    def pose() -> dict[str, Any]:
        return {"position": [HOME[i] + draw(st.floats(-0.02, 0.02)) for i in range(3)],
                "rpy": [draw(st.floats(-0.05, 0.05)) for _ in range(3)]}  # fmt: skip

    body = draw(motion_bodies(pose))
    path = draw(st.sampled_from(places(body)))
    old = json_type(get(body, path))
    new = draw(OF_TYPE[draw(st.sampled_from([t for t in OF_TYPE if t != old]))])
    return json.dumps(replaced(body, path, new)).encode(), field_of(path)


@st.composite
def motion_bodies(draw: st.DrawFn, pose: Any) -> dict[str, Any]:
    """A valid motion body of any kind, with any of its optional fields."""
    body: dict[str, Any] = {"kind": draw(st.sampled_from(["ptp", "path", "trajectory"]))}
    if body["kind"] == "ptp":
        body["target"] = pose()
        if draw(st.booleans()):
            body["relative"] = draw(st.booleans())
    elif body["kind"] == "path":
        body["waypoints"] = [pose() for _ in range(draw(st.integers(1, 3)))]
    else:
        n = draw(st.integers(2, 3))
        body["times"] = [0.0, 0.1, 0.2][:n]
        body["poses"] = [pose() for _ in range(n)]
    for frame in ("tool", "work"):
        if draw(st.booleans()):
            body[frame] = {"position": [draw(st.floats(-0.05, 0.05)) for _ in range(3)],
                           "rpy": [draw(st.floats(-0.05, 0.05)) for _ in range(3)]}  # fmt: skip
    if body["kind"] != "trajectory" and draw(st.booleans()):
        body["speed"] = draw(st.floats(0.1, 1.0))
    if draw(st.booleans()):
        body["tag"] = draw(st.text(max_size=20))
    return body


def numbers(value: Any) -> list[Path]:
    """The places of a JSON value that hold a number (not a boolean)."""
    return [p for p in places(value) if json_type(get(value, p)) == "number"]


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
    expect = {"deep": "invalid_request", "huge": "invalid_request", "many": "invalid_request",
              "high": "invalid_request"}  # fmt: skip
    if case in expect:
        assert msg["error"]["code"] == expect[case]
    else:  # a fault latched meanwhile (e.g. by an accepted fuzz motion) answers first
        assert msg["error"]["code"] in ("unreachable", "singular", "fault_active")


def _near_home() -> dict[str, Any]:
    return {"position": [HOME[0], HOME[1] + 0.01, HOME[2]], "rpy": [0.0, 0.0, 0.01]}


#: A valid body of every endpoint that takes numbers (motion bodies are drawn apart).
NUMERIC_BODIES: dict[str, dict[str, Any]] = {
    "config": {"soft_limits": {"min": [-0.1, -0.3, -0.3, -0.2, -0.2, -0.2],
                               "max": [0.1, 0.3, 0.0, 0.2, 0.2, 0.2]}},
    "travel": {"direction": [0.0, 1.0, 0.0, 0.0, 0.0, 0.1], "from": _near_home()},
    "recent": {"since": 3},
}  # fmt: skip


@st.composite
def extreme_magnitudes(draw: st.DrawFn) -> tuple[str, dict[str, Any], Path]:
    """A valid body of any endpoint with one of its numbers an extreme magnitude."""
    name = draw(st.sampled_from(["motion", "check", "check", *NUMERIC_BODIES]))
    if name in NUMERIC_BODIES:
        body = NUMERIC_BODIES[name]
    else:

        def pose() -> dict[str, Any]:
            return {"position": [HOME[i] + draw(st.floats(-0.02, 0.02)) for i in range(3)],
                    "rpy": [draw(st.floats(-0.05, 0.05)) for _ in range(3)]}  # fmt: skip

        body = draw(motion_bodies(pose))
    path = draw(st.sampled_from(numbers(body)))
    return name, replaced(body, path, draw(st.sampled_from(EXTREMES))), path


@settings(FUZZ, max_examples=round(1000 * SCALE))
@given(case=extreme_magnitudes())
def test_extreme_magnitudes(stack: LocalStack, case: tuple[str, dict[str, Any], Path]) -> None:
    """±1e308 and ±1.7e308 anywhere a number stands are beyond every range: invalid_request
    naming the field and its range (``since``, an event number, has none); the subnormal
    1e-320 and -0.0 get any documented reply but ``internal``. Exactly one reply each."""
    name, body, path = case
    value = get(body, path)
    msg = _ask(stack, name, json.dumps(body).encode())
    if abs(value) > 1e300:
        assert not msg["ok"] and msg["error"]["code"] == "invalid_request", (body, msg)
        details = msg["error"]["details"]
        assert details.get("field") == field_of(path), (body, msg)
        assert path == ("since",) or "range" in details, (body, msg)
    if name == "config" and msg["ok"]:
        _ask(stack, "config", b'{"soft_limits": null}')  # later cases move without a box


@pytest.mark.parametrize(
    ("name", "body", "field"),
    [
        ("check", {"kind": "trajectory", "times": [0, 0.2, 0.4, 0.6, 0.8],
                   "poses": [{"position": [-1e308, 0, -0.1282], "rpy": [0, 0, 0]}] * 5},
         "poses[0].position"),
        ("motion", {"kind": "ptp", "target": {"position": HOME},
                    "tool": {"position": [0, 0, 1e308], "rpy": [0, 0, 0]}}, "tool.position"),
    ],
)  # fmt: skip
def test_the_two_holes_are_closed(
    stack: LocalStack, name: str, body: dict[str, Any], field: str
) -> None:
    """A check whose refusal once carried an infinite distance (no reply at all: the reply
    could not be encoded) and a motion whose tool offset once made the SVD fail
    (``internal``): both are invalid_request naming the field and the range."""
    msg = _ask(stack, name, json.dumps(body).encode())
    assert msg["error"]["code"] == "invalid_request", msg
    assert msg["error"]["details"] == {"field": field, "range": [-10.0, 10.0]}, msg


def test_after_the_fuzz_the_service_streamed_and_started_only_what_was_asked(
    stack: LocalStack,
) -> None:
    """Runs last in this module: the stream kept the drives' buffer full, every motion_started event
    belongs to an accepted motion request, and the service still answers."""
    assert LEDGER.cases >= round(6000 * SCALE)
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


# ---- the drives' queryable on the simulated clock ---------------------------------------


@pytest.fixture(scope="module")
def sim_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LocalStack]:
    s = LocalStack(tmp_path_factory.mktemp("fuzz-sim"), clock="sim", record=False)
    yield s
    s.close()


not_true = st.one_of(st.just(False), json_values.filter(lambda v: v is not True))


@settings(FUZZ, max_examples=round(300 * SCALE))
@given(
    body=st.one_of(
        st.binary(max_size=200),
        json_values.map(lambda v: json.dumps(v).encode()),
        st.fixed_dictionaries(
            {"until": st.one_of(st.sampled_from(EXTREMES), json_values)},
            optional={"wait": not_true},
        ).map(lambda d: json.dumps(d).encode()),
    )
)
def test_sim_run_gets_one_reply_whatever_the_body(sim_stack: LocalStack, body: bytes) -> None:
    """``{ns}/sim/run``: random bytes and JSON, extreme budgets, wrong types: exactly one
    reply, documented, never ``internal``; a budget beyond its range names it. (``wait``
    is never true here: a budget far ahead would wait for it.)"""
    msg = _ask(sim_stack, "sim_run", body)
    try:
        d = json.loads(body)
    except ValueError:
        return
    if not isinstance(d, dict) or set(d) - {"until", "wait"} or d.get("wait", False) is not False:
        return  # refused for its shape first
    until = d.get("until")
    if isinstance(until, float) and abs(until) > 1e300:
        assert msg["error"]["details"] == {"field": "until", "range": [0.0, 1e6]}, msg


@settings(FUZZ, max_examples=round(100 * SCALE))
@given(body=st.one_of(st.binary(max_size=200), json_values.map(lambda v: json.dumps(v).encode())))
def test_sim_reset_refuses_every_body_but_the_empty_one(sim_stack: LocalStack, body: bytes) -> None:
    """``{ns}/sim/reset`` takes ``{}`` (or nothing) only: anything else gets one reply,
    ``invalid_request``, and the world goes on as it was (its origin stays at 0)."""
    try:
        empty = json.loads(body) == {} if body.strip() else True
    except ValueError:
        empty = False
    if empty:
        return
    before = _ask(sim_stack, "sim_run", b"{}")
    msg = _ask(sim_stack, "sim_reset", body)
    assert msg["ok"] is False and msg["error"]["code"] == "invalid_request", msg
    assert _ask(sim_stack, "sim_run", b"{}")["origin"] == before["origin"] == 0.0


def test_a_refused_budget_ends_its_query_at_once(sim_stack: LocalStack) -> None:
    """A refusal finalizes its query with the reply: the asker's get returns then, not at
    its timeout (left to the garbage collector, a refused query's get took its whole
    10 s, which made the fuzzing above take an hour)."""
    for body in (b"\xff", b'{"until": 1e308}', b'{"wait": 3}'):
        t0 = time.monotonic()
        replies = list(sim_stack.session.get(sim_stack.keys["sim_run"], payload=body, timeout=20.0))
        assert time.monotonic() - t0 < 10.0, body
        assert [r.ok is not None for r in replies] == [True], body


def test_after_the_sim_run_fuzz_time_still_runs(sim_stack: LocalStack) -> None:
    """Lifting the budget lets the drives run again, and the service follows."""
    _ask(sim_stack, "sim_run", b'{"until": null}')
    t0 = sim_stack.client.status()["t"]
    deadline = time.monotonic() + 10.0
    while sim_stack.client.status()["t"] <= t0 + 0.05:
        assert time.monotonic() < deadline, "simulated time did not advance"
        time.sleep(0.05)
