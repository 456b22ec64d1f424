"""The control laws: drive PD + feedforward and task-space computed torque, against hand
computed numbers, against the M(x), h(x, ẋ) form, and in closed loop on the MuJoCo plant."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from control import inverse_kinematics
from control.dynamics import platform_dynamics
from control.errors import InvalidRequestError
from control.laws import (
    DriveGains,
    SliderState,
    TaskGains,
    TaskSetpoint,
    computed_torque,
    drive_pd,
)
from control.robot import Robot, robot_from_dict
from control.screws import exp_so3, rotation_about_axis
from control.sim.plant import DriveSamples, MujocoPlant, PlantConfig
from tests.control.default_robot import HOME_P, HOME_R, ROBOT, default_description
from tests.control.motion import quintic

DT = 1e-3


# ---- drive PD ---------------------------------------------------------------------------


def test_drive_pd_step_against_hand_computed_numbers() -> None:
    """τ = τ_ff + kp (q_ref − q) + kd (q̇_ref − q̇) [+ ki ∫e], slider by slider."""
    q_ref = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    q = q_ref - [0.001, -0.002, 0.0, 0.0005, 0.0, 0.0]
    qd_ref = np.array([0.1, 0.0, 0.0, 0.0, 0.0, -0.2])
    qd = np.array([0.05, 0.0, 0.01, 0.0, 0.0, 0.0])
    tau_ff = np.array([10.0, -5.0, 0.0, 0.0, 1.0, 2.0])
    # kp e = [10, −20, 0, 5, 0, 0], kd ė = [5, 0, −1, 0, 0, −20]
    gains = DriveGains(kp=1e4, kd=100.0)
    np.testing.assert_allclose(
        drive_pd(q_ref, qd_ref, tau_ff, q, qd, gains), [25, -25, -1, 5, 1, -18], atol=1e-12
    )
    per_slider = DriveGains(kp=[1e4, 2e4, 1e4, 1e4, 1e4, 1e4], kd=100.0, ki=1e5)
    integral = np.array([1e-4, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(
        drive_pd(q_ref, qd_ref, tau_ff, q, qd, per_slider, integral=integral),
        [35, -45, -1, 5, 1, -18],
        atol=1e-12,
    )
    # Without the integral state the ki term is left out.
    np.testing.assert_allclose(
        drive_pd(q_ref, qd_ref, tau_ff, q, qd, per_slider), [25, -45, -1, 5, 1, -18], atol=1e-12
    )
    # Batched: each row is its own sample.
    batch = drive_pd(
        np.stack([q_ref, q_ref]), np.stack([qd_ref, qd_ref]), np.stack([tau_ff, -tau_ff]),
        np.stack([q, q_ref]), np.stack([qd, qd_ref]), gains,
    )  # fmt: skip
    np.testing.assert_allclose(batch, np.stack([[25, -25, -1, 5, 1, -18], -tau_ff]), atol=1e-12)


def test_drive_gains_for_bandwidth_and_validation() -> None:
    """for_bandwidth places m ë + kd ė + kp e = 0 at ω = 2π f with damping ζ; gains are
    numbers ≥ 0, one or six, stored read-only."""
    g = DriveGains.for_bandwidth(3.0, 25.0, zeta=0.7, integral_hz=2.0)
    w = 2 * np.pi * 25
    assert float(g.kp) == pytest.approx(3 * w**2)
    assert float(g.kd) == pytest.approx(2 * 0.7 * 3 * w)
    assert float(g.ki) == pytest.approx(3 * w**2 * 2 * np.pi * 2)
    poles = np.roots([3.0, float(g.kd), float(g.kp)])
    np.testing.assert_allclose(np.abs(poles), w, rtol=1e-12)
    assert isinstance(g.kp, np.ndarray) and not g.kp.flags.writeable
    for bad in ({"kp": -1.0, "kd": 0.0}, {"kp": [1.0, 2.0], "kd": 0.0}, {"kp": 1, "kd": np.nan}):
        with pytest.raises(InvalidRequestError):
            DriveGains(**bad)
    t = TaskGains.for_bandwidth(10.0)
    assert float(t.kp) == pytest.approx((2 * np.pi * 10) ** 2)
    assert float(t.kd) == pytest.approx(2 * 2 * np.pi * 10)


# ---- computed torque --------------------------------------------------------------------


def _light_robot() -> Robot:
    """The default geometry with (nearly) massless rods and sliders and the platform's
    centre of mass at its origin, so that Jᵀτ = [m (v̇ − g); I ω̇] at zero twist."""
    raw = default_description()
    raw["platform"]["com"] = [0.0, 0.0, 0.0]
    for ch in raw["chain"]:
        ch["rod"]["mass"], ch["slider"]["mass"] = 1e-12, 1e-12
        ch["rod"]["inertia"] = [[1e-15, 0, 0], [0, 1e-15, 0], [0, 0, 1e-16]]
    return robot_from_dict(raw)


def test_computed_torque_step_against_hand_computed_numbers() -> None:
    """At rest at home (R = I) with the desired pose 1 mm / −2 mm / 0.5 mm and 0.01 rad
    about z away, ẋ_d = [0.01, 0, …], ẍ_d = [0.1, 0, 0, 0, 0, 0.5], K_p = 400, K_d = 40:
    e = [0.001, −0.002, 0.0005, 0, 0, 0.01], a = ẍ_d + K_d ė + K_p e =
    [0.9, −0.8, 0.2, 0, 0, 4.5], so Jᵀτ = [6 (a_v − g); I a_ω] =
    [5.4, −4.8, 60.06, 0.0135, 0, 2.50335] (platform 6 kg, I_xz = 0.003, I_zz = 0.5563)."""
    robot = _light_robot()
    ik = inverse_kinematics(robot, HOME_P, HOME_R)
    desired = TaskSetpoint(
        position=HOME_P + [0.001, -0.002, 0.0005],
        rotation=rotation_about_axis(np.array([0.0, 0.0, 1.0]), 0.01) @ HOME_R,
        twist=np.array([0.01, 0, 0, 0, 0, 0]),
        accel=np.array([0.1, 0, 0, 0, 0, 0.5]),
    )
    guess = (HOME_P + [0.001, 0.0, -0.001], exp_so3(np.array([0.002, 0.0, 0.001])) @ HOME_R)
    out = computed_torque(
        robot, desired, SliderState(ik.sliders[0], np.zeros(6)), guess, TaskGains(400.0, 40.0)
    )
    np.testing.assert_allclose(out.position, HOME_P, atol=1e-12)
    np.testing.assert_allclose(out.rotation, HOME_R, atol=1e-12)
    np.testing.assert_allclose(out.twist, 0.0, atol=1e-15)
    np.testing.assert_allclose(out.error, [0.001, -0.002, 0.0005, 0, 0, 0.01], atol=1e-12)
    np.testing.assert_allclose(
        ik.jacobian[0].T @ out.tau, [5.4, -4.8, 60.06, 0.0135, 0.0, 2.50335], atol=1e-9
    )


def test_computed_torque_is_the_mass_matrix_form_with_estimated_state() -> None:
    """On the full robot, moving: τ = J⁻ᵀ (M (ẍ_d + K_d ė + K_p e) + h) with M, h from
    platform_dynamics at the pose estimated by FK and ẋ = J⁻¹ q̇ (1e-9 relative); the
    estimate is the pose and twist the sliders came from."""
    rng = np.random.default_rng(4)
    p = HOME_P + rng.uniform(-0.02, 0.02, 3)
    R = exp_so3(rng.uniform(-0.05, 0.05, 3)) @ HOME_R
    twist = rng.uniform(-1, 1, 6) * [0.1, 0.1, 0.1, 0.3, 0.3, 0.3]
    ik = inverse_kinematics(ROBOT, p, R)
    J = ik.jacobian[0]
    measured = SliderState(ik.sliders[0], J @ twist)
    desired = TaskSetpoint(
        p + [0.002, -0.001, 0.001],
        exp_so3(np.array([0.01, -0.02, 0.005])) @ R,
        twist + rng.uniform(-0.05, 0.05, 6),
        rng.uniform(-1, 1, 6),
    )
    gains = TaskGains(kp=[900, 900, 900, 400, 400, 400], kd=[60, 60, 60, 40, 40, 40])
    out = computed_torque(ROBOT, desired, measured, (HOME_P, HOME_R), gains)
    np.testing.assert_allclose(out.position, p, atol=1e-12)
    np.testing.assert_allclose(out.rotation, R, atol=1e-12)
    np.testing.assert_allclose(out.twist, twist, atol=1e-12)
    pd = platform_dynamics(ROBOT, ik, twist[None])
    a = desired.accel + gains.kd * (desired.twist - twist) + gains.kp * out.error
    expect = np.linalg.solve(J.T, pd.mass[0] @ a + pd.bias[0])
    np.testing.assert_allclose(out.tau, expect, rtol=0, atol=1e-9 * np.abs(expect).max())
    with pytest.raises(InvalidRequestError, match="complete"):
        computed_torque(ROBOT, desired, measured, (HOME_P, HOME_R), gains, model="newton")


# ---- computed torque in closed loop on the plant ----------------------------------------

MOVE_T = 0.5
CT_GAINS = TaskGains.for_bandwidth(20.0)


def _move(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The 6-D quintic the plant's tracking tests use too: 30 mm on x, y, z and 5° about
    each axis in 0.5 s."""
    return quintic(ROBOT, t, MOVE_T).arrays()


@dataclass(frozen=True)
class _Run:
    t: np.ndarray  # (K,) control instants [s]
    error: np.ndarray  # (K,) |true position − planned| [m]
    fk_gap: np.ndarray  # (K,) |FK estimate − MuJoCo's true position| [m]
    loop_error: np.ndarray  # (K,) [m]
    last_error: np.ndarray  # (6,) the law's pose error at the end [m, rad]


def _ct_run(mass_scale: float) -> _Run:
    """Computed torque every 1 ms on the plant, the drives in torque mode (zero gains,
    τ_ff = the law's force); 50 ms at rest, the move, 0.45 s holding the end."""
    plant = MujocoPlant(ROBOT, PlantConfig(gains=DriveGains(0.0, 0.0), mass_scale=mass_scale))
    t = np.arange(-50, round((MOVE_T + 0.45) / DT) + 1) * DT
    p, R, tw, ac = _move(t)
    plant.reset((p[0], R[0]), t0=float(t[0]))
    guess = (p[0], R[0])
    err, gap, loop = np.empty(len(t)), np.empty(len(t)), np.empty(len(t))
    out = None
    for k in range(len(t)):
        m = plant.measure()
        out = computed_torque(
            ROBOT, TaskSetpoint(p[k], R[k], tw[k], ac[k]), SliderState(m.q, m.qd), guess, CT_GAINS
        )
        guess = (out.position, out.rotation)
        true_p, _ = plant.pose()
        err[k] = np.linalg.norm(true_p - p[k])
        gap[k] = np.linalg.norm(out.position - true_p)
        loop[k] = plant.loop_error()
        plant.command(DriveSamples.force(plant.now, out.tau, m.q, m.qd))
        plant.advance(plant.now + DT)
    assert out is not None
    return _Run(t, err, gap, loop, out.error)


def test_computed_torque_tracks_the_move_and_estimates_the_true_pose() -> None:
    """Without perturbations computed torque (20 Hz error dynamics) tracks the 6-D move
    within 5 µm RMS and ends within 1 µm. Its FK estimate equals MuJoCo's pose exactly
    where the loops are closed (at the reset, 1e-12 m) and otherwise within twice MuJoCo's
    loop-closure error (the connect constraints are soft: ~4e-8 m under load)."""
    run = _ct_run(1.0)
    moving = (run.t >= 0) & (run.t <= MOVE_T)
    assert np.sqrt(np.mean(run.error[moving] ** 2)) < 5e-6
    assert run.error[-1] < 1e-6
    assert run.fk_gap[0] < 1e-12
    assert np.all(run.fk_gap <= 2.5 * run.loop_error + 1e-12)
    assert run.fk_gap.max() < 2e-7


def test_computed_torque_with_heavier_bodies_settles_at_the_predicted_offset() -> None:
    """With every body 10 % heavier, (1 + δ)(M ẍ + h) = M a + h: at rest the law settles
    where K_p e = δ M⁻¹ g(x), i.e. e = δ K_p⁻¹ M⁻¹ g (5 %, g the platform-space gravity
    term at the end pose), and tracks the move within 1.25× that offset."""
    run = _ct_run(1.1)
    p_end, R_end, _, _ = _move(np.array([MOVE_T]))
    ik = inverse_kinematics(ROBOT, p_end, R_end)
    pd = platform_dynamics(ROBOT, ik, np.zeros((1, 6)))
    predicted = 0.1 * np.linalg.solve(pd.mass[0], pd.gravity[0]) / CT_GAINS.kp
    np.testing.assert_allclose(run.last_error, predicted, atol=0.05 * np.abs(predicted).max())
    assert run.error.max() < 1.25 * np.linalg.norm(predicted[:3])
    assert np.linalg.norm(predicted[:3]) > 2e-5  # an offset worth predicting
