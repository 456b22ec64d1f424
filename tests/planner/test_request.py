"""Motion request validation: every malformed body is one specific invalid_request."""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control import InvalidRequestError
from control.errors import json_type
from control.pose import ANGLE_RANGE, POSITION_RANGE
from planner.request import (
    MAX_BODY_BYTES,
    MAX_DURATION,
    MAX_POSES,
    MAX_TAG_LENGTH,
    MAX_TRAJECTORY_BODY_BYTES,
    MAX_WAYPOINTS,
    MIN_SPEED,
    parse_request,
)
from planner.soft_limits import SoftLimits
from tests.json_bodies import OF_TYPE, Path, field_of, get, places, replaced

POSE = {"position": [0.0, 0.05, -0.12], "rpy": [0.0, 0.0, 0.02]}


def test_valid_requests_parse() -> None:
    """ptp and path bodies with optional speed, tag and start parse into the request."""
    r = parse_request(json.dumps({"kind": "ptp", "target": POSE, "speed": 0.5, "tag": "x"}))
    assert r.kind == "ptp" and r.speed == 0.5 and r.tag == "x" and r.target is not None
    r = parse_request({"kind": "path", "waypoints": [POSE, POSE], "start": POSE})
    assert len(r.waypoints) == 2 and r.start is not None and r.speed == 1.0


@pytest.mark.parametrize(
    ("body", "field"),
    [
        (b"{not json", "body"),
        (b"\xff\xfe", "body"),
        (b"[1, 2]", "body"),
        (b'{"kind": "ptp", "target": {"position": [NaN, 0, 0]}}', "body"),
        (b'{"kind": "ptp", "target": {"position": [Infinity, 0, 0]}}', "body"),
        (b'{"kind": "ptp", "target": {"position": [1e400, 0, 0]}}', "target.position"),
        (
            b'{"kind": "ptp", "target": {"position": [1' + b"0" * 400 + b", 0, 0]}}",
            "target.position",
        ),
        (b'{"kind": "ptp", "target": {"position": [true, 0, 0]}}', "target.position"),
        (b'{"kind": "ptp", "target": {"position": [0, 0]}}', "target.position"),
        (
            b'{"kind": "ptp", "target": {"position": [0, 0, 0], "quat": [1, 0, 0, 0]}}',
            "target.quat",
        ),
        (b'{"kind": "ptp", "target": {"position": [0, 0, 0]}, "tag": null}', "tag"),
        (b'{"kind": [], "target": {"position": [0, 0, 0]}}', "kind"),
        (b'{"kind": {"a": 1}, "target": {"position": [0, 0, 0]}}', "kind"),
        (b'{"kind": "ptp", "target": [[0, 0, 0]]}', "target"),
        (b'{"kind": "path", "waypoints": [{"position": [0, 0, 0]}, []]}', "waypoints[1]"),
        (b'{"kind": "jump", "target": {}}', "kind"),
        (b'{"target": {"position": [0, 0, 0]}}', "kind"),
        (b'{"kind": "ptp"}', "target"),
        (b'{"kind": "ptp", "target": {"position": [0, 0, 0]}, "speed": 0}', "speed"),
        (b'{"kind": "ptp", "target": {"position": [0, 0, 0]}, "speed": 1.5}', "speed"),
        (b'{"kind": "ptp", "target": {"position": [0, 0, 0]}, "speed": "fast"}', "speed"),
        (b'{"kind": "ptp", "target": {"position": [0, 0, 0]}, "velocity": 1}', "velocity"),
        (b'{"kind": "ptp", "target": {"position": [0, 0, 0]}, "tag": 5}', "tag"),
        (b'{"kind": "path", "waypoints": []}', "waypoints"),
        (b'{"kind": "path", "waypoints": {}}', "waypoints"),
        (b'{"kind": "path", "target": {"position": [0, 0, 0]}}', "target"),
        (b"[" * 100_000 + b"]" * 100_000, "body"),
    ],
)
def test_malformed_bodies_are_specific_invalid_requests(body: bytes, field: str | None) -> None:
    """Each malformed body raises InvalidRequestError (code invalid_request) naming the field."""
    with pytest.raises(InvalidRequestError) as err:
        parse_request(body)
    assert err.value.code == "invalid_request"
    if field is not None:
        assert err.value.details.get("field") == field, err.value.message


def test_oversized_body_and_too_many_waypoints_are_refused() -> None:
    """Bodies over the size limit and paths over the waypoint limit are refused, with numbers."""
    with pytest.raises(InvalidRequestError, match="over the limit"):
        parse_request(b" " * (MAX_BODY_BYTES + 1))
    body = {"kind": "path", "waypoints": [POSE] * (MAX_WAYPOINTS + 1)}
    with pytest.raises(InvalidRequestError, match=str(MAX_WAYPOINTS)):
        parse_request(body)


def test_frames_relative_moves_and_timed_trajectories_parse() -> None:
    """tool, work, relative and a trajectory's times and poses reach the request; a
    trajectory takes no speed; relative is a ptp's only; soft limits come from no body."""
    r = parse_request({"kind": "ptp", "target": POSE, "relative": True, "tool": POSE})
    assert r.relative and r.tool is not None and r.work is None
    assert r.to_dict()["relative"] is True and r.to_dict()["tool"] == POSE
    body = {"kind": "trajectory", "times": [0, 0.5], "poses": [POSE, POSE], "work": POSE}
    r = parse_request(json.dumps(body))
    assert r.times == (0.0, 0.5) and len(r.poses) == 2 and r.work is not None
    assert r.to_dict(poses=False) == {"kind": "trajectory", "n_poses": 2, "work": POSE}
    assert parse_request(r.to_dict()).to_dict() == r.to_dict()
    for bad, field in (
        ({**body, "speed": 0.5}, "speed"),
        ({**body, "relative": True}, "relative"),
        ({"kind": "path", "waypoints": [POSE], "relative": False}, "relative"),
        ({"kind": "ptp", "target": POSE, "relative": 1}, "relative"),
        ({"kind": "ptp", "target": POSE, "soft_limits": None}, "soft_limits"),
        ({**body, "poses": [POSE]}, "poses"),
        ({**body, "times": [0]}, "times"),
        ({**body, "times": [0, True]}, "times[1]"),
        ({**body, "poses": [POSE, {"position": [0, 0]}]}, "poses[1].position"),
    ):
        with pytest.raises(InvalidRequestError) as err:
            parse_request(bad)
        assert err.value.details["field"] == field, err.value.message


def test_a_trajectory_of_the_most_poses_fits_its_body_limit() -> None:
    """100,000 poses in full precision fit MAX_TRAJECTORY_BODY_BYTES; another kind's body
    over MAX_BODY_BYTES is still refused, and a trajectory of more poses too."""
    import planner.timed

    assert MAX_POSES == planner.timed.MAX_POSES
    x = 0.123456789012345678
    pose = {"position": [x, -x, -x], "rpy": [x / 7, -x / 7, x / 3]}
    dt = 0.001
    body = {"kind": "trajectory", "times": [round(k * dt, 3) for k in range(MAX_POSES)],
            "poses": [pose] * MAX_POSES, "tool": pose, "work": pose}  # fmt: skip
    raw = json.dumps(body).encode()
    assert MAX_BODY_BYTES < len(raw) < MAX_TRAJECTORY_BODY_BYTES / 1.5
    assert len(parse_request(raw).poses) == MAX_POSES
    big = json.dumps(
        {"kind": "path", "waypoints": [POSE], "tag": "x" * 100, "pad": " " * MAX_BODY_BYTES}
    )
    with pytest.raises(InvalidRequestError, match="only a trajectory") as err:
        parse_request(big)
    assert err.value.details["field"] == "body"
    over = {**body, "times": [*body["times"], 100.0], "poses": [pose] * (MAX_POSES + 1)}
    with pytest.raises(InvalidRequestError) as err:
        parse_request(json.dumps(over))
    assert err.value.details["field"] == "times"


@pytest.mark.parametrize(
    ("value", "field"),
    [
        (5, "soft_limits"),
        ([], "soft_limits"),
        ({"min": [0] * 6}, "soft_limits.max"),
        ({"min": [0] * 6, "max": [1] * 6, "x": 1}, "soft_limits.x"),
        ({"min": [0] * 5, "max": [1] * 6}, "soft_limits.min"),
        ({"min": [0] * 6, "max": [1, 1, "1", 1, 1, 1]}, "soft_limits.max[2]"),
        ({"min": [0] * 6, "max": [1, 1, 1, 1, None, 1]}, "soft_limits.max[4]"),
        ({"min": [0, 2, 0, 0, 0, 0], "max": [1] * 6}, "soft_limits.min[1]"),
    ],
)
def test_soft_limits_are_validated_naming_the_field(value: Any, field: str) -> None:
    with pytest.raises(InvalidRequestError) as err:
        SoftLimits.from_value(value)
    assert err.value.details["field"] == field, err.value.message


def test_service_requests_may_not_carry_a_start_pose() -> None:
    """Online, the robot starts where it is: a start pose is refused, not ignored."""
    with pytest.raises(InvalidRequestError, match="start"):
        parse_request({"kind": "ptp", "target": POSE, "start": POSE}, allow_start=False)


def test_numbers_beyond_what_python_parses_are_invalid_requests() -> None:
    """An integer of more than 4,300 digits makes json.loads raise a plain ValueError: it
    is an invalid_request on the body, like any other body JSON cannot hold."""
    body = b'{"kind": "ptp", "target": {"position": [1' + b"0" * 5000 + b", 0, 0]}}"
    with pytest.raises(InvalidRequestError) as err:
        parse_request(body)
    assert err.value.details["field"] == "body"


@pytest.mark.parametrize("speed", [0.0, 1e-300, 1e-6, MIN_SPEED / 2, 1.0 + 1e-9])
def test_speeds_out_of_range_are_refused(speed: float) -> None:
    """Speeds below MIN_SPEED (ruckig fails below 1e-6; 1e-3 took 250,000 samples) or
    above 1 are refused; MIN_SPEED and 1 themselves are accepted."""
    with pytest.raises(InvalidRequestError) as err:
        parse_request({"kind": "ptp", "target": POSE, "speed": speed})
    assert err.value.details["field"] == "speed"
    for ok in (MIN_SPEED, 1):
        assert parse_request({"kind": "ptp", "target": POSE, "speed": ok}).speed == ok


def test_unknown_pose_fields_and_a_missing_position_are_named() -> None:
    """Inside a pose the field is named with its path, e.g. ``waypoints[1].quat``."""
    bad = {"position": [0, 0, -0.1], "quat": [1, 0, 0, 0]}
    for body, field in [
        ({"kind": "path", "waypoints": [POSE, bad]}, "waypoints[1].quat"),
        ({"kind": "ptp", "target": {"rpy": [0, 0, 0]}}, "target.position"),
        ({"kind": "ptp", "target": POSE, "start": {}}, "start.position"),
    ]:
        with pytest.raises(InvalidRequestError) as err:
            parse_request(body)
        assert err.value.details["field"] == field, err.value.message


# ---- type confusion: any value, at any depth, replaced by one of another JSON type -----

TYPE_CONFUSED = settings(max_examples=300, deadline=None, derandomize=True)


@st.composite
def poses(draw: st.DrawFn) -> dict[str, Any]:
    def vector(bound: float) -> Any:
        return st.lists(st.floats(-bound, bound), min_size=3, max_size=3)

    pose: dict[str, Any] = {"position": draw(vector(0.2))}
    if draw(st.booleans()):
        pose["rpy"] = draw(vector(0.1))
    return pose


@st.composite
def valid_bodies(draw: st.DrawFn) -> dict[str, Any]:
    """A valid request (offline: it may carry a start pose), every optional field maybe."""
    body: dict[str, Any] = {"kind": draw(st.sampled_from(["ptp", "path", "trajectory"]))}
    if body["kind"] == "ptp":
        body["target"] = draw(poses())
        if draw(st.booleans()):
            body["relative"] = draw(st.booleans())
    elif body["kind"] == "path":
        body["waypoints"] = draw(st.lists(poses(), min_size=1, max_size=4))
    else:
        n = draw(st.integers(2, 4))
        body["times"] = [0.0] + [draw(st.floats(0.001, 10.0)) for _ in range(n - 1)]
        body["poses"] = [draw(poses()) for _ in range(n)]
    for frame in ("tool", "work"):
        if draw(st.booleans()):
            body[frame] = draw(poses())
    if body["kind"] != "trajectory" and draw(st.booleans()):
        body["speed"] = draw(st.floats(MIN_SPEED, 1.0) | st.just(1))
    if draw(st.booleans()):
        body["tag"] = draw(st.text(max_size=MAX_TAG_LENGTH))
    if draw(st.booleans()):
        body["start"] = draw(poses())
    return body


@st.composite
def type_confused(draw: st.DrawFn, n: int = 1) -> tuple[Any, set[str]]:
    """A valid body with up to ``n`` places of it (at any depth, none inside another) given
    a value of another JSON type; the fields an error may name."""
    body: Any = draw(valid_bodies())
    where = places(body) if n == 1 else places(body)[1:]
    chosen = draw(st.lists(st.sampled_from(where), min_size=1, max_size=n, unique=True))
    chosen = [p for p in chosen if not any(q != p and p[: len(q)] == q for q in chosen)]
    out = body
    for path in chosen:
        old = json_type(get(body, path))
        new = draw(OF_TYPE[draw(st.sampled_from([t for t in OF_TYPE if t != old]))])
        out = replaced(out, path, new)
    return out, {field_of(path) for path in chosen}


def _refused(body: Any) -> InvalidRequestError:
    """The error parse_request raises for ``body`` given as JSON bytes and as an object;
    the same both ways."""
    errors = []
    for form in (json.dumps(body).encode(), body):
        try:
            parse_request(form)
        except InvalidRequestError as exc:
            errors.append(exc)
        else:
            raise AssertionError(f"accepted {body!r}")
    assert errors[0].details == errors[1].details
    return errors[0]


@given(valid_bodies())
@settings(max_examples=300, deadline=None, derandomize=True)
def test_generated_valid_bodies_parse(body: dict[str, Any]) -> None:
    """The bodies the type confusion starts from are valid, as bytes and as objects."""
    assert parse_request(json.dumps(body)).to_dict()["kind"] == body["kind"]
    assert parse_request(body).kind == body["kind"]


@settings(max_examples=150, deadline=None, derandomize=True)
@given(body=valid_bodies(), values=st.fixed_dictionaries(OF_TYPE))
def test_a_value_of_the_wrong_type_anywhere_is_an_invalid_request_naming_it(
    body: dict[str, Any], values: dict[str, Any]
) -> None:
    """Every place of a valid body (a field, a pose's field, an element of a vector or of
    the waypoints, the body itself), one at a time, given a value of each other JSON type:
    InvalidRequestError, never another exception, with ``details["field"]`` the field of
    that place. (About 80 cases per body: 150 bodies make some 12,000 cases.)"""
    for path in places(body):
        old = json_type(get(body, path))
        for kind, new in values.items():
            if kind == old:
                continue
            err = _refused(replaced(body, path, new))
            assert err.code == "invalid_request"
            assert err.details["field"] == field_of(path), (path, kind, err.message)
            assert len(err.message) < 400  # values are described, not dumped whole


@TYPE_CONFUSED
@given(type_confused(n=3))
def test_several_wrong_types_give_an_invalid_request_naming_one_of_them(
    case: tuple[Any, set[str]],
) -> None:
    """Up to three places confused at once: an InvalidRequestError naming one of them."""
    body, fields = case
    err = _refused(body)
    assert err.details["field"] in fields, (err.details, err.message)


# ---- every physical quantity within its stated range, where it enters ----------------

TWO_PI = 2 * math.pi
#: (a body, the path to one number in it, the field the refusal names, the range).
PLACES: list[tuple[dict[str, Any], Path, str, tuple[float, float]]] = [
    ({"kind": "ptp", "target": POSE}, ("target", "position", 1), "target.position",
     POSITION_RANGE),
    ({"kind": "ptp", "target": POSE}, ("target", "rpy", 2), "target.rpy", ANGLE_RANGE),
    ({"kind": "ptp", "target": POSE, "relative": True}, ("target", "position", 0),
     "target.position", POSITION_RANGE),
    ({"kind": "path", "waypoints": [POSE, POSE]}, ("waypoints", 1, "position", 2),
     "waypoints[1].position", POSITION_RANGE),
    ({"kind": "ptp", "target": POSE, "tool": POSE}, ("tool", "position", 2), "tool.position",
     POSITION_RANGE),
    ({"kind": "ptp", "target": POSE, "work": POSE}, ("work", "rpy", 0), "work.rpy",
     ANGLE_RANGE),
    ({"kind": "ptp", "target": POSE, "start": POSE}, ("start", "position", 0),
     "start.position", POSITION_RANGE),
    ({"kind": "trajectory", "times": [0.0, 0.5], "poses": [POSE, POSE]}, ("times", 1),
     "times[1]", (0.0, MAX_DURATION)),
    ({"kind": "trajectory", "times": [0.0, 0.5], "poses": [POSE, POSE]},
     ("poses", 1, "position", 0), "poses[1].position", POSITION_RANGE),
    ({"kind": "trajectory", "times": [0.0, 0.5], "poses": [POSE, POSE]},
     ("poses", 0, "rpy", 1), "poses[0].rpy", ANGLE_RANGE),
    ({"kind": "ptp", "target": POSE, "speed": 0.5}, ("speed",), "speed", (MIN_SPEED, 1.0)),
]  # fmt: skip
EXTREMES = [1e308, -1e308, 1.7e308, -1.7e308, 10**300]


@pytest.mark.parametrize(("body", "path", "field", "bounds"), PLACES)
def test_every_quantity_is_bounded_where_it_enters(
    body: dict[str, Any], path: Path, field: str, bounds: tuple[float, float]
) -> None:
    """Beyond its range (by a hair, or by 1e308) a number is an invalid_request naming the
    field and the range, never a number the planner gets; the bounds themselves parse, and
    so do the subnormal 1e-320 and -0.0 wherever 0 lies in the range."""
    lo, hi = bounds
    span = hi - lo
    body = json.loads(json.dumps(body))  # no shared poses: one place changes at a time
    for v in [hi + 1e-6 * span, lo - 1e-6 * span, *EXTREMES]:
        with pytest.raises(InvalidRequestError) as err:
            parse_request(replaced(body, path, v))
        assert err.value.details["field"] == field, err.value.message
        assert err.value.details["range"] == [lo, hi], err.value.details
        json.dumps(err.value.to_dict(), allow_nan=False)  # the reply can carry it
    for v in [lo, hi] + ([1e-320, -0.0] if lo <= 0.0 <= hi else []):
        if path[0] == "times" and v != get(body, path):
            continue  # times must increase: only the range is the point here
        parse_request(replaced(body, path, v))


def test_soft_limits_are_bounded_like_poses() -> None:
    """A box corner beyond 10 m or 2π is refused naming the element and the range."""
    box = {"min": [-0.1] * 6, "max": [0.1] * 6}
    for side, i, v, bounds in (("max", 0, 1e308, POSITION_RANGE), ("min", 5, -7.0, ANGLE_RANGE),
                               ("min", 2, -1.7e308, POSITION_RANGE)):  # fmt: skip
        bad = replaced(box, (side, i), v)
        with pytest.raises(InvalidRequestError) as err:
            SoftLimits.from_value(bad)
        assert err.value.details["field"] == f"soft_limits.{side}[{i}]"
        assert err.value.details["range"] == list(bounds)
