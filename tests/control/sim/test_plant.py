"""The MuJoCo plant behind its drives: feedforward + PD against PD alone on a perturbed
plant, saturation, the watchdog's brake, reset, command playback and the perturbations.

The feedforward is always computed from the unperturbed robot; the plant's physics has
other masses, friction and noise, so no test here is the model checking itself.
Run ``python -m tests.control.sim.test_plant`` to print the tracking table.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

import numpy as np
import pytest

from control import UnreachableError, inverse_kinematics, matrix_from_rpy
from control.dynamics import complete_inverse_dynamics
from control.errors import InvalidRequestError
from control.feedforward import slider_commands
from control.laws import DriveGains
from control.screws import log_so3
from control.sim.plant import (
    DriveFaultError,
    DriveSamples,
    Friction,
    MujocoPlant,
    Payload,
    PlantConfig,
    PlantTrace,
    perturbed_robot,
)
from tests.control.default_robot import HOME_P, HOME_R, ROBOT
from tests.control.motion import quintic

DT = 1e-3

#: platform position, rotation, twist, acceleration at times t (any shape (N,))
MotionFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]


def _paper(kind: str) -> tuple[float, MotionFn]:
    """The paper's cases from rest at 0.2 m/s² (as ``test_dynamics._paper_case``): the Y
    sweep −150 → +150 mm at home height (1.732 s) or the 200 mm lift from home z − 0.1 m
    (1.414 s); at rest at the start before t = 0, holding the final pose after T (the
    paper's motion ends at 0.35 / 0.28 m/s, so the hold is an abrupt stop)."""
    T, axis, start = (
        (np.sqrt(2 * 0.3 / 0.2), 1, -0.15) if kind == "sweep" else (np.sqrt(2.0), 2, -0.1)
    )

    def f(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        tc = np.clip(t, 0.0, T)
        moving = (t >= 0) & (t < T)
        p = np.tile(HOME_P, (len(t), 1))
        p[:, axis] += start + 0.1 * tc**2
        tw, ac = np.zeros((len(t), 6)), np.zeros((len(t), 6))
        tw[:, axis], ac[:, axis] = 0.2 * tc * moving, 0.2 * moving
        return p, np.broadcast_to(HOME_R, (len(t), 3, 3)), tw, ac

    return float(T), f


def _quintic() -> tuple[float, MotionFn]:
    """The 6-D quintic of :func:`tests.control.motion.quintic`: 30 mm on x, y, z and 5°
    about each axis in 0.5 s."""
    T = 0.5
    return T, lambda t: quintic(ROBOT, t, T).arrays()


MOTIONS: dict[str, Callable[[], tuple[float, MotionFn]]] = {
    "Y sweep": lambda: _paper("sweep"),
    "Z lift": lambda: _paper("lift"),
    "6-D quintic": _quintic,
}

#: 25 Hz on 3 kg, critically damped, integral at 2 Hz (the plant's default gains): the
#: integral is what lets PD alone reach 10 µm at all, since gravity alone would leave it
#: 0.1–0.5 mm off; it is too slow to follow the motion.
GAINS = DriveGains.for_bandwidth(3.0, 25.0, zeta=1.0, integral_hz=2.0)
NOISE_Q, NOISE_QD, SEED = 2e-7, 1e-4, 7  # [m], [m/s]: encoder-like noise
#: +5 % mass and inertia on every body, light friction, noise.
PERTURBED = PlantConfig(
    gains=GAINS,
    mass_scale=1.05,
    friction=Friction(2.0, 0.2),
    noise_q=NOISE_Q,
    noise_qd=NOISE_QD,
    seed=SEED,
)
#: +10 % mass and inertia on every body and nothing else.
HEAVY = PlantConfig(gains=GAINS, mass_scale=1.10)
PRE, POST = 0.5, 1.2  # [s] hold before the motion (both integrators settle), after it
SETTLE = 1e-5  # [m]


@dataclass(frozen=True)
class Tracking:
    rms: float  # [m], platform position error over the motion, true vs planned
    max: float  # [m], the same, largest
    settle: float  # [s] after the motion until the error stays below SETTLE
    final: float  # [m], error at the end of the hold
    max_force: float  # [N]
    loop_error: float  # [m], largest over the run
    step_time: float  # [s] wall time per physics step


def _commands(f: MotionFn, t: np.ndarray, feedforward: bool) -> DriveSamples:
    cmd = slider_commands(ROBOT, t, *f(t))
    tau = cmd.tau_ff if feedforward else np.zeros_like(cmd.tau_ff)
    return DriveSamples(cmd.t, cmd.q, cmd.qd, cmd.qdd, tau)


@cache
def _track(motion: str, config: PlantConfig, feedforward: bool) -> Tracking:
    """Play the motion (with PRE and POST holds) on the plant and measure the tracking."""
    import time

    T, f = MOTIONS[motion]()
    t = np.arange(round(-PRE / DT), round((T + POST) / DT) + 1) * DT
    plant = MujocoPlant(ROBOT, config)
    p0, R0, _, _ = f(t[:1])
    plant.reset((p0[0], R0[0]), t0=float(t[0]))
    plant.command(_commands(f, t, feedforward))
    start = time.perf_counter()
    tr = plant.advance(float(t[-1]))
    step_time = (time.perf_counter() - start) / len(tr.t)
    err = np.linalg.norm(tr.position - f(tr.t)[0], axis=1)
    moving = (tr.t >= 0) & (tr.t <= T)
    after = tr.t > T
    out = np.flatnonzero(err[after] >= SETTLE)
    settle = float(tr.t[after][out[-1]] + DT - T) if len(out) else 0.0
    return Tracking(
        rms=float(np.sqrt(np.mean(err[moving] ** 2))),
        max=float(err[moving].max()),
        settle=settle,
        final=float(err[-1]),
        max_force=float(np.abs(tr.force).max()),
        loop_error=float(tr.loop_error.max()),
        step_time=step_time,
    )


@pytest.mark.parametrize("motion", list(MOTIONS))
def test_feedforward_tracks_ten_times_better_than_pd_alone(motion: str) -> None:
    """On a plant with +5 % masses, friction and noise the feedforward does not know,
    FF + PD tracks the planned platform position ≥ 10× better (RMS over the motion) than
    PD alone at the same gains, and both settle within 10 µm of the final pose and stay
    there (settled ≥ 0.2 s before the end of the hold)."""
    ff, pd = _track(motion, PERTURBED, True), _track(motion, PERTURBED, False)
    assert pd.rms >= 10 * ff.rms, (ff, pd)
    for run in (ff, pd):
        assert run.settle <= POST - 0.2, run
        assert run.final < SETTLE
        assert run.loop_error < 1e-6  # the physics stays a closed-loop robot throughout


@pytest.mark.parametrize("motion", list(MOTIONS))
def test_with_ten_percent_heavier_bodies_only_the_model_error_is_left(motion: str) -> None:
    """With every mass and inertia 10 % heavier (nothing else), the dynamic load is 1.1×
    the model's and FF removes all but 0.1× of it, so for linear drive loops the ratio of
    errors is at most 1.1/0.1 = 11: it reaches ≥ 11/1.15 (the residual is the mass error
    and nothing else of the plant)."""
    ff, pd = _track(motion, HEAVY, True), _track(motion, HEAVY, False)
    assert pd.rms >= 11 / 1.15 * ff.rms, (ff, pd)
    assert ff.final < SETTLE and pd.final < SETTLE


def tracking_table() -> str:
    """The table of both plants, for the record (``python -m tests.control.sim.test_plant``)."""
    rows = [
        "| plant | case | RMS FF+PD [µm] | RMS PD [µm] | ratio | max FF+PD [µm] | max PD [µm] "
        "| settle FF+PD [s] | settle PD [s] | step [µs] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, cfg in (("+5 % m, friction, noise", PERTURBED), ("+10 % m", HEAVY)):
        for motion in MOTIONS:
            ff, pd = _track(motion, cfg, True), _track(motion, cfg, False)
            rows.append(
                f"| {name} | {motion} | {ff.rms * 1e6:.2f} | {pd.rms * 1e6:.1f} "
                f"| {pd.rms / ff.rms:.1f} | {ff.max * 1e6:.1f} | {pd.max * 1e6:.1f} "
                f"| {ff.settle:.3f} | {pd.settle:.3f} | {ff.step_time * 1e6:.0f} |"
            )
    return "\n".join(rows)


# ---- reset, saturation, watchdog --------------------------------------------------------


def _poses() -> list[tuple[np.ndarray, np.ndarray]]:
    x = np.array([[0, 0, 0, 0, 0, 0], [0.02, -0.1, 0.03, 0.03, -0.02, 0.05], [0, 0.15, 0, 0, 0, 0]])
    return [(HOME_P + r[:3], matrix_from_rpy(r[3:])) for r in x]


def test_reset_puts_the_robot_at_rest_at_the_pose() -> None:
    """After reset(pose) every loop is closed (< 1e-9 m), every velocity is zero, the
    platform is at the pose and the sliders at its IK; an unreachable pose is refused."""
    plant = MujocoPlant(ROBOT, PlantConfig())
    for p, R in _poses():
        plant.advance(plant.now + 0.01)  # leave some state behind first
        plant.reset((p, R), t0=1.5)
        assert plant.now == 1.5 and not plant.braked
        assert plant.loop_error() < 1e-9
        assert np.all(plant.data.qvel == 0)
        pose_p, pose_R = plant.pose()
        np.testing.assert_allclose(pose_p, p, atol=1e-12)
        np.testing.assert_allclose(pose_R, R, atol=1e-12)
        np.testing.assert_allclose(
            plant.true_sliders(), inverse_kinematics(ROBOT, p, R).sliders[0], atol=1e-12
        )
        assert len(plant.history().t) == 0
    with pytest.raises(UnreachableError):
        plant.reset((HOME_P + [0, 0, 0.4], HOME_R))


def _static_force(p: np.ndarray, R: np.ndarray) -> np.ndarray:
    ik = inverse_kinematics(ROBOT, p, R)
    return complete_inverse_dynamics(ROBOT, ik, np.zeros((1, 6)), np.zeros((1, 6)))[0]


def _hold(t: np.ndarray, q: np.ndarray, tau: np.ndarray | float) -> DriveSamples:
    n = len(t)
    q = np.broadcast_to(q, (n, 6)).copy()
    return DriveSamples(t, q, np.zeros((n, 6)), np.zeros((n, 6)), np.broadcast_to(tau, (n, 6)))


def test_force_saturation_holds() -> None:
    """A 10 mm step of one slider's command at a 200 N limit: no applied force ever exceeds
    the limit, the drive does saturate (for several steps, other drives too), and the
    step still completes (anti-windup: within 10 µm after 0.5 s)."""
    plant = MujocoPlant(ROBOT, PlantConfig(force_limit=200.0))
    t = np.arange(0, 801) * DT
    q0 = plant.true_sliders()
    cmd = _hold(t, q0, _static_force(HOME_P, HOME_R))
    cmd.q[t >= 0.1, 0] += 0.01
    plant.command(cmd)
    tr = plant.advance(0.8)
    assert np.abs(tr.force).max() <= 200.0
    assert tr.saturated[:, 0].sum() >= 5
    np.testing.assert_array_equal(tr.saturated, np.abs(tr.force) == 200.0)
    assert np.abs(plant.true_sliders() - cmd.q[-1]).max() < 1e-5


def test_watchdog_brakes_when_commands_stop() -> None:
    """Commands of the fast move stop at its middle (0.25 s, top speed): the drives brake
    once no sample has covered the time for longer than the timeout, the
    sliders come to rest and stay within 0.3 mm of where they were at the brake (the
    stiff holding loop's gravity sag); commands are refused until reset."""
    cfg = PlantConfig(watchdog_timeout=0.02, noise_q=NOISE_Q, noise_qd=NOISE_QD, seed=SEED)
    _, f = _quintic()
    t = np.arange(0, 251) * DT
    plant = MujocoPlant(ROBOT, cfg)
    p, R, _, _ = f(t[:1])
    plant.reset((p[0], R[0]))
    plant.command(_commands(f, t, True))
    tr = plant.advance(1.5)
    assert plant.braked and plant.brake_time is not None
    # The last sample covers [0.25, 0.251); uncovered for more than 20 ms from there.
    assert 0.271 <= plant.brake_time <= 0.271 + 1.5 * DT
    k = int(np.searchsorted(tr.t, plant.brake_time - 1e-9))
    assert not tr.braking[:k].any() and tr.braking[k:].all()
    assert np.abs(tr.qd_true[k]).max() > 0.02  # still moving when it braked
    np.testing.assert_array_equal(tr.tau_ff[k:], 0.0)
    rest = tr.t > plant.brake_time + 0.5
    assert np.abs(tr.qd_true[rest]).max() < 1e-3
    assert np.abs(tr.q_true[rest] - tr.q_true[k]).max() < 3e-4
    assert tr.loop_error.max() < 1e-6
    with pytest.raises(DriveFaultError):
        plant.command(_commands(f, t + 1.5, True))
    plant.reset(ROBOT.home)
    assert not plant.braked
    plant.command(_hold(np.arange(0, 10) * DT, plant.true_sliders(), 0.0))


def test_watchdog_arms_with_the_first_command_and_brake_on_request() -> None:
    """Before any command the drives hold where they were reset and do not brake (they
    wait for their master); after a command stops coming, the watchdog brakes; brake()
    brakes at once and holds the measured position with zero feedforward."""
    plant = MujocoPlant(ROBOT, PlantConfig(watchdog_timeout=0.05))
    plant.reset(ROBOT.home, t0=2.0)
    plant.advance(2.2)
    assert plant.brake_time is None and not plant.braked
    q0 = plant.true_sliders()
    plant.command(_hold(np.array([2.2]), q0, _static_force(HOME_P, HOME_R)))
    plant.advance(2.4)
    assert plant.brake_time == pytest.approx(2.2 + DT + 0.05, abs=1.5 * DT)
    plant.reset(ROBOT.home)
    q0 = plant.true_sliders()
    plant.command(_hold(np.arange(0, 1001) * DT, q0, _static_force(HOME_P, HOME_R)))
    plant.advance(0.1)
    plant.brake()
    tr = plant.advance(0.6)
    assert tr.braking.all() and plant.brake_time == pytest.approx(0.1)
    np.testing.assert_allclose(tr.q_ref, np.broadcast_to(q0, tr.q_ref.shape), atol=1e-6)
    assert np.abs(plant.true_sliders() - q0).max() < 3e-4


# ---- command playback -------------------------------------------------------------------


def test_commands_play_at_their_timestamps_and_later_batches_supersede() -> None:
    """Zero-order hold of the latest sample at or before each step's midpoint. A batch
    replaces the queued samples from its first timestamp on and keeps earlier ones: one
    starting in the future leaves the sample in force until it starts, one starting in
    the past takes over at once. A sample covers one control period (the watchdog's view)."""
    plant = MujocoPlant(ROBOT, PlantConfig(gains=DriveGains(0.0, 0.0), watchdog_timeout=1.0))
    q0 = plant.true_sliders()

    def batch(first_ms: int, last_ms: int, value: float) -> DriveSamples:
        return _hold(np.arange(first_ms, last_ms + 1) * DT, q0 + value, 0.0)

    plant.command(batch(0, 29, 1.0))
    plant.command(batch(20, 39, 2.0))  # supersedes 20…29 ms of the first
    parts = [plant.advance(0.01)]
    plant.command(batch(15, 24, 3.0))  # from the future on: drops the whole second batch
    parts.append(plant.advance(0.03))
    plant.command(batch(20, 45, 4.0))  # from the past: replaces the sample in force (24 ms)
    parts.append(plant.advance(0.05))
    tr = PlantTrace.concatenate(parts)
    mid = tr.t + DT / 2
    expect = np.select([mid >= 0.03, mid >= 0.015], [4.0, 3.0], 1.0)
    np.testing.assert_allclose(tr.q_ref[:, 0] - q0[0], expect, atol=1e-12)
    gap = (mid > 0.025) & (mid < 0.03)  # after the third batch's last sample + 1 ms
    assert tr.covered[mid < 0.025].all() and not tr.covered[gap].any()
    assert tr.covered[(mid > 0.03) & (mid < 0.046)].all() and not tr.covered[mid > 0.046].any()
    with pytest.raises(InvalidRequestError, match="increasing"):
        plant.command(_hold(np.array([0.1, 0.1]), q0, 0.0))


def test_runs_are_deterministic_for_a_seed() -> None:
    """The same config and seed give bit-identical traces; another seed other noise."""
    _, f = _quintic()
    t = np.arange(0, 201) * DT

    def run(seed: int) -> PlantTrace:
        plant = MujocoPlant(ROBOT, PlantConfig(noise_q=1e-6, noise_qd=1e-3, seed=seed))
        p, R, _, _ = f(t[:1])
        plant.reset((p[0], R[0]))
        plant.command(_commands(f, t, True))
        return plant.advance(0.2)

    a, b, c = run(3), run(3), run(4)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.position, b.position)
    assert not np.array_equal(a.q, c.q)
    assert np.std(a.q - a.q_true) == pytest.approx(1e-6, rel=0.1)


# ---- perturbations ----------------------------------------------------------------------


def test_disturbance_moves_the_platform_by_the_drives_compliance() -> None:
    """A constant wrench on the platform (at its centre of mass, base frame), with exact
    static feedforward and pure PD drives: the platform settles at δx = K_x⁻¹ w_origin
    with the drives' stiffness in platform space K_x = Jᵀ diag(kp) J and w_origin the
    wrench moved to the platform origin (2 %); the same as a function of time."""
    kp = 74000.0
    wrench = np.array([8.0, -5.0, 12.0, 0.4, 0.3, -0.5])
    p0, R0 = _poses()[1]
    ik = inverse_kinematics(ROBOT, p0, R0)
    J = ik.jacobian[0]
    rc = R0 @ ROBOT.platform_com
    w_o = np.concatenate([wrench[:3], wrench[3:] + np.cross(rc, wrench[:3])])
    expect = np.linalg.solve(J.T @ (kp * J), w_o)
    for dist in (wrench, lambda t: wrench * (t >= 0.05)):
        cfg = PlantConfig(gains=DriveGains(kp, 942.0), disturbance=dist)
        plant = MujocoPlant(ROBOT, cfg)
        plant.reset((p0, R0))
        plant.command(_hold(np.arange(0, 801) * DT, ik.sliders[0], _static_force(p0, R0)))
        plant.advance(0.8)
        p, R = plant.pose()
        moved = np.concatenate([p - p0, log_so3(R @ R0.T)])
        np.testing.assert_allclose(moved, expect, rtol=0, atol=0.02 * np.abs(expect).max())
        assert np.abs(expect[:3]).max() > 5e-5  # a displacement worth measuring


def test_perturbations_change_the_physics_only() -> None:
    """Mass scale and payload change MuJoCo's bodies (payload merged into the platform by
    the parallel-axis theorem), friction its slide joints; the planning robot is untouched."""
    payload = Payload(mass=1.5, offset=(0.1, -0.05, -0.04))
    cfg = PlantConfig(mass_scale=1.1, payload=payload, friction=Friction(7.0, 1.5))
    plant = MujocoPlant(ROBOT, cfg)
    m = plant.mj.model
    total = float(m.body_subtreemass[0])
    expect = 1.1 * (ROBOT.platform_mass + ROBOT.rod_mass.sum() + ROBOT.slider_mass.sum()) + 1.5
    assert total == pytest.approx(expect)
    assert ROBOT.platform_mass == 6.0 and plant.robot is ROBOT
    np.testing.assert_array_equal(m.dof_damping[plant.mj.slide_dof], 7.0)
    np.testing.assert_array_equal(m.dof_frictionloss[plant.mj.slide_dof], 1.5)
    # Merged platform: mass, COM and inertia about the origin are sums of the parts'.
    pr = perturbed_robot(ROBOT, 1.1, payload)
    r = np.asarray(payload.offset)
    assert pr.platform_mass == pytest.approx(1.1 * 6.0 + 1.5)
    np.testing.assert_allclose(
        pr.platform_mass * pr.platform_com, 1.1 * 6.0 * ROBOT.platform_com + 1.5 * r
    )

    def about_origin(I: np.ndarray, mass: float, c: np.ndarray) -> np.ndarray:
        return I + mass * (c @ c * np.eye(3) - np.outer(c, c))

    np.testing.assert_allclose(
        about_origin(pr.platform_inertia, pr.platform_mass, pr.platform_com),
        about_origin(1.1 * ROBOT.platform_inertia, 6.6, np.asarray(ROBOT.platform_com))
        + about_origin(np.zeros((3, 3)), 1.5, r),
        atol=1e-12,
    )
    b = plant.mj.platform_body
    assert float(m.body_mass[b]) == pytest.approx(pr.platform_mass)
    np.testing.assert_allclose(m.body_ipos[b], pr.platform_com, atol=1e-12)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"timestep": 0.0},
        {"control_period": -1e-3},
        {"mass_scale": 0.0},
        {"force_limit": float("nan")},
        {"noise_q": -1.0},
        {"friction": Friction(-1.0, 0.0)},
        {"payload": Payload(-1.0)},
    ],
)
def test_bad_config_is_refused(kwargs: dict[str, object]) -> None:
    """Every number of the config is checked when it is made, naming the field."""
    with pytest.raises(InvalidRequestError, match=next(iter(kwargs)).split("_")[0]):
        PlantConfig(**kwargs)  # type: ignore[arg-type]


def test_bad_commands_are_refused() -> None:
    """Commands of the wrong shape or with NaN are invalid requests; the queue is unchanged."""
    plant = MujocoPlant(ROBOT)
    good = _hold(np.arange(3) * DT, plant.true_sliders(), 0.0)
    with pytest.raises(InvalidRequestError, match="shape"):
        plant.command(DriveSamples(good.t, good.q[:, :5], good.qd, good.qdd, good.tau_ff))
    bad_q = good.q.copy()
    bad_q[1, 2] = np.nan
    with pytest.raises(InvalidRequestError, match="finite"):
        plant.command(DriveSamples(good.t, bad_q, good.qd, good.qdd, good.tau_ff))
    tr = plant.advance(0.002)
    np.testing.assert_array_equal(tr.covered, False)  # nothing was queued


if __name__ == "__main__":  # pragma: no cover - the report's table
    sys.stdout.write(tracking_table() + "\n")
