"""Retargets at a low speed from a fast state: ruckig must brake the state with the low
speed's jerk and may plan hundreds of seconds, far outside the workspace. Such a move is
refused before it is sampled when it is longer than any legitimate move, and soon, with
the error the full build of it gives, when it leaves the workspace early; the slowest
legitimate move still plans. The states were found by a seeded search of the service's
fuzz test: planned in full they took 6 and 20 s to fail."""

from __future__ import annotations

import numpy as np
import pytest

from control import PlanningFailedError, Pose, UnreachableError
from planner import ptp
from planner.plan import plan
from planner.ptp import full_stroke_duration, max_duration, plan_ptp
from planner.request import parse_request
from planner.trajectory import (
    PlatformState,
    build_trajectory,
    require_in_workspace,
    screen_workspace,
)
from tests.planner.common import DT, HOME, ROBOT, with_limits

#: Retargeted at speed 0.23 while accelerating at 0.92 m/s² (0.11 m/s² allowed): ruckig
#: brakes it for 250 s, and its straight line leaves the workspace 0.68 s in.
LEAVES_EARLY = (
    {"kind": "ptp", "speed": 0.232475712452909,
     "target": {"position": [-0.00481539106705089, -0.011601807745140915, -0.1286857337390341],
                "rpy": [0.03933170425576352, -0.011019119297886591, 0.010743799628526028]}},
    PlatformState(
        np.array([-0.021736860803609172, 0.020654759980870175, -0.11251873227961247]),
        np.array([[0.9999873749610871, 0.005014071419867382, -0.00033016091628679944],
                  [-0.005004582767358783, 0.9996929630953904, 0.02426795600958499],
                  [0.0004517408093472986, -0.02426599730806393, 0.9997054352682525]]),
        np.array([-0.013280620724807797, 0.012619487052257766, 0.00958082084438152,
                  -0.014827969517946668, -0.00023888461914179683, -0.003060873651209807]),
        np.array([0.5841643489137693, -0.5550835755543787, -0.42142412516630295,
                  0.6522263784692105, 0.010507632203200428, 0.13463627194971833]),
    ),
)  # fmt: skip

#: A tool move retargeted at speed 0.20 while turning at 1.5 rad/s² (0.16 allowed):
#: ruckig plans 818.6 s.
TOO_LONG = (
    {"kind": "ptp", "speed": 0.19767528794259775,
     "target": {"position": [0.009310632356874633, -0.0012271943558790459, -0.13585882292289075],
                "rpy": [0.03483015744625606, 0.01148107170550803, 0.007817590529918428]},
     "tool": {"position": [-0.02730626539731277, -0.04876984151413804, -0.030048363253759272],
              "rpy": [0, 0, 0]}},
    PlatformState(
        np.array([-0.007431945234652632, -0.003620468941369909, -0.1277001858828119]),
        np.array([[0.9999421800053864, 0.010605623311147814, 0.0017769074983181791],
                  [-0.010552677485594956, 0.9995649134815803, -0.02754314314754126],
                  [-0.002068246590849027, 0.02752279947140134, 0.999619036366003]]),
        np.array([-0.006936144648197556, -0.003378939897802153, 0.0004664704736874908,
                  0.025699932473687265, 0.0017945792942537517, -0.00987483144522069]),
        np.array([0.37349576476033686, 0.1819483020061846, -0.025118384224195846,
                  -1.3838834713522317, -0.09663405247820896, 0.5317374290154908]),
    ),
)  # fmt: skip


def _fail(*args: object, **kwargs: object) -> None:
    raise AssertionError("called")


def test_a_slow_retarget_that_leaves_the_workspace_early_is_refused_before_it_is_built(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The 250 s move is screened, and refused at its first sample outside the workspace
    without mapping its 250,634 samples (the full build is never called)."""
    monkeypatch.setattr(ptp, "build_trajectory", _fail)
    body, start = LEAVES_EARLY
    with pytest.raises(UnreachableError) as err:
        plan(ROBOT, parse_request(body), start)
    reason = "chain 1: rod nearly perpendicular to its rail"
    assert err.value.message == f"the straight line leaves the workspace at t = 0.680 s: {reason}"
    assert err.value.details == {"sample": 680, "time": 0.68, "reasons": [reason]}


def test_the_screen_gives_the_error_the_full_build_gives(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without the screen, the full build of the same move finds the same sample: class,
    message and details are the same."""
    body, start = LEAVES_EARLY
    with pytest.raises(UnreachableError) as screened:
        plan(ROBOT, parse_request(body), start)
    monkeypatch.setattr(ptp, "screen_workspace", lambda *a, **k: None)
    with pytest.raises(UnreachableError) as built:
        plan(ROBOT, parse_request(body), start)
    assert type(built.value) is type(screened.value)
    assert built.value.message == screened.value.message
    assert built.value.details == screened.value.details


def test_a_move_longer_than_any_legitimate_one_is_refused_before_it_is_sampled(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """818.6 s is over the tool move's bound (twice the full stroke lengthened by the
    tool's swing, at the minimum speed): planning_failed naming both durations and why,
    before a sample is taken."""
    monkeypatch.setattr(ptp, "_sample", _fail)
    body, start = TOO_LONG
    request = parse_request(body)
    assert request.tool is not None
    lever = float(np.linalg.norm(request.tool.position))
    with pytest.raises(PlanningFailedError) as err:
        plan(ROBOT, request, start)
    e = err.value
    assert e.code == "planning_failed"
    assert e.details["status"] == "DurationBound"
    assert e.details["duration"] == pytest.approx(818.561, abs=1e-3)
    assert e.details["bound"] == pytest.approx(max_duration(ROBOT, lever), abs=1e-6)
    assert "tool's straight line would last 818.6 s, longer than the 760.8 s bound" in e.message
    assert "twice this robot's slowest legitimate move" in e.message
    assert "faster, or accelerating harder, than this speed allows" in e.message


def test_the_bound_is_twice_a_full_stroke_at_the_minimum_speed() -> None:
    """The default robot's 1.6 m stroke at 1/100 of 0.5 m/s, 2 m/s², 20 m/s³ takes
    1.6/0.005 + 0.005/0.0002 + 0.0002/0.00002 = 355 s (π rad of rotation 349.2 s); a tool
    0.1 m from the platform origin may swing 0.2 m more. Slower turning limits make the
    rotation the longer."""
    assert full_stroke_duration(ROBOT) == pytest.approx(355.0, abs=1e-9)
    assert max_duration(ROBOT) == pytest.approx(710.0, abs=1e-9)
    assert max_duration(ROBOT, 0.1) == pytest.approx(2 * (1.8 / 0.005 + 35.0), abs=1e-9)
    turning = with_limits(ROBOT, "platform", angular_velocity=0.5)
    assert full_stroke_duration(turning) == pytest.approx(np.pi / 0.005 + 12.5 + 10.0, abs=1e-9)


def test_the_platforms_longest_line_at_the_minimum_speed_plans() -> None:
    """The platform's travel along the rails at home orientation (0.65 m, to 1 mm of each
    end) at speed 0.01: 164.6 s, under half the bound, inside every limit."""
    a = Pose((HOME[0] - 0.3885, HOME[1], HOME[2]), (0.0, 0.0, 0.0))
    b = Pose((HOME[0] + 0.2594, HOME[1], HOME[2]), (0.0, 0.0, 0.0))
    traj = plan_ptp(ROBOT, PlatformState.at_rest(a), b, speed=0.01)
    assert traj.duration == pytest.approx(164.581, abs=1e-9)
    assert traj.duration < full_stroke_duration(ROBOT) < max_duration(ROBOT)
    assert traj.limits.ok
    np.testing.assert_allclose(traj.position[-1], b.position, atol=1e-9)


def _excursion(first: int, last: int, n: int = 5000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample times and poses at home but samples first…last 0.5 m below (out of reach)."""
    t = np.round(np.arange(n) * DT, 12)
    P = np.tile(HOME[:3], (n, 1))
    P[first : last + 1, 2] -= 0.5
    return t, P, np.tile(ROBOT.home.rotation, (n, 1, 1))


#: First and last samples out: a gap of screened samples, the whole motion, the last of
#: the first refining chunk, one past it, across one screened sample (32).
EXCURSIONS = [(1000, 1040), (0, 4999), (4090, 4999), (4100, 4200), (31, 32)]


@pytest.mark.parametrize(("first", "last"), EXCURSIONS)
def test_the_screen_names_the_first_sample_out_as_the_build_does(first: int, last: int) -> None:
    """The screen raises the full build's error (class, message, details) for it."""
    t, P, R = _excursion(first, last)
    zero = np.zeros((len(t), 6))
    with pytest.raises(UnreachableError) as built:
        require_in_workspace(build_trajectory(ROBOT, "ptp", t, P, R, zero, zero, zero), "line")
    with pytest.raises(UnreachableError) as screened:
        screen_workspace(ROBOT, t, lambda idx: (P[idx], R[idx]), "line")
    assert screened.value.details["sample"] == first
    assert screened.value.message == built.value.message
    assert screened.value.details == built.value.details


def test_an_excursion_between_two_screened_samples_is_left_to_the_full_build() -> None:
    """Out for samples 1001…1023 only, between the screened 992 and 1024: the screen lets
    it pass, and the full build refuses it as before."""
    t, P, R = _excursion(1001, 1023)
    screen_workspace(ROBOT, t, lambda idx: (P[idx], R[idx]), "line")
    zero = np.zeros((len(t), 6))
    with pytest.raises(UnreachableError) as built:
        require_in_workspace(build_trajectory(ROBOT, "ptp", t, P, R, zero, zero, zero), "line")
    assert built.value.details["sample"] == 1001
