"""Through the protocol, on the simulated clock: tool and work frames, relative moves,
timed trajectories, soft limits (``{ns}/config``) and travel (``{ns}/travel``).

One stack for the module (each costs ~5 s to start). Expectations come from the tests' own
geometry in plain numpy (:mod:`tests.geometry`; rigid transforms g_bp = g_bw g_wt g_pt⁻¹
written out here), never from :mod:`planner.frames`; what the robot did comes from the
setpoints the drives played (forward kinematics of the commanded sliders) and from the
plant's true pose.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from control import load_robot
from control.errors import InvalidRequestError, LimitViolationError
from control.kinematics import forward_kinematics, inverse_kinematics
from control.workspace import reachability
from service.testing import SimRobot, sim_robot
from tests.geometry import angle_between, hom, rot

ROBOT = load_robot()
HOME = np.array(ROBOT.home.position)


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimRobot]:
    with sim_robot(tmp_path_factory.mktemp("frames")) as s:
        yield s


# ---- the test's own geometry ------------------------------------------------------------


def homogeneous(pose: dict[str, list[float]]) -> np.ndarray:
    """g (4, 4) of a protocol pose, by the tests' own geometry."""
    return hom(tuple(pose["position"]), rot(tuple(pose.get("rpy", [0.0, 0.0, 0.0]))))


def commanded(stack: SimRobot, reply: dict[str, object]) -> tuple[np.ndarray, np.ndarray]:
    """The commanded sliders of a motion's samples (t from its start, q), once it is done."""
    st = stack.stream()
    t0 = float(reply["starts_at"])  # type: ignore[arg-type]
    duration = float(reply["duration"])  # type: ignore[arg-type]
    k = (st["t"] >= t0 - 1e-9) & (st["t"] <= t0 + duration + 1e-9)
    return st["t"][k] - t0, st["q"][k]


def fk_poses(q: np.ndarray) -> list[np.ndarray]:
    """g_bp (4, 4) of each row of commanded sliders, by forward kinematics."""
    out, guess = [], None
    for row in q:
        fk = forward_kinematics(ROBOT, row, guess)
        guess = (fk.position, fk.rotation)
        g = np.eye(4)
        g[:3, :3], g[:3, 3] = fk.rotation, fk.position
        out.append(g)
    return out


def pose_cmd(stack: SimRobot) -> dict[str, list[float]]:
    pose: dict[str, list[float]] = stack.client.status()["pose_cmd"]
    return pose


def run(stack: SimRobot, reply: dict[str, object]) -> None:
    end = stack.wait(str(reply["motion_id"]))
    assert end["event"] == "motion_finished", end
    stack.advance(0.2)


def go_home(stack: SimRobot) -> None:
    reply = stack.client.move(list(HOME))
    run(stack, reply)


# ---- tool and work frames ---------------------------------------------------------------


def test_a_rotation_about_the_tool_point_keeps_it_fixed(stack: SimRobot) -> None:
    """A relative rotation with a tool frame 60 mm off the platform origin: the tool point
    stays where it was on every commanded sample (FK of the sliders, ≤ 1e-9 m) and in the
    plant (≤ 1e-5 m), while the platform turns by what was asked."""
    tool = {"position": [0.01, -0.02, 0.06], "rpy": [0.0, 0.1, 0.0]}
    p_t = np.array(tool["position"])
    before = homogeneous(pose_cmd(stack))
    point = before[:3, :3] @ p_t + before[:3, 3]
    reply = stack.client.move([0, 0, 0], [0.04, -0.03, 0.06], tool=tool, relative=True)
    run(stack, reply)
    _, q = commanded(stack, reply)
    gs = fk_poses(q)
    drift = max(np.linalg.norm(g[:3, :3] @ p_t + g[:3, 3] - point) for g in gs)
    assert drift <= 1e-9, drift
    # Turned by R(Δrpy) about base-parallel work axes (identity work frame):
    # R_bt' = R(Δ) R_bt, so R_bp' = R(Δ) R_bp.
    R_expected = rot([0.04, -0.03, 0.06]) @ before[:3, :3]
    assert angle_between(gs[-1][:3, :3], R_expected) < 1e-9
    p, R = stack.true_pose()
    assert np.linalg.norm(R @ p_t + p - point) < 1e-5
    go_home(stack)


def test_a_work_frame_target_lands_where_the_frame_says(stack: SimRobot) -> None:
    """Target (tool in work) → platform pose g_bp = g_bw g_wt g_pt⁻¹, worked out here."""
    tool = {"position": [0.0, 0.015, 0.04], "rpy": [0.0, 0.0, 0.05]}
    work = {"position": [0.02, 0.05, -0.15], "rpy": [0.03, 0.0, -0.1]}
    target = {"position": [-0.005, 0.01, 0.05], "rpy": [0.02, -0.01, 0.08]}
    g_bp = homogeneous(work) @ homogeneous(target) @ np.linalg.inv(homogeneous(tool))
    assert inverse_kinematics(ROBOT, g_bp[:3, 3], g_bp[:3, :3]).reachable[0]
    reply = stack.client.move(target["position"], target["rpy"], tool=tool, work=work)
    run(stack, reply)
    _, q = commanded(stack, reply)
    g_end = fk_poses(q[-1:])[0]
    assert np.linalg.norm(g_end[:3, 3] - g_bp[:3, 3]) < 1e-9
    assert angle_between(g_end[:3, :3], g_bp[:3, :3]) < 1e-9
    p, R = stack.true_pose()
    assert np.linalg.norm(p - g_bp[:3, 3]) < 1e-5 and angle_between(R, g_bp[:3, :3]) < 1e-4
    go_home(stack)


def test_a_relative_move_adds_what_it_says(stack: SimRobot) -> None:
    """From the commanded pose: p_wt' = p_wt + Δp, R_wt' = R(Δrpy) R_wt in work axes."""
    tool = {"position": [0.0, 0.0, 0.03]}
    work = {"position": [0.0, 0.0, 0.0], "rpy": [0.0, 0.0, np.pi / 2]}
    delta = np.array([0.02, -0.01, 0.005, 0.0, 0.02, -0.03])
    g_bp0 = homogeneous(pose_cmd(stack))
    g_bw, g_pt = homogeneous(work), homogeneous(tool)
    g_wt = np.linalg.inv(g_bw) @ g_bp0 @ g_pt
    g_wt2 = np.eye(4)
    g_wt2[:3, 3] = g_wt[:3, 3] + delta[:3]
    g_wt2[:3, :3] = rot(delta[3:]) @ g_wt[:3, :3]
    g_bp = g_bw @ g_wt2 @ np.linalg.inv(g_pt)
    reply = stack.client.move(list(delta[:3]), list(delta[3:]), tool=tool, work=work, relative=True)
    run(stack, reply)
    g_end = fk_poses(commanded(stack, reply)[1][-1:])[0]
    assert np.linalg.norm(g_end[:3, 3] - g_bp[:3, 3]) < 1e-9
    assert angle_between(g_end[:3, :3], g_bp[:3, :3]) < 1e-9
    # In base axes the work frame's x is the base's y: Δx of 20 mm moved the tool +Y.
    moved = (g_end @ g_pt)[:3, 3] - (g_bp0 @ g_pt)[:3, 3]
    np.testing.assert_allclose(moved, [0.01, 0.02, 0.005], atol=1e-9)
    go_home(stack)


# ---- timed trajectories -----------------------------------------------------------------


def _timed(start: dict[str, list[float]], n: int = 101, T: float = 1.0) -> tuple[list, list]:
    times = np.round(np.linspace(0.0, T, n), 3)
    tau = times / T
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5  # 0 → 1, at rest with zero acceleration at the ends
    p0, r0 = np.array(start["position"]), np.array(start["rpy"])
    poses = [
        {"position": (p0 + [0.0, 0.03 * si, 0.01 * si]).tolist(),
         "rpy": (r0 + [0.0, 0.0, 0.04 * si]).tolist()}
        for si in s
    ]  # fmt: skip
    return times.tolist(), poses


def test_a_timed_trajectory_plays_its_poses_at_their_times(stack: SimRobot) -> None:
    """The reply's duration is the last time; at every given time the commanded sliders are
    the inverse kinematics of the given pose (1e-6 m); nothing is rescaled."""
    times, poses = _timed(pose_cmd(stack), n=151, T=1.5)
    reply = stack.client.trajectory(times, poses, tag="timed")
    assert reply["kind"] == "trajectory" and reply["tag"] == "timed"
    assert abs(reply["duration"] - times[-1]) < 1e-12
    run(stack, reply)
    t, q = commanded(stack, reply)
    X = np.array([[*p["position"], *p["rpy"]] for p in poses])
    expected = reachability(ROBOT, X).sliders
    k = np.searchsorted(t, np.asarray(times) - 1e-7)
    assert np.allclose(t[k], times, atol=1e-9)
    assert np.abs(q[k] - expected).max() <= 1e-6
    go_home(stack)


def test_a_timed_trajectory_too_fast_names_the_limit_and_the_time(stack: SimRobot) -> None:
    """The same poses in a tenth of the time: limit_violation with the limit and the time."""
    times, poses = _timed(pose_cmd(stack), n=11, T=0.1)
    with pytest.raises(LimitViolationError) as err:
        stack.client.trajectory(times, poses, check=True)
    assert err.value.details["limit"] and 0.0 <= err.value.details["time"] <= 0.1
    # The first pose must be the commanded pose: a pose 1 mm away is named.
    poses[0] = {**poses[0], "position": list(np.add(poses[0]["position"], [0.001, 0, 0]))}
    with pytest.raises(InvalidRequestError) as err2:
        stack.client.trajectory(times, poses, check=True)
    assert err2.value.details["field"] == "poses[0]"


# ---- soft limits ------------------------------------------------------------------------


def test_soft_limits_refuse_motions_that_leave_the_box_and_clear(stack: SimRobot) -> None:
    """A box with y ≤ home + 10 mm: a move to +30 mm (as a motion and as a check) is a
    limit_violation naming y and a time; a move inside the box runs; a wildcard query
    cannot change the box; cleared, the +30 mm check passes."""
    c = stack.client
    settings = c.config()
    assert settings["soft_limits"] is None
    # what limit ratios are ratios of, for a client without the description file
    assert settings["slider_force_limit"] == ROBOT.limits.slider.force
    low = [-0.2, -0.2, -0.3, -0.5, -0.5, -0.5]
    high = [0.2, float(HOME[1] + 0.01), 0.0, 0.5, 0.5, 0.5]
    reply = c.set_soft_limits(low, high)
    assert reply["soft_limits"] == {"min": low, "max": high}
    assert c.config()["soft_limits"] == {"min": low, "max": high}
    for check in (True, False):
        with pytest.raises(LimitViolationError) as err:
            c.move(list(HOME + [0.0, 0.03, 0.0]), check=check)
        d = err.value.details
        assert d["limit"] == "soft_limits" and d["axis"] == "y" and d["side"] == "max"
        assert d["time"] > 0 and abs(d["bound"] - high[1]) < 1e-15
    # A path that leaves the box between waypoints inside it is refused too.
    with pytest.raises(LimitViolationError):
        c.path([list(HOME), list(HOME + [0.0, 0.03, 0.0]), list(HOME)], check=True)
    run(stack, c.move(list(HOME + [0.0, 0.005, 0.0])))
    # A box the commanded pose lies outside is refused (no motion could start).
    with pytest.raises(InvalidRequestError) as bad:
        c.set_soft_limits(low, [0.2, float(HOME[1]), 0.0, 0.5, 0.5, 0.5])
    assert bad.value.details["field"] == "soft_limits.max[1]"
    # Setting is answered on the exact key only: a wildcard does not clear the box.
    clear = json.dumps({"soft_limits": None}).encode()
    replies = c.session.get(f"prrs/{stack.stack.robot_id}/*", payload=clear, timeout=5)
    for r in replies:
        if r.ok is not None and r.ok.key_expr == zenoh.KeyExpr(c.keys["config"]):
            assert json.loads(r.ok.payload.to_bytes())["error"]["code"] == "invalid_request"
    assert c.config()["soft_limits"] == {"min": low, "max": high}
    assert c.clear_soft_limits()["soft_limits"] is None
    assert c.move(list(HOME + [0.0, 0.03, 0.0]), check=True)["ok"]
    go_home(stack)


# ---- travel -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("direction", "start"),
    [
        ([0, 1, 0, 0, 0, 0], None),
        ([0, 0, -1, 0, 0, 0], None),
        ([1, 1, 0.5, 0, 0, 0], {"position": [0.01, 0.02, -0.11], "rpy": [0.02, 0.0, 0.05]}),
        ([0, 0, 0, 0, 0, 1], None),
    ],
)
def test_travel_agrees_with_reachability(
    stack: SimRobot, direction: list[float], start: dict[str, list[float]] | None
) -> None:
    """At 0.98× the distance the pose along the direction is reachable, at 1.02× not;
    the default start is the commanded pose."""
    reply = stack.client.travel(direction, start)
    d = float(reply["distance"])
    assert 0.0 < d < 1.0 and isinstance(reply["chain"], int) and reply["reason"]
    g0 = homogeneous(start or pose_cmd(stack))
    u = np.asarray(direction, dtype=float) / np.linalg.norm(direction)

    def pose_at(s: float) -> list[float]:
        # exp(s ω̂) by Rodrigues' formula, pre-multiplied (rotation about base axes).
        w = s * u[3:]
        th = np.linalg.norm(w)
        K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        E = (
            np.eye(3)
            if th == 0
            else np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th**2 * K @ K
        )
        R = E @ g0[:3, :3]
        r = np.array(
            [np.arctan2(R[2, 1], R[2, 2]), -np.arcsin(R[2, 0]), np.arctan2(R[1, 0], R[0, 0])]
        )
        return [*(g0[:3, 3] + s * u[:3]), *r]

    ok = reachability(ROBOT, [pose_at(0.98 * d), pose_at(1.02 * d)]).reachable
    assert ok[0] and not ok[1]


def test_travel_and_config_refuse_bad_bodies_naming_the_field(stack: SimRobot) -> None:
    c = stack.client
    for body, field in (
        ({}, "direction"),
        ({"direction": [0, 0, 0, 0, 0, 0]}, "direction"),
        ({"direction": [0, 1, 0]}, "direction"),
        ({"direction": [0, 1, 0, 0, 0, 0], "from": [1, 2]}, "from"),
        ({"direction": [0, 1, 0, 0, 0, 0], "from": {"position": [5, 5, 5]}}, "from"),
        ({"direction": [0, 1, 0, 0, 0, 0], "to": 1}, "to"),
    ):
        with pytest.raises(InvalidRequestError) as err:
            c.request("travel", body)
        assert err.value.details["field"] == field
    cases: list[tuple[Any, str]] = [
        ({"dt": 0.002}, "dt"),
        ({"soft_limits": {"min": [0] * 6}}, "soft_limits.max"),
        ([], "body"),
    ]
    for body, field in cases:
        with pytest.raises(InvalidRequestError) as err:
            c.request("config", json.dumps(body).encode())
        assert err.value.details["field"] == field
    with pytest.raises(InvalidRequestError):
        c.request("config_read", {"soft_limits": None})


# ---- the command line -------------------------------------------------------------------


def test_the_command_line_sends_trajectories_config_and_travel(
    stack: SimRobot, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`prrs trajectory FILE.csv --mm --deg --check`, `prrs config`, `prrs travel` against
    the stack (a check: no simulated time needs to pass)."""
    from service.cli import main

    net = ["--robot-id", stack.stack.robot_id, "--connect", stack.stack.endpoint, "--json"]
    times, poses = _timed(pose_cmd(stack), n=51, T=1.5)
    rows = [
        [t, *(np.asarray(p["position"]) * 1e3), *np.degrees(p["rpy"])]
        for t, p in zip(times, poses, strict=True)
    ]
    csv = tmp_path / "traj.csv"
    csv.write_text(
        "t,x,y,z,roll,pitch,yaw\n" + "\n".join(",".join(repr(float(x)) for x in r) for r in rows)
    )
    assert main(["trajectory", str(csv), "--mm", "--deg", "--check", *net]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["kind"] == "trajectory" and abs(out["duration"] - 1.5) < 1e-12

    high = [float(v) * 1e3 for v in HOME + 0.05] + [10.0] * 3
    low = [float(v) * 1e3 for v in HOME - 0.05] + [-10.0] * 3
    args = ["--mm", "--deg", "--soft-min", *map(str, low), "--soft-max", *map(str, high)]
    assert main(["config", *args, *net]) == 0
    box = json.loads(capsys.readouterr().out)["soft_limits"]
    np.testing.assert_allclose(box["max"], [*(HOME + 0.05), *np.radians([10.0] * 3)], atol=1e-15)
    assert main(["config", "--clear-soft-limits", *net]) == 0
    assert json.loads(capsys.readouterr().out)["soft_limits"] is None

    assert main(["travel", "--direction", "0", "1", "0", "0", "0", "0", *net]) == 0
    along_y = json.loads(capsys.readouterr().out)["distance"]
    assert along_y == stack.client.travel([0, 1, 0, 0, 0, 0])["distance"]
