"""The MuJoCo model of the robot, checked against our own kinematics: home is qpos0, our
joint and twist conventions are MuJoCo's, and MuJoCo's inverse-dynamics slider forces
drive its forward physics along the planned motion with the loops closed."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from control import inverse_kinematics, matrix_from_rpy
from control.screws import exp_so3
from control.sim.mujoco_model import (
    build_mjcf,
    inverse_dynamics,
    load_mujoco,
    loop_error,
    platform_pose,
    set_state,
    simulate,
    solve_inverse_dynamics,
)
from tests.control.default_robot import HOME, ROBOT

MR = load_mujoco(ROBOT)
P0, R0 = ROBOT.g_st0[:3, 3], ROBOT.g_st0[:3, :3]
H = 1e-5  # [s], central-difference step for joint rates and accelerations


def _random_poses(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """n poses within ±30 mm / ±5° of home."""
    rng = np.random.default_rng(seed)
    x = HOME + rng.uniform(-1, 1, (n, 6)) * [
        0.03,
        0.03,
        0.03,
        np.radians(5),
        np.radians(5),
        np.radians(5),
    ]
    return x[:, :3], matrix_from_rpy(x[:, 3:])


class Motion:
    """p(t) = p0 + s(t)·dp, R(t) = exp(s(t)·α·k̂) R_start with a cycloid s from rest to
    rest over T: the twist is ṡ [dp; α k] and the acceleration s̈ [dp; α k], both exactly.
    R_start away from home makes Rᵀk ≠ k, so a world/body mix-up of ω or ω̇ shows."""

    def __init__(
        self, dp: np.ndarray, axis: np.ndarray, angle: float, T: float, rpy_start: np.ndarray
    ) -> None:
        self.dp, self.k, self.angle, self.T = dp, axis / np.linalg.norm(axis), angle, T
        self.R_start = matrix_from_rpy(rpy_start)

    def _s(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = 2 * np.pi / self.T
        tc = np.clip(t, 0.0, self.T)
        on = (t >= 0) & (t <= self.T)
        s = tc / self.T - np.sin(w * tc) / (2 * np.pi)
        return s, on * (1 - np.cos(w * tc)) / self.T, on * w * np.sin(w * tc) / self.T

    def pose(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = self._s(np.atleast_1d(t))[0]
        return P0 + s[:, None] * self.dp, exp_so3(self.angle * s[:, None] * self.k) @ self.R_start

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """position, rotation, twist, accel, joints, joint rates, joint accels at t (N,)."""
        t = np.atleast_1d(t)
        _, s1, s2 = self._s(t)
        screw = np.concatenate([self.dp, self.angle * self.k])
        th = [inverse_kinematics(ROBOT, *self.pose(t + o)).joints for o in (-H, 0.0, H)]
        p, R = self.pose(t)
        return (
            p,
            R,
            s1[:, None] * screw,
            s2[:, None] * screw,
            th[1],
            (th[2] - th[0]) / (2 * H),
            (th[2] - 2 * th[1] + th[0]) / H**2,
        )


def test_mjcf_compiles_and_qpos0_is_home() -> None:
    """The MJCF compiles to 24 dofs and 6 motors on the slide joints with gear 1; at qpos0
    every connect site pair coincides (< 1e-12 m) and the platform body is at g_st0."""
    m = mujoco.MjModel.from_xml_string(build_mjcf(ROBOT))
    assert (m.nq, m.nv, m.nu, m.neq) == (25, 24, 6, 6)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    assert loop_error(MR, d) < 1e-12
    p, R = platform_pose(MR, d)
    np.testing.assert_allclose(p, P0, atol=1e-15)
    np.testing.assert_allclose(R, R0, atol=1e-15)
    np.testing.assert_allclose(d.site_xpos[MR.tip_sites], ROBOT.joint_centres_home[:, 1])
    expected_B = np.zeros((6, 24))
    expected_B[np.arange(6), MR.slide_dof] = 1.0
    np.testing.assert_array_equal(MR.B, expected_B)


def _body_inertia(m: mujoco.MjModel, name: str) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, COM (body frame) and full inertia about the COM (body axes) as compiled."""
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
    q9 = np.empty(9)
    mujoco.mju_quat2Mat(q9, m.body_iquat[b])
    Q = q9.reshape(3, 3)
    return float(m.body_mass[b]), m.body_ipos[b], Q @ np.diag(m.body_inertia[b]) @ Q.T


def test_masses_and_inertias_are_the_robots() -> None:
    """MuJoCo's compiled bodies carry the robot's masses, COMs and inertia tensors: the
    platform's in platform axes, each rod's in the rod frame (z along B → A, x = u2)."""
    m = MR.model
    mass, com, I = _body_inertia(m, "platform")
    assert mass == pytest.approx(ROBOT.platform_mass)
    np.testing.assert_allclose(com, ROBOT.platform_com, atol=1e-15)
    np.testing.assert_allclose(I, ROBOT.platform_inertia, atol=1e-12)
    for i in range(6):
        B, A = ROBOT.joint_centres_home[i]
        mass, com, I = _body_inertia(m, f"rod{i}")
        assert mass == pytest.approx(ROBOT.rod_mass[i])
        np.testing.assert_allclose(com, ROBOT.rod_com_fraction[i] * (A - B), atol=1e-15)
        z = (A - B) / np.linalg.norm(A - B)
        x = ROBOT.universal_axes[i, 1]
        F = np.column_stack([x, np.cross(z, x), z])
        np.testing.assert_allclose(F.T @ I @ F, ROBOT.rod_inertia[i], atol=1e-12)
        assert _body_inertia(m, f"slider{i}")[0] == pytest.approx(ROBOT.slider_mass[i])


def test_our_joint_and_twist_conventions_are_mujocos() -> None:
    """For random poses near home and random twists, MuJoCo set from our IK joints (and
    their finite-difference rates) closes every loop (< 1e-9 m), puts the platform at our
    pose with its sites at p + R a_i, and its connect sites move together (< 1e-8 m/s)."""
    n = 20
    p, R = _random_poses(n, seed=7)
    rng = np.random.default_rng(8)
    twist = rng.uniform(-1, 1, (n, 6)) * [0.1, 0.1, 0.1, 0.5, 0.5, 0.5]
    th = inverse_kinematics(ROBOT, p, R).joints
    # Constant twist through each pose: p + v t, exp(ω t) R (ω in the base frame).
    ahead = inverse_kinematics(ROBOT, p + H * twist[:, :3], exp_so3(H * twist[:, 3:]) @ R)
    behind = inverse_kinematics(ROBOT, p - H * twist[:, :3], exp_so3(-H * twist[:, 3:]) @ R)
    rates = (ahead.joints - behind.joints) / (2 * H)
    m, d = MR.model, mujoco.MjData(MR.model)
    jp, jr = np.empty((3, m.nv)), np.empty((3, m.nv))
    for k in range(n):
        set_state(MR, d, p[k], R[k], twist[k], th[k], rates[k])
        mujoco.mj_fwdPosition(m, d)
        assert loop_error(MR, d) < 1e-9
        pk, Rk = platform_pose(MR, d)
        np.testing.assert_allclose(pk, p[k], atol=1e-15)
        np.testing.assert_allclose(Rk, R[k], atol=1e-14)
        np.testing.assert_allclose(
            d.site_xpos[MR.ball_sites], p[k] + ROBOT.platform_joints @ R[k].T, atol=1e-15
        )
        for tip, ball in zip(MR.tip_sites, MR.ball_sites, strict=True):
            mujoco.mj_jacSite(m, d, jp, jr, int(tip))
            v_tip = jp @ d.qvel
            mujoco.mj_jacSite(m, d, jp, jr, int(ball))
            assert np.linalg.norm(v_tip - jp @ d.qvel) < 1e-8


def test_feedforward_tracks_with_loops_closed() -> None:
    """Open-loop inverse-dynamics forces of a 1 s rest-to-rest move (20 mm Y, 5 mm X,
    −10 mm Z, 3° about a skew axis, starting tilted by a few degrees), stepped with RK4 at
    1 ms: the least-squares residual is < 1e-9 of the forces, the loops stay closed within
    1e-6 m and the platform follows the plan within 0.1 mm (forces sampled at mid-step, as
    RK4 holds ctrl over a step)."""
    motion = Motion(
        np.array([0.005, 0.02, -0.01]),
        np.array([1.0, 2.0, 3.0]),
        np.radians(3),
        1.0,
        np.radians([3.0, -4.0, 5.0]),
    )
    dt = MR.model.opt.timestep
    steps = round(motion.T / dt)
    result = solve_inverse_dynamics(MR, *motion.sample((np.arange(steps) + 0.5) * dt))
    forces = result.forces
    assert np.all(np.isfinite(forces)) and np.abs(forces).max() > 1.0
    assert result.residual.max() < 1e-9 * np.abs(forces).max()

    d = mujoco.MjData(MR.model)
    p, R, tw, _, th, rates, _ = motion.sample(np.array([0.0]))
    set_state(MR, d, p[0], R[0], tw[0], th[0], rates[0])
    t, pos, rot, err = simulate(
        MR, d, lambda t, _d: forces[min(round(t / dt), steps - 1)], motion.T
    )
    assert len(t) == steps + 1 and t[-1] == pytest.approx(motion.T)
    p_plan, R_plan = motion.pose(t)
    assert err.max() < 1e-6
    assert np.linalg.norm(pos - p_plan, axis=1).max() < 1e-4
    # 0.1 mm at the platform radius, as an angle.
    assert np.abs(rot - R_plan).max() < 1e-4 / ROBOT.characteristic_length


@pytest.mark.parametrize("seed", [None, 1, 2, 3])
def test_static_forces_hold_the_robot_still(seed: int | None) -> None:
    """At rest at home (seed None) and at random poses near home: the constraint forces
    hold the platform's weight (force and moment); the inverse-dynamics forces leave no
    acceleration along any motion the loops allow (Nᵀ M q̈ ≈ 0, N spanning the null space
    of the connect Jacobian); q̈ is only the soft constraint's tiny regularization
    (< 1e-3 of the unforced q̈); 0.2 s of forward simulation keeps the platform within
    1e-6 m."""
    p, R = (P0[None], R0[None]) if seed is None else _random_poses(1, seed)
    th = inverse_kinematics(ROBOT, p, R).joints
    zero6, zero66 = np.zeros((1, 6)), np.zeros((1, 6, 6))
    result = solve_inverse_dynamics(MR, p, R, zero6, zero6, th, zero66, zero66)
    forces = result.forces[0]
    np.testing.assert_array_equal(
        forces, inverse_dynamics(MR, p, R, zero6, zero6, th, zero66, zero66)[0]
    )
    # λ_i is the platform's force on rod tip i, so −λ_i at A_i hold the platform's weight.
    lam = result.constraint_forces[0].reshape(6, 3)
    weight = ROBOT.platform_mass * ROBOT.gravity
    np.testing.assert_allclose(-lam.sum(axis=0) + weight, 0.0, atol=1e-9)
    moment = np.cross(ROBOT.platform_joints @ R[0].T, -lam).sum(axis=0)
    np.testing.assert_allclose(moment + np.cross(R[0] @ ROBOT.platform_com, weight), 0, atol=1e-9)
    m = MR.model
    unforced = mujoco.MjData(m)
    set_state(MR, unforced, p[0], R[0], zero6[0], th[0], zero66[0])
    mujoco.mj_forward(m, unforced)
    d = mujoco.MjData(m)
    set_state(MR, d, p[0], R[0], zero6[0], th[0], zero66[0])
    d.ctrl[:] = forces
    mujoco.mj_forward(m, d)
    M = np.empty((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    J = d.efc_J.reshape(d.nefc, m.nv)
    N = np.linalg.svd(J)[2][d.nefc :].T  # feasible motions, (24, 6)
    assert np.abs(N.T @ M @ d.qacc).max() < 1e-12 * np.abs(N.T @ M @ unforced.qacc).max()
    assert np.abs(d.qacc).max() < 1e-3 * np.abs(unforced.qacc).max()

    _, pos, rot, err = simulate(MR, d, lambda _t, _d: forces, 0.2)
    assert np.linalg.norm(pos - p[0], axis=1).max() < 1e-6
    assert np.abs(rot - R[0]).max() < 1e-6 / ROBOT.characteristic_length
    assert err.max() < 1e-6
