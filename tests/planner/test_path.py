"""Waypoint paths: the C² geometry, toppra, the jerk-limited OSQP profile and their samples.

Every limit is checked on every 1 ms sample (``traj.limits.ok``: within
``planner.limits.TOLERANCE`` = 1e-6 relative), not only at the planner's gridpoints.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from control import inverse_kinematics
from control.dynamics import MODELS
from control.errors import (
    InvalidRequestError,
    LimitViolationError,
    SingularError,
    UnreachableError,
)
from control.pose import Pose
from control.robot import Robot
from control.screws import log_so3
from planner.limits import TOLERANCE
from planner.path import (
    PathPlan,
    TermTable,
    build_path,
    dense_positions,
    plan_path,
    plan_path_detailed,
    slider_terms,
)
from planner.ptp import plan_ptp
from planner.trajectory import PlatformState
from tests.planner.common import DT, HOME, ROBOT, with_limits


def pose(
    dy: float = 0.0, dz: float = 0.0, dx: float = 0.0, rpy: tuple[float, ...] = (0, 0, 0)
) -> Pose:
    x = HOME.copy()
    x[:3] += [dx, dy, dz]
    x[3:] += rpy
    return Pose.from_array(x)


def y_sweep() -> list[Pose]:
    """The paper's case 1 as a path: −150 → +150 mm in Y at home height."""
    return [pose(-0.15), pose(0.15)]


def check_plan(plan: PathPlan, waypoints: list[Pose], robot: Robot = ROBOT) -> None:
    """Every property a planned path must have (see the tests' docstrings)."""
    traj = plan.trajectory
    rep = traj.limits
    assert rep.ok, (rep.violations(), rep.ratios, rep.first_unreachable)
    assert traj.kind == "path"
    np.testing.assert_allclose(np.diff(traj.t), DT, atol=1e-12)

    # Continuity: no sample-to-sample jump larger than the next derivative's limit × dt.
    sl, pl = robot.limits.slider, robot.limits.platform
    grow = (1 + TOLERANCE) * DT

    def step(x: np.ndarray) -> np.ndarray:
        return np.abs(np.diff(x, axis=0))

    def norm_step(x: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.diff(x, axis=0), axis=1)

    assert norm_step(traj.position).max() <= pl.velocity * grow + 1e-12
    turn = np.linalg.norm(
        log_so3(traj.rotation[1:] @ np.swapaxes(traj.rotation[:-1], 1, 2)), axis=1
    )
    assert turn.max() <= pl.angular_velocity * grow + 1e-12
    assert norm_step(traj.twist[:, :3]).max() <= pl.acceleration * grow + 1e-12
    assert norm_step(traj.twist[:, 3:]).max() <= pl.angular_acceleration * grow + 1e-12
    assert norm_step(traj.accel[:, :3]).max() <= pl.jerk * grow + 1e-12
    assert norm_step(traj.accel[:, 3:]).max() <= pl.angular_jerk * grow + 1e-12
    assert step(traj.q).max() <= sl.velocity * grow + 1e-12
    assert step(traj.qd).max() <= sl.acceleration * grow + 1e-12
    assert step(traj.qdd).max() <= sl.jerk * grow + 1e-12

    # Rest with zero acceleration at both ends, on the first and last waypoint.
    for k in (0, -1):
        np.testing.assert_allclose(traj.twist[k], 0.0, atol=1e-9)
        np.testing.assert_allclose(traj.accel[k], 0.0, atol=1e-9)
        np.testing.assert_allclose(traj.qd[k], 0.0, atol=1e-9)
    np.testing.assert_allclose(traj.position[0], waypoints[0].position, atol=1e-12)
    np.testing.assert_allclose(traj.position[-1], waypoints[-1].position, atol=1e-9)

    # Through every waypoint: the pose at the time the profile reaches each knot.
    t_k = plan.knot_times()
    assert np.all(np.diff(t_k) > 0)
    np.testing.assert_allclose(t_k, np.asarray(traj.info["knot_times"], dtype=float), atol=1e-12)
    plat, _ = plan.platform_at(t_k)
    for k, w in enumerate(waypoints):
        np.testing.assert_allclose(plat.position[k], w.position, atol=1e-9)
        np.testing.assert_allclose(plat.rotation[k], w.rotation, atol=1e-9)

    # Never off the path: s(t) runs monotonically from 0 to its length.
    s, sd, _, _ = plan.profile.sample(traj.t)
    assert np.all(np.diff(s) >= -1e-15) and sd.min() >= -1e-12
    assert s[0] == 0.0 and abs(s[-1] - plan.path.length) <= 1e-12 * plan.path.length

    info = traj.info
    assert info["toppra_duration"] <= traj.duration  # type: ignore[operator]
    assert isinstance(info["qp_iterations"], int) and info["qp_iterations"] > 0
    assert traj.binding_limit in rep.ratios


def test_y_sweep_is_the_jerk_limited_optimum_of_the_line() -> None:
    """The paper's Y sweep as a 2-waypoint path: a straight line at home height, every
    limit on every sample, and within 1 % of ruckig's exact jerk-limited time for it (the
    platform limits bind), at most 1.2 × toppra's time without a jerk limit."""
    wps = y_sweep()
    plan = plan_path_detailed(ROBOT, wps)
    check_plan(plan, wps)
    traj = plan.trajectory
    line = np.broadcast_to(np.array(wps[0].position)[[0, 2]], (len(traj.t), 2))
    np.testing.assert_allclose(traj.position[:, [0, 2]], line, atol=1e-12)
    np.testing.assert_allclose(
        traj.rotation, np.broadcast_to(np.eye(3), traj.rotation.shape), atol=1e-12
    )
    ruckig = plan_ptp(ROBOT, PlatformState.at_rest(wps[0]), wps[1]).duration
    assert ruckig <= traj.duration <= 1.01 * ruckig
    assert traj.duration <= 1.2 * float(traj.info["toppra_duration"])  # type: ignore[arg-type]


_box = st.floats(-1.0, 1.0, allow_nan=False)


@st.composite
def waypoint_sets(draw: st.DrawFn) -> list[Pose]:
    """2–6 waypoints within ±30 mm / ±5° of home, or along the paper's Y sweep (±150 mm,
    monotone in Y) within ±10 mm / ±2° of it."""
    n = draw(st.integers(2, 6))
    u = np.array(draw(st.lists(st.lists(_box, min_size=6, max_size=6), min_size=n, max_size=n)))
    if draw(st.booleans()):
        x = HOME + u * [0.03, 0.03, 0.03, *np.deg2rad([5.0, 5.0, 5.0])]
    else:
        x = HOME + u * [0.01, 0.0, 0.01, *np.deg2rad([2.0, 2.0, 2.0])]
        x[:, 1] = np.sort(draw(st.lists(st.floats(-0.15, 0.15), min_size=n, max_size=n)))
    # Waypoints a few millimetres apart make legitimate but wild splines; keep them apart.
    gaps = np.linalg.norm(np.diff(x[:, :3], axis=0), axis=1) + 0.46 * np.linalg.norm(
        np.diff(x[:, 3:], axis=0), axis=1
    )
    assume(np.all(gaps > 0.01))
    return [Pose.from_array(r) for r in x]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(waypoint_sets())
def test_random_reachable_paths_keep_every_limit(wps: list[Pose]) -> None:
    """On random reachable waypoint sets: every sample within every limit, position,
    velocity and acceleration continuous across samples (steps ≤ limit × dt), the path
    through every waypoint (1e-9 at the knots' times), rest with zero acceleration at both
    ends, s(t) monotone from 0 to the end."""
    try:
        plan = plan_path_detailed(ROBOT, wps)
    except (UnreachableError, SingularError):
        assume(False)  # a spline may bulge out of the workspace: not a reachable request
        raise
    check_plan(plan, wps)


def test_affine_force_model_matches_the_dynamics() -> None:
    """τ(ẋ = T ṡ, ẍ = T s̈ + A ṡ²) of both dynamics models equals force_u s̈ + force_x ṡ² +
    force_0 at random path positions and rates (the dynamics is affine in (s̈, ṡ²))."""
    rng = np.random.default_rng(4)
    wps = [
        Pose.from_array(HOME + rng.uniform(-1, 1, 6) * [0.03, 0.03, 0.03, 0.087, 0.087, 0.087])
        for _ in range(4)
    ]
    path = build_path(ROBOT, wps)
    s = rng.uniform(0, path.length, 200)
    sd, sdd = rng.uniform(0, 0.6, 200), rng.uniform(-3, 3, 200)
    plat = path.platform(s)
    ik = inverse_kinematics(ROBOT, plat.position, plat.rotation)
    twist, accel, _ = plat.motion(sd, sdd, np.zeros_like(s))
    for model in MODELS:
        terms = slider_terms(ROBOT, plat, model, ik)
        tau = MODELS[model](ROBOT, ik, twist, accel)
        affine = terms.force_u * sdd[:, None] + terms.force_x * sd[:, None] ** 2 + terms.force_0
        np.testing.assert_allclose(affine, tau, rtol=0, atol=1e-9 * np.abs(tau).max())


def test_path_derivatives_match_finite_differences() -> None:
    """q', q'', q''' and the platform's d1..d3 are the path derivatives of the IK and of each
    other (central differences), and the interpolation table reproduces them: 1e-6 for q'
    and q'' (Hermite), 1e-3 for the linearly interpolated force coefficients (relative),
    and the slopes of the linearly interpolated ones are their path derivatives."""
    rng = np.random.default_rng(5)
    wps = [
        Pose.from_array(HOME + rng.uniform(-1, 1, 6) * [0.03, 0.03, 0.03, 0.087, 0.087, 0.087])
        for _ in range(5)
    ]
    path = build_path(ROBOT, wps)
    s = np.sort(rng.uniform(0.01, path.length - 0.01, 40))
    e = 1e-5
    pm, p0, pp = path.platform(s - e), path.platform(s), path.platform(s + e)
    tm, t0, tp = (slider_terms(ROBOT, p, "complete") for p in (pm, p0, pp))
    ikm, ikp = (inverse_kinematics(ROBOT, p.position, p.rotation) for p in (pm, pp))
    np.testing.assert_allclose((ikp.sliders - ikm.sliders) / (2 * e), t0.q1, atol=1e-7)
    np.testing.assert_allclose((tp.q1 - tm.q1) / (2 * e), t0.q2, atol=1e-5)
    np.testing.assert_allclose((tp.q2 - tm.q2) / (2 * e), t0.q3, atol=1e-3)
    np.testing.assert_allclose((pp.d1 - pm.d1) / (2 * e), p0.d2, atol=1e-7)
    np.testing.assert_allclose((pp.d2 - pm.d2) / (2 * e), p0.d3, atol=1e-4)
    np.testing.assert_allclose(
        log_so3(pp.rotation @ np.swapaxes(pm.rotation, 1, 2)) / (2 * e), p0.d1[:, 3:], atol=1e-7
    )
    table = TermTable(ROBOT, path, "complete")
    d = table.at(s)
    # The slopes of the linearly interpolated columns are their derivatives between the
    # table's points (central differences well inside a table interval agree to rounding).
    dm, dp = table.at(s - 1e-7), table.at(s + 1e-7)
    for slope, field in (("q4", "q3"), ("dfu", "fu"), ("dfx", "fx"), ("df0", "f0"), ("w4", "w3")):
        fd = (getattr(dp, field) - getattr(dm, field)) / 2e-7
        np.testing.assert_allclose(getattr(d, slope), fd, atol=1e-5 * np.abs(fd).max() + 1e-9)
    for got, want, tol in (
        (d.q1, t0.q1, 1e-6), (d.q2, t0.q2, 1e-6),
        (d.fu, t0.force_u, 1e-3), (d.fx, t0.force_x, 1e-3), (d.f0, t0.force_0, 1e-3),
    ):  # fmt: skip
        np.testing.assert_allclose(got, want, atol=tol * np.abs(want).max())


def test_reachability_is_checked_densely_along_the_path() -> None:
    """The dense check takes ≥ 20 poses per segment, no two neighbours more than 1 mm or
    0.1° apart along the spline itself, and both ends of every segment."""
    rng = np.random.default_rng(6)
    x = HOME + rng.uniform(-1, 1, (5, 6)) * [0.03, 0.03, 0.03, 0.087, 0.087, 0.087]
    x[1] = x[0] + [0.002, 0, 0, 0, 0, 0]  # a short segment still gets 20
    path = build_path(ROBOT, [Pose.from_array(r) for r in x])
    s = dense_positions(path)
    assert np.all(np.diff(s) > 0) and s[0] == 0.0 and s[-1] == path.length
    seg, _ = path.segment_at(s[:-1])
    assert np.bincount(seg, minlength=len(path.knots) - 1).min() >= 20
    assert np.isin(path.knots, s).all()
    plat = path.platform(s)
    assert np.linalg.norm(np.diff(plat.position, axis=0), axis=1).max() <= 1e-3
    turn = log_so3(plat.rotation[1:] @ np.swapaxes(plat.rotation[:-1], 1, 2))
    assert np.linalg.norm(turn, axis=1).max() <= np.deg2rad(0.1)


def test_unreachable_waypoint_names_the_waypoint_and_chains() -> None:
    """A waypoint outside the workspace is refused before any planning: which waypoint,
    which chains, why."""
    with pytest.raises(UnreachableError) as exc:
        plan_path(ROBOT, [pose(0.0), pose(0.05), pose(0.25)])
    err = exc.value
    assert err.code == "unreachable" and err.details["index"] == 2
    assert "waypoint 2" in err.message and err.details["chains"]
    assert "universal joint" in err.message


def test_path_through_an_unreachable_region_says_where() -> None:
    """Reachable waypoints whose spline sags out of the workspace (100 mm below home the Y
    travel is only ~123 mm): refused with the segment, the fraction along it, the chain
    and the reason, found by the dense check between the waypoints."""
    wps = [pose(0.0, -0.1), pose(0.12, -0.1), pose(0.12, -0.06)]
    ik = inverse_kinematics(ROBOT, [w.position for w in wps], np.stack([w.rotation for w in wps]))
    assert ik.reachable.all()
    with pytest.raises(UnreachableError) as exc:
        plan_path(ROBOT, wps)
    err = exc.value
    assert err.details["segment"] == [0, 1]
    assert 0.0 < err.details["fraction"] < 1.0
    assert "0" in err.details["chains"] and "universal joint" in err.details["chains"]["0"]
    assert "between waypoints 0 and 1" in err.message and "%" in err.message


def test_rotations_the_chart_cannot_take_are_refused() -> None:
    """≥ 170° from the first waypoint, or between neighbours, is an invalid request naming
    the waypoint (checked before reachability: it is the request that is wrong)."""
    with pytest.raises(InvalidRequestError) as exc:
        plan_path(ROBOT, [pose(0.0), pose(0.0, rpy=(0, 0, np.deg2rad(175)))])
    assert exc.value.details["waypoint"] == 1 and "175.0°" in exc.value.message
    quarter = np.deg2rad(90)
    with pytest.raises(InvalidRequestError) as exc:
        plan_path(
            ROBOT, [pose(0.0), pose(0.0, rpy=(0, 0, quarter)), pose(0.0, rpy=(0, 0, -quarter))]
        )
    assert exc.value.details["waypoint"] == 2 and "waypoint 1" in exc.value.message


@pytest.mark.parametrize(
    ("waypoints", "kwargs", "needle"),
    [
        ([pose(0.0)], {}, "at least 2"),
        ([pose(0.0), pose(0.0), pose(0.05)], {}, "same pose"),
        (y_sweep(), {"speed": 0.0}, "speed"),
        (y_sweep(), {"speed": 1.5}, "speed"),
        (y_sweep(), {"dt": -1e-3}, "dt"),
        (y_sweep(), {"model": "nope"}, "model"),
    ],
)
def test_invalid_requests(waypoints: list[Pose], kwargs: dict[str, object], needle: str) -> None:
    """Malformed requests are InvalidRequestError (code invalid_request) saying what."""
    with pytest.raises(InvalidRequestError) as exc:
        plan_path(ROBOT, waypoints, **kwargs)  # type: ignore[arg-type]
    assert exc.value.code == "invalid_request" and needle in exc.value.message


def test_force_limit_binds_and_holds() -> None:
    """With a force limit below what the motion needs (but above what gravity needs), the
    force channel binds: every sample within it, and the motion slower than without it.
    (With the shipped platform limits gravity dominates the forces: the platform limits
    and the sliders' are raised here so that the dynamics matter.)"""
    lim = ROBOT.limits
    platform = dataclasses.replace(
        lim.platform, velocity=1.0, angular_velocity=2.0, acceleration=10.0,
        angular_acceleration=20.0, jerk=200.0, angular_jerk=400.0,
    )  # fmt: skip
    slider = dataclasses.replace(lim.slider, velocity=2.0, acceleration=40.0, jerk=2000.0)
    fast = dataclasses.replace(
        ROBOT, limits=dataclasses.replace(lim, platform=platform, slider=slider)
    )
    wps = [pose(-0.1, 0.02), pose(0.0, -0.02, rpy=(0.05, 0, 0)), pose(0.1, 0.02)]
    free = plan_path(fast, wps)
    tau_g = MODELS["complete"](fast, free.ik, np.zeros_like(free.twist), np.zeros_like(free.accel))
    static, peak = float(np.abs(tau_g).max()), float(np.abs(free.tau_ff).max())
    assert peak > 1.2 * static
    limit = static + 0.5 * (peak - static)
    robot = with_limits(fast, "slider", force=limit)
    plan = plan_path_detailed(robot, wps)
    check_plan(plan, wps, robot)
    assert plan.trajectory.limits.ratios["slider_force"] > 0.99
    assert plan.trajectory.duration > free.duration


def test_slider_speed_limit_binds_and_holds() -> None:
    """A slider speed limit below what the platform limits allow binds on every sample."""
    robot = with_limits(ROBOT, "slider", velocity=0.15)
    wps = y_sweep()
    plan = plan_path_detailed(robot, wps)
    check_plan(plan, wps, robot)
    assert plan.trajectory.binding_limit == "slider_velocity"


def test_gravity_over_the_force_limit_is_a_limit_violation() -> None:
    """When holding the platform still takes more than a slider's force, no speed helps:
    LimitViolationError naming the slider and where."""
    robot = with_limits(ROBOT, "slider", force=5.0)
    with pytest.raises(LimitViolationError) as exc:
        plan_path(robot, y_sweep())
    assert exc.value.code == "limit_violation" and "slider" in exc.value.details
    assert "just to hold the platform" in exc.value.message


def test_speed_and_paper_model() -> None:
    """``speed`` scales the platform limits as a time scale (a slower plan, limits kept),
    and the paper's dynamics model plans too."""
    wps = [pose(-0.05), pose(0.02, 0.02, rpy=(0, 0.05, 0)), pose(0.06)]
    fast = plan_path(ROBOT, wps)
    slow = plan_path_detailed(ROBOT, wps, speed=0.5)
    check_plan(slow, wps)
    assert slow.trajectory.duration > 1.5 * fast.duration
    paper = plan_path_detailed(ROBOT, wps, model="paper")
    check_plan(paper, wps)
    assert paper.trajectory.model == "paper"


def _random_paths(seed: int, count: int) -> list[list[Pose]]:
    """``count`` random 2–8 waypoint sets in the working volume (±30 mm / ±5° around home,
    a third of them spread along a Y sweep)."""
    home = np.array([*ROBOT.home.position, *ROBOT.home.rpy])
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        n = int(rng.integers(2, 9))
        off = np.column_stack(
            [rng.uniform(-0.03, 0.03, (n, 3)), rng.uniform(-0.087, 0.087, (n, 3))]
        )
        if rng.random() < 0.3:
            off[:, 1] += np.linspace(-0.12, 0.12, n)
        out.append([Pose.from_array(home + o) for o in off])
    return out


@pytest.mark.parametrize("index", [17, 26, 49, 62])
def test_sqp_does_not_stop_before_its_iterates_are_feasible(index: int) -> None:
    """Paths on which an SQP that stopped on diminishing returns of the fitted duration
    while its own iterates were still far from feasible returned the slowed first
    reference (1.4x toppra instead of 1.11-1.18x): the duration stays within 1.2x."""
    wps = _random_paths(5, index + 1)[index]
    traj = plan_path_detailed(ROBOT, wps).trajectory
    assert traj.limits.ok
    assert traj.duration <= 1.2 * float(traj.info["toppra_duration"])  # type: ignore[arg-type]
