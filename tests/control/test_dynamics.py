"""Inverse dynamics against things we did not write the same way: the power balance of
the bodies' own energies, MuJoCo's inverse dynamics of the same robot, and statics."""

from __future__ import annotations

import numpy as np
import pytest

from control import InvalidRequestError, inverse_kinematics
from control.dynamics import (
    SliderFriction,
    complete_inverse_dynamics,
    inverse_dynamics,
    paper_inverse_dynamics,
    platform_dynamics,
)
from control.rates import chain_rates
from control.robot import robot_from_dict
from control.screws import log_so3, rotation_about_axis
from control.sim.mujoco_model import inverse_dynamics as mujoco_inverse_dynamics
from control.sim.mujoco_model import load_mujoco
from tests.control.default_robot import ROBOT, default_description
from tests.control.motion import Motion, central_difference, sinusoidal

MJ = load_mujoco(ROBOT)


def _energy(
    t: np.ndarray, seed: int, amp: float, ang: float, freq: tuple[float, float]
) -> np.ndarray:
    """Total mechanical energy (N,) from body states: positions and orientations from the
    IK, velocities by central differences in time (nothing from the dynamics model)."""
    h = 1e-4

    def state(tt: np.ndarray):  # body positions and orientations at times tt
        m = sinusoidal(ROBOT, tt, seed=seed, amp=amp, ang=ang, freq=freq)
        ik = inverse_kinematics(ROBOT, m.position, m.rotation)
        B = np.stack(
            [ik.sliders, *np.broadcast_arrays(ROBOT.rail_y, ROBOT.rail_z, ik.sliders)[:2]], -1
        )
        A = m.position[:, None] + ik.arms
        u = ROBOT.universal_axes
        R_rod = rotation_about_axis(u[:, 0], ik.joints[..., 1]) @ rotation_about_axis(
            u[:, 1], ik.joints[..., 2]
        )
        f = ROBOT.rod_com_fraction[:, None]
        return (
            ik.sliders,
            B + f * (A - B),
            R_rod,
            m.position + m.rotation @ ROBOT.platform_com,
            m.rotation,
        )

    q, c_rod, R_rod, c_p, R_p = state(t)
    qd = central_difference(lambda s: state(s)[0], t, h)
    v_rod = central_difference(lambda s: state(s)[1], t, h)
    v_p = central_difference(lambda s: state(s)[3], t, h)

    def omega(idx: int) -> np.ndarray:
        Rp, Rm = state(t + h)[idx], state(t - h)[idx]
        Rp2, Rm2 = state(t + 2 * h)[idx], state(t - 2 * h)[idx]
        T = lambda X: np.swapaxes(X, -1, -2)  # noqa: E731
        return (8 * log_so3(Rp @ T(Rm)) - log_so3(Rp2 @ T(Rm2))) / (12 * h)

    w_rod, w_p = omega(2), omega(4)
    # Rod inertia in its frame (z along the rod, x = the second joint axis) rotated to base.
    d0 = ROBOT.joint_centres_home[:, 1] - ROBOT.joint_centres_home[:, 0]
    d0 = d0 / ROBOT.rod_length[:, None]
    u2 = ROBOT.universal_axes[:, 1]
    rod_frame = R_rod @ np.stack([u2, np.cross(d0, u2), d0], -1)
    I_rod = rod_frame @ ROBOT.rod_inertia @ np.swapaxes(rod_frame, -1, -2)
    I_p = R_p @ ROBOT.platform_inertia @ np.swapaxes(R_p, -1, -2)
    g = ROBOT.gravity
    kin = 0.5 * np.sum(ROBOT.slider_mass * qd**2, axis=1)
    kin += 0.5 * np.sum(ROBOT.rod_mass * np.sum(v_rod**2, -1), axis=1)
    kin += 0.5 * np.einsum("nki,nkij,nkj->n", w_rod, I_rod, w_rod)
    kin += 0.5 * ROBOT.platform_mass * np.sum(v_p**2, -1) + 0.5 * np.einsum(
        "ni,nij,nj->n", w_p, I_p, w_p
    )
    B = np.stack(
        [q, np.broadcast_to(ROBOT.rail_y, q.shape), np.broadcast_to(ROBOT.rail_z, q.shape)], -1
    )
    pot = -np.sum(ROBOT.slider_mass * (B @ g), axis=1) - np.sum(
        ROBOT.rod_mass * (c_rod @ g), axis=1
    )
    pot -= ROBOT.platform_mass * (c_p @ g)
    return kin + pot


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_power_of_the_drives_equals_the_rate_of_change_of_energy(seed: int) -> None:
    """Σ τ_i q̇_i = dE/dt (kinetic + potential of every body) to 1e-6 relative."""
    t = np.linspace(0.0, 1.5, 31)
    amp, ang, freq = 0.03, 0.06, (1.0, 3.0)
    m = sinusoidal(ROBOT, t, seed=seed, amp=amp, ang=ang, freq=freq)
    ik = inverse_kinematics(ROBOT, m.position, m.rotation)
    tau = complete_inverse_dynamics(ROBOT, ik, m.twist, m.accel)
    power = np.sum(tau * chain_rates(ROBOT, ik, m.twist, m.accel).qd, axis=1)
    dEdt = central_difference(lambda s: _energy(s, seed, amp, ang, freq), t, 1e-3)
    scale = np.max(np.abs(power))
    assert scale > 1.0  # the motion does real work
    np.testing.assert_allclose(power, dEdt, atol=1e-6 * scale, rtol=0)


def _mujoco_forces(m: Motion) -> tuple[np.ndarray, np.ndarray]:
    ik = inverse_kinematics(ROBOT, m.position, m.rotation)
    rt = chain_rates(ROBOT, ik, m.twist, m.accel)
    jr = np.zeros((len(m.t), 6, 6))
    ja = np.zeros((len(m.t), 6, 6))
    jr[..., :3], ja[..., :3] = rt.joint_rates, rt.joint_accels
    ours = complete_inverse_dynamics(ROBOT, ik, m.twist, m.accel, rates=rt)
    theirs = mujoco_inverse_dynamics(
        MJ, m.position, m.rotation, m.twist, m.accel, ik.joints, jr, ja
    )
    return ours, theirs


def _paper_case(kind: str) -> Motion:
    """The paper's cases from rest at 0.2 m/s²: 300 mm Y sweep (1.732 s), 200 mm lift (1.414 s)."""
    if kind == "sweep":
        T, axis, start = np.sqrt(2 * 0.3 / 0.2), 1, -0.15
    else:
        T, axis, start = np.sqrt(2 * 0.2 / 0.2), 2, -0.10
    t = np.arange(0.0, T, 1e-3)
    p = np.tile(np.asarray(ROBOT.home.position), (len(t), 1))
    p[:, axis] += start + 0.1 * t**2
    tw, ac = np.zeros((len(t), 6)), np.zeros((len(t), 6))
    tw[:, axis], ac[:, axis] = 0.2 * t, 0.2
    return Motion(t, p, np.broadcast_to(ROBOT.home.rotation, (len(t), 3, 3)), tw, ac)


@pytest.mark.parametrize("case", ["sweep", "lift", "random"])
def test_complete_model_agrees_with_mujoco(case: str) -> None:
    """RMS difference to MuJoCo's inverse dynamics ≤ 1 % of the peak force (measured ~1e-15)."""
    if case == "random":
        m = sinusoidal(ROBOT, np.linspace(0, 2, 401), seed=11, amp=0.03, ang=0.08, freq=(1.0, 3.0))
    else:
        m = _paper_case(case)[::10]
    ours, theirs = _mujoco_forces(m)
    peak = np.max(np.abs(theirs))
    rms = np.sqrt(np.mean((ours - theirs) ** 2))
    assert rms <= 0.01 * peak
    assert np.max(np.abs(ours - theirs)) <= 1e-9 * peak  # in fact they agree to rounding


def test_statics_balance_gravity_like_mujoco() -> None:
    """At rest the forces hold the weight: equal to MuJoCo's, and the same through the
    platform-space gravity term, at home and elsewhere."""
    x = np.array([[0, 0, 0, 0, 0, 0], [0.02, -0.1, 0.03, 0.03, -0.02, 0.05], [0, 0.15, 0, 0, 0, 0]])
    p = np.asarray(ROBOT.home.position) + x[:, :3]
    from control.pose import matrix_from_rpy

    R = matrix_from_rpy(x[:, 3:])
    m = Motion(np.zeros(3), p, R, np.zeros((3, 6)), np.zeros((3, 6)))
    ours, theirs = _mujoco_forces(m)
    np.testing.assert_allclose(ours, theirs, atol=1e-9)
    ik = inverse_kinematics(ROBOT, p, R)
    pd = platform_dynamics(ROBOT, ik, np.zeros((3, 6)))
    np.testing.assert_allclose(np.einsum("nji,nj->ni", ik.jacobian, ours), pd.gravity, atol=1e-9)
    # Independent of any model: with (nearly) massless rods and sliders the drives carry
    # exactly the platform's weight, Jᵀτ = [−m g; r_c × (−m g)].
    raw = default_description()
    for ch in raw["chain"]:
        ch["rod"]["mass"], ch["slider"]["mass"] = 1e-12, 1e-12
    light = robot_from_dict(raw)
    ik = inverse_kinematics(light, p, R)
    tau = complete_inverse_dynamics(light, ik, np.zeros((3, 6)), np.zeros((3, 6)))
    weight = -light.platform_mass * light.gravity
    rc = R @ light.platform_com
    expect = np.concatenate([np.tile(weight, (3, 1)), np.cross(rc, weight)], axis=1)
    np.testing.assert_allclose(np.einsum("nji,nj->ni", ik.jacobian, tau), expect, atol=1e-9)


def test_platform_mass_matrix_is_symmetric_positive_and_gives_the_kinetic_energy() -> None:
    """M(x) is SPD and ½ ẋᵀ M ẋ is the kinetic energy the power balance integrates."""
    m = sinusoidal(ROBOT, np.linspace(0, 1, 7), seed=5)
    ik = inverse_kinematics(ROBOT, m.position, m.rotation)
    pd = platform_dynamics(ROBOT, ik, m.twist)
    np.testing.assert_allclose(pd.mass, np.swapaxes(pd.mass, -1, -2), atol=1e-10)
    assert np.all(np.linalg.eigvalsh(pd.mass) > 0)
    tau = complete_inverse_dynamics(ROBOT, ik, m.twist, m.accel)
    JT_tau = np.einsum("nji,nj->ni", ik.jacobian, tau)
    np.testing.assert_allclose(
        JT_tau, np.einsum("nij,nj->ni", pd.mass, m.accel) + pd.bias, atol=1e-9
    )


def test_friction_adds_viscous_and_coulomb_force() -> None:
    """Friction adds b·q̇ + F_c·tanh(q̇/ε) to each slider force and nothing else."""
    m = sinusoidal(ROBOT, np.linspace(0, 1, 11), seed=6)
    ik = inverse_kinematics(ROBOT, m.position, m.rotation)
    fr = SliderFriction(viscous=20.0, coulomb=5.0, smoothing=1e-3)
    qd = chain_rates(ROBOT, ik, m.twist, m.accel).qd
    diff = complete_inverse_dynamics(
        ROBOT, ik, m.twist, m.accel, friction=fr
    ) - complete_inverse_dynamics(ROBOT, ik, m.twist, m.accel)
    np.testing.assert_allclose(diff, 20.0 * qd + 5.0 * np.tanh(qd / 1e-3), atol=1e-10)


def test_paper_model_is_close_but_not_equal_on_its_own_cases() -> None:
    """The paper's simplified model lands within 30 % RMS of the complete one but not on it."""
    m = _paper_case("sweep")[::20]
    ik = inverse_kinematics(ROBOT, m.position, m.rotation)
    full = complete_inverse_dynamics(ROBOT, ik, m.twist, m.accel)
    paper = paper_inverse_dynamics(ROBOT, ik, m.twist, m.accel)
    rel = np.sqrt(np.mean((paper - full) ** 2)) / np.max(np.abs(full))
    assert 1e-3 < rel < 0.3


def test_unknown_model_name_is_refused() -> None:
    """A model name that does not exist is an invalid request naming the choices."""
    with pytest.raises(InvalidRequestError, match="complete"):
        inverse_dynamics(ROBOT, [0, 0, -0.12], np.eye(3), np.zeros(6), np.zeros(6), model="newton")
