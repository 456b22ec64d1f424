"""The robot in MuJoCo: an independent physics engine to check our own dynamics against.

The MJCF is built from the :class:`~control.robot.Robot` fields only, in the home
configuration, so MuJoCo's ``qpos0`` is home and its joint coordinates are ours:

- chain i: a slider body at B_i (slide joint along base X, qpos = θ1 [m]), a rod body at
  B_i with two hinges through B_i, axes u1 then u2 at home (qpos = θ2, θ3 [rad]: MuJoCo
  composes a body's joints as R(u1, θ2)·R(u2, θ3), as our product of exponentials does),
  and a site at the rod tip A_i;
- the platform a free body whose frame is the platform frame, with one site per A_i;
- the spherical joints (θ4…θ6) are not dofs: each is an ``<equality><connect>`` of the
  rod-tip site to the platform site, nearly hard (:data:`SOLREF`, :data:`SOLIMP`). MuJoCo's
  default constraint softness leaves 1–2 mm of loop-closure error while the robot moves;
  with these and RK4 at a 1 ms step the loops stay closed to under 1e-6 m
  (:func:`loop_error`; ``docs/simulation.md`` has the measurements).

MuJoCo conventions that differ from ours (SI units throughout): the free joint's qpos is
[p; quat wxyz] and its qvel [v; ω_body] with v the velocity of the body origin in the
world frame and ω_body = Rᵀω the angular velocity in the BODY frame; its qacc is
[v̇; Rᵀω̇] (d/dt Rᵀω = Rᵀω̇, because the Ṙᵀω term is ω_b × ω_b = 0). Our twist [v; ω] has
both parts in the base frame. nv = 6·3 + 6 = 24.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from control.robot import Robot

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Nearly hard connect constraints (time constant 2 ms, impedance 0.9999): with RK4 at
#: dt = 1 ms these hold the loops closed to < 1e-6 m while moving, where MuJoCo's default
#: softness leaves 1–2 mm (measured with MuJoCo 4.0.1). implicitfast would need a step of
#: 0.25 ms or less, with solref = 2·dt, for the same.
SOLREF = "0.002 1"
SOLIMP = "0.9999 0.9999 0.001"
#: Rotational inertia [kg m²] of a slider body: it only translates, so any small
#: positive value does (MuJoCo refuses massless or inertia-less moving bodies).
SLIDER_INERTIA = 1e-6


def _f(v: Array | float) -> str:
    """Numbers that round-trip exactly, so home in the MJCF is home in the model."""
    # repr is the shortest string that reads back as the same double.
    return " ".join(repr(float(x)) for x in np.atleast_1d(np.asarray(v, dtype=float)).ravel())


def _full_inertia(I: Array) -> str:
    """MuJoCo's ``fullinertia`` order: Ixx Iyy Izz Ixy Ixz Iyz."""
    return _f(np.array([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]))


def build_mjcf(robot: Robot, *, timestep: float = 1e-3, integrator: str = "RK4") -> str:
    """MJCF text of ``robot``, its bodies placed at home (see the module docstring).

    Parameters
    ----------
    robot : the robot description; only its fields are used.
    timestep : integration step [s].
    integrator : MuJoCo integrator name ("RK4", "implicitfast", "Euler", ...). With
        implicitfast, keep dt ≤ 0.25 ms for the same loop closure.

    Actuator i is a motor on slide joint i with gear 1 and no control limit, so
    ``ctrl[i]`` is τ_i [N], the drive force on slider i along +X.
    """
    B, A = robot.joint_centres_home[:, 0], robot.joint_centres_home[:, 1]
    quat0 = np.empty(4)
    mujoco.mju_mat2Quat(quat0, np.ascontiguousarray(robot.g_st0[:3, :3]).ravel())
    world, sites, eqs, motors = [], [], [], []
    for i in range(6):
        u1, u2 = robot.universal_axes[i]
        rod = A[i] - B[i]
        # Rod frame: z along the rod B → A, x = u2 (⊥ the rod by construction), y = z × x.
        z = rod / np.linalg.norm(rod)
        x = u2 / np.linalg.norm(u2)
        F = np.column_stack([x, np.cross(z, x), z])
        I_rod = F @ robot.rod_inertia[i] @ F.T  # rod frame → rod body (world-aligned) axes
        world += [
            f'<body name="slider{i}" pos="{_f(B[i])}">',
            f'  <joint name="slide{i}" type="slide" axis="1 0 0"/>',
            f'  <inertial pos="0 0 0" mass="{_f(robot.slider_mass[i])}" '
            f'diaginertia="{_f(np.full(3, SLIDER_INERTIA))}"/>',
            f'  <body name="rod{i}">',
            f'    <joint name="u{i}a" type="hinge" pos="0 0 0" axis="{_f(u1)}"/>',
            f'    <joint name="u{i}b" type="hinge" pos="0 0 0" axis="{_f(u2)}"/>',
            f'    <inertial pos="{_f(robot.rod_com_fraction[i] * rod)}" '
            f'mass="{_f(robot.rod_mass[i])}" fullinertia="{_full_inertia(I_rod)}"/>',
            f'    <site name="tip{i}" pos="{_f(rod)}" size="0.005"/>',
            "  </body>",
            "</body>",
        ]
        sites.append(f'  <site name="ball{i}" pos="{_f(robot.platform_joints[i])}" size="0.005"/>')
        eqs.append(f'<connect site1="tip{i}" site2="ball{i}" solref="{SOLREF}" solimp="{SOLIMP}"/>')
        motors.append(f'<motor name="drive{i}" joint="slide{i}" gear="1"/>')
    world += [
        f'<body name="platform" pos="{_f(robot.g_st0[:3, 3])}" quat="{_f(quat0)}">',
        '  <freejoint name="platform"/>',
        f'  <inertial pos="{_f(robot.platform_com)}" mass="{_f(robot.platform_mass)}" '
        f'fullinertia="{_full_inertia(robot.platform_inertia)}"/>',
        *sites,
        "</body>",
    ]
    ind = "\n    "
    # Dense Jacobians: efc_J is then an (nefc, nv) matrix, no sparse unpacking.
    return f"""<mujoco model="{robot.name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{_f(timestep)}" integrator="{integrator}" gravity="{_f(robot.gravity)}"
          jacobian="dense">
    <flag contact="disable"/>
  </option>
  <worldbody>
    {ind.join(world)}
  </worldbody>
  <equality>
    {ind.join(eqs)}
  </equality>
  <actuator>
    {ind.join(motors)}
  </actuator>
</mujoco>
"""


@dataclass(frozen=True, eq=False)
class MujocoRobot:
    """A compiled model and where our coordinates live in it (all indices into MuJoCo arrays).

    ``model`` is mutable MuJoCo state: :func:`inverse_dynamics` toggles its equality flag
    during a call, so do not share one MujocoRobot between threads.
    """

    model: mujoco.MjModel
    slide_qpos: IntArray  # (6,) qpos address of θ1 of chain i
    slide_dof: IntArray  # (6,) dof address of θ1
    hinge_qpos: IntArray  # (6, 2) qpos addresses of θ2, θ3
    hinge_dof: IntArray  # (6, 2) dof addresses of θ2, θ3
    free_qpos: int  # platform [p (3), quat wxyz (4)]
    free_dof: int  # platform [v world (3), ω body (3)]
    platform_body: int
    tip_sites: IntArray  # (6,) rod-tip sites (at A_i on the rod)
    ball_sites: IntArray  # (6,) platform sites (at A_i on the platform)
    B: Array  # (nu, nv) actuator moment arms: generalized force = Bᵀ ctrl


def load_mujoco(robot: Robot, *, timestep: float = 1e-3, integrator: str = "RK4") -> MujocoRobot:
    """Compile :func:`build_mjcf` (same keywords) and look up the addresses."""
    m = mujoco.MjModel.from_xml_string(build_mjcf(robot, timestep=timestep, integrator=integrator))

    def jnt(name: str) -> int:
        return int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name))

    def site(name: str) -> int:
        return int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name))

    slides = [jnt(f"slide{i}") for i in range(6)]
    hinges = [[jnt(f"u{i}a"), jnt(f"u{i}b")] for i in range(6)]
    free = jnt("platform")
    # MuJoCo ≥ 3 stores actuator_moment compressed (row nnz/adr/colind); unpack it once,
    # it is constant here (gear 1 on slide joints).
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    B = np.zeros((m.nu, m.nv))
    mujoco.mju_sparse2dense(B, d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind)
    return MujocoRobot(
        model=m,
        slide_qpos=m.jnt_qposadr[slides].astype(np.int64),
        slide_dof=m.jnt_dofadr[slides].astype(np.int64),
        hinge_qpos=m.jnt_qposadr[np.array(hinges)].astype(np.int64),
        hinge_dof=m.jnt_dofadr[np.array(hinges)].astype(np.int64),
        free_qpos=int(m.jnt_qposadr[free]),
        free_dof=int(m.jnt_dofadr[free]),
        platform_body=int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "platform")),
        tip_sites=np.array([site(f"tip{i}") for i in range(6)], dtype=np.int64),
        ball_sites=np.array([site(f"ball{i}") for i in range(6)], dtype=np.int64),
        B=B,
    )


def set_state(
    mr: MujocoRobot,
    data: mujoco.MjData,
    position: Array,
    rotation: Array,
    twist: Array,
    joints: Array,
    joint_rates: Array,
) -> None:
    """Write our state into ``data.qpos`` / ``data.qvel`` (no derived quantities computed).

    Parameters
    ----------
    position : (3,) platform origin, base frame [m].
    rotation : (3, 3) platform orientation, base frame.
    twist : (6,) [v; ω], v the velocity of the platform origin [m/s], ω the angular
        velocity [rad/s], both in the base frame.
    joints, joint_rates : (6, 6) θ1…θ6 per chain and their rates; only θ1…θ3 are MuJoCo
        dofs (θ4…θ6 are the connect constraints).
    """
    R, tw = np.asarray(rotation, dtype=float), np.asarray(twist, dtype=float)
    a, v = mr.free_qpos, mr.free_dof
    data.qpos[mr.slide_qpos] = joints[:, 0]
    data.qpos[mr.hinge_qpos] = joints[:, 1:3]
    data.qpos[a : a + 3] = position
    mujoco.mju_mat2Quat(data.qpos[a + 3 : a + 7], np.ascontiguousarray(R).ravel())  # wxyz
    data.qvel[mr.slide_dof] = joint_rates[:, 0]
    data.qvel[mr.hinge_dof] = joint_rates[:, 1:3]
    data.qvel[v : v + 3] = tw[:3]
    data.qvel[v + 3 : v + 6] = R.T @ tw[3:]  # MuJoCo: angular velocity in the body frame


@dataclass(frozen=True)
class InverseDynamics:
    """Slider forces that produce a motion, and how exactly they do."""

    forces: Array  # (N, 6) τ_i [N] along +X
    constraint_forces: Array  # (N, 18) λ: force of the platform on rod tip i [N], world axes
    residual: Array  # (N,) max |[Bᵀ J_eqᵀ][u; λ] − qfrc_inverse| [N or N m]


def solve_inverse_dynamics(
    mr: MujocoRobot,
    position: Array,
    rotation: Array,
    twist: Array,
    accel: Array,
    joints: Array,
    joint_rates: Array,
    joint_accels: Array,
    *,
    data: mujoco.MjData | None = None,
) -> InverseDynamics:
    """Slider forces of N motion samples by MuJoCo's inverse dynamics of the open tree.

    Shapes as :func:`set_state` with a batch axis first; ``accel`` (N, 6) = [v̇; ω̇] in the
    base frame (v̇ the acceleration of the platform origin), ``joint_accels`` (N, 6, 6).

    ``mj_inverse`` with the loops closed would spread the answer over all 24 dofs, so it
    runs on the open tree (equality disabled), giving qfrc_inverse = M q̈ + c; the closed
    loops then require

    .. math:: \\mathrm{qfrc\\_inverse} = B^T u + J_{eq}^T \\lambda

    with B the actuator moment arms and J_eq (18 × 24) the connect constraints' Jacobian
    (``efc_J`` rows after ``mj_fwdPosition`` with equality on): 24 equations in 6 + 18
    unknowns, solved by least squares (square and regular away from singular poses).
    ``data`` is scratch space (a fresh MjData costs ~0.4 ms; pass one for single samples).
    """
    m = mr.model
    d = mujoco.MjData(m) if data is None else data
    n = len(position)
    A = np.empty((n, m.nv, 6 + 18))  # [Bᵀ, J_eqᵀ] per sample
    A[:, :, :6] = mr.B.T
    b = np.empty((n, m.nv))  # qfrc_inverse per sample
    v = mr.free_dof
    flags = m.opt.disableflags
    try:
        for k in range(n):
            set_state(mr, d, position[k], rotation[k], twist[k], joints[k], joint_rates[k])
            d.qacc[mr.slide_dof] = joint_accels[k][:, 0]
            d.qacc[mr.hinge_dof] = joint_accels[k][:, 1:3]
            d.qacc[v : v + 3] = accel[k][:3]
            d.qacc[v + 3 : v + 6] = rotation[k].T @ accel[k][3:]  # body-frame ω̇
            m.opt.disableflags = flags | mujoco.mjtDisableBit.mjDSBL_EQUALITY
            mujoco.mj_inverse(m, d)
            b[k] = d.qfrc_inverse
            m.opt.disableflags = flags
            mujoco.mj_fwdPosition(m, d)
            eq = d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
            # Dense efc_J (option jacobian="dense"), stored flat as nefc × nv.
            A[k, :, 6:] = d.efc_J.reshape(d.nefc, m.nv)[eq].T
    finally:
        m.opt.disableflags = flags
    # The system is square, so its least-squares solution is the solution: one batched
    # LAPACK solve costs ~2 µs a sample, lstsq ~65 µs. A singular pose falls back to lstsq.
    try:
        x = np.linalg.solve(A, b[..., None])[..., 0]
    except np.linalg.LinAlgError:
        x = np.array([np.linalg.lstsq(A[k], b[k], rcond=None)[0] for k in range(n)])
    residual = np.max(np.abs(np.einsum("nij,nj->ni", A, x) - b), axis=1)
    return InverseDynamics(x[:, :6], x[:, 6:], residual)


def inverse_dynamics(
    mr: MujocoRobot,
    position: Array,
    rotation: Array,
    twist: Array,
    accel: Array,
    joints: Array,
    joint_rates: Array,
    joint_accels: Array,
    *,
    data: mujoco.MjData | None = None,
) -> Array:
    """(N, 6) slider forces τ_i [N] of N motion samples: :func:`solve_inverse_dynamics`."""
    return solve_inverse_dynamics(
        mr, position, rotation, twist, accel, joints, joint_rates, joint_accels, data=data
    ).forces


def step(mr: MujocoRobot, data: mujoco.MjData, slider_forces: Array) -> None:
    """One physics step with slider forces τ (6,) [N], held constant over the step."""
    data.ctrl[:] = slider_forces
    mujoco.mj_step(mr.model, data)


def simulate(
    mr: MujocoRobot,
    data: mujoco.MjData,
    forces_fn: Callable[[float, mujoco.MjData], Array],
    duration: float,
) -> tuple[Array, Array, Array, Array]:
    """Step for ``duration`` [s] with τ = ``forces_fn(t, data)`` at each step start t.

    Returns (times (K+1,), positions (K+1, 3), rotations (K+1, 3, 3), loop errors (K+1,))
    of the platform, starting with the state ``data`` holds on entry.
    """
    steps = round(duration / mr.model.opt.timestep)
    t = np.empty(steps + 1)
    p, R, e = np.empty((steps + 1, 3)), np.empty((steps + 1, 3, 3)), np.empty(steps + 1)
    for k in range(steps + 1):
        # After mj_step the derived fields describe the state before the step: refresh.
        mujoco.mj_kinematics(mr.model, data)
        t[k] = data.time
        p[k], R[k] = platform_pose(mr, data)
        e[k] = loop_error(mr, data)
        if k < steps:
            step(mr, data, forces_fn(float(data.time), data))
    return t, p, R, e


def loop_error(mr: MujocoRobot, data: mujoco.MjData) -> float:
    """Largest distance [m] between paired rod-tip and platform sites (needs kinematics)."""
    gap = data.site_xpos[mr.tip_sites] - data.site_xpos[mr.ball_sites]
    return float(np.max(np.linalg.norm(gap, axis=1)))


def platform_pose(mr: MujocoRobot, data: mujoco.MjData) -> tuple[Array, Array]:
    """Platform frame (position (3,) [m], rotation (3, 3)) in the base frame."""
    b = mr.platform_body
    return data.xpos[b].copy(), data.xmat[b].reshape(3, 3).copy()
