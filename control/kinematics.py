"""Complete inverse kinematics, the velocity-projection Jacobian and forward kinematics.

Inverse kinematics follows the paper's four steps per chain (Liu, Zhao, Cai 2008, eq. 4–8):
the slider from the rod-length equation, the universal joint (θ2, θ3) and the first two
spherical angles (θ4, θ5) by Paden–Kahan subproblem 2, and θ6 by subproblem 1 (Murray,
Li, Sastry 1994, §3.2.2). Every kernel takes a batch axis first and loops over nothing.

Slider speeds follow from the velocity projection (paper eq. 9–16): the rod is rigid, so
its two ends have the same velocity component along n_i = A_i − B_i, and the slider moves
along X only, hence ẋ_i = [n'_i, R_i × n'_i]·[v; ω] with n'_i = n_i / n_ix.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from control.errors import ForwardKinematicsError, InvalidRequestError, UnreachableError
from control.pose import matrix_from_rpy, rpy_from_matrix
from control.robot import Robot

Array = NDArray[np.float64]


class ChainStatus(enum.IntFlag):
    """Why a chain cannot take a pose (flags, combined when several hold)."""

    OK = 0
    ROD_TOO_SHORT = 1  # the rod cannot reach from its rail to the platform joint
    STROKE_EXCEEDED = 2  # the slider would leave its stroke
    UNIVERSAL_LIMIT = 4  # |θ2| or |θ3| over the universal-joint limit
    SPHERICAL_LIMIT = 8  # the rod leaves the spherical joint's cone
    ILL_CONDITIONED = 16  # rod nearly perpendicular to its rail (|n_x|/l too small)
    SINGULAR = 32  # the whole pose: Jacobian condition number over the limit


_REASONS = {
    ChainStatus.ROD_TOO_SHORT: "rod too short to reach the platform joint",
    ChainStatus.STROKE_EXCEEDED: "slider outside its stroke",
    ChainStatus.UNIVERSAL_LIMIT: "universal joint past its angle limit",
    ChainStatus.SPHERICAL_LIMIT: "spherical joint past its cone limit",
    ChainStatus.ILL_CONDITIONED: "rod nearly perpendicular to its rail",
    ChainStatus.SINGULAR: "Jacobian too badly conditioned",
}


def explain(status: int) -> str:
    """Human sentence for a chain's status flags."""
    if status == 0:
        return "reachable"
    return "; ".join(text for flag, text in _REASONS.items() if status & flag)


@dataclass(frozen=True, eq=False)
class IKResult:
    """Complete inverse kinematics of N poses.

    sliders:  (N, 6) slider positions q_i [m] (base X of the universal-joint centre)
    joints:   (N, 6, 6) θ1…θ6 of every chain (θ1 [m] = q_i − q_home,i, θ2…θ6 [rad])
    status:   (N, 6) :class:`ChainStatus` flags (chain-level), 0 where the chain is fine
    jacobian: (N, 6, 6) slider speeds from the platform twist [v; ω] (base frame)
    rod_x:    (N, 6) x components n_ix of the rod vectors [m]. The Jacobian's first
              three columns are n_i / n_ix, so these six numbers per pose give the rods
              without the (N, 6, 3) array (the rate and dynamics kernels read them)
    rods:     (N, 6, 3) rod vectors n_i = A_i − B_i [m]             (built on first use)
    arms:     (N, 6, 3) R_i = A_i − p, platform origin to joint [m]  (built on first use)
    Values stay finite where a chain is not reachable; the status says why.
    """

    sliders: Array
    _joints: Array | None  # None: solved on first use of :attr:`joints` (see there)
    status: NDArray[np.uint8]
    jacobian: Array
    scale: float
    max_condition: float
    position: Array  # (N, 3) the poses solved, as given
    rotation: Array  # (N, 3, 3)
    rod_x: Array
    _robot: Robot
    _conditioned: NDArray[np.bool_] | None = None  # when the caller has measured it already

    @classmethod
    def without_joints(
        cls,
        robot: Robot,
        position: Array,
        rotation: Array,
        sliders: Array,
        status: NDArray[np.uint8],
        jacobian: Array,
        rod_x: Array,
        conditioned: NDArray[np.bool_],
    ) -> IKResult:
        """The result of a producer that solved only the sliders, the status, the Jacobian
        and its conditioning (the planner's compiled kernel, :mod:`planner.fused`): the
        passive joints are solved on first use of :attr:`joints`. Shapes as the fields'."""
        return cls(
            sliders=sliders,
            _joints=None,
            status=status,
            jacobian=jacobian,
            scale=robot.characteristic_length,
            max_condition=robot.limits.joints.max_condition,
            position=position,
            rotation=rotation,
            rod_x=rod_x,
            _robot=robot,
            _conditioned=conditioned,
        )

    @cached_property
    def joints(self) -> Array:
        """(N, 6, 6) θ1…θ6 of every chain. A producer that needs only the sliders, the
        Jacobian and the status (the planner's compiled kernel, :mod:`planner.fused`) may
        leave them out; they are then solved here, by :func:`inverse_kinematics`."""
        if self._joints is not None:
            return self._joints
        return inverse_kinematics(self._robot, self.position, self.rotation).joints

    @cached_property
    def rods(self) -> Array:
        """(N, 6, 3) rod vectors n_i = A_i − B_i [m]: n_ix · (first three Jacobian columns)."""
        return self.rod_x[..., None] * self.jacobian[..., :3]

    @cached_property
    def arms(self) -> Array:
        """(N, 6, 3) R_i = A_i − p in the base frame [m]."""
        return np.einsum("nij,kj->nki", self.rotation, self._robot.platform_joints)

    @cached_property
    def condition(self) -> Array:
        """(N,) condition number of the scaled Jacobian [J_v, J_ω / L] (L: platform radius)."""
        return jacobian_condition(self.jacobian, self.scale)

    @cached_property
    def conditioned(self) -> NDArray[np.bool_]:
        """(N,) condition number ≤ the robot's ``max_condition`` (exact, screened cheaply)."""
        if self._conditioned is not None:
            return self._conditioned
        return well_conditioned(self.jacobian, self.scale, self.max_condition)

    @cached_property
    def full_status(self) -> NDArray[np.uint8]:
        """(N, 6) status including the pose-level SINGULAR flag."""
        singular = np.where(self.conditioned, 0, int(ChainStatus.SINGULAR)).astype(np.uint8)
        return self.status | singular[:, None]

    @property
    def reachable(self) -> NDArray[np.bool_]:
        """(N,) True where every chain takes the pose and the Jacobian is conditioned."""
        return np.all(self.status == 0, axis=1) & self.conditioned

    def why(self, n: int = 0) -> list[str]:
        """Per chain, why pose ``n`` is not reachable (empty list when it is)."""
        out = [f"chain {i}: {explain(int(s))}" for i, s in enumerate(self.status[n]) if s]
        if not self.conditioned[n]:
            out.append(
                f"pose: Jacobian condition number {self.condition[n]:.3g} exceeds "
                f"{self.max_condition:g}"
            )
        return out


def _as_batch(position: ArrayLike, rotation: ArrayLike) -> tuple[Array, Array]:
    p = np.asarray(position, dtype=float)
    R = np.asarray(rotation, dtype=float)
    if p.ndim == 1:
        p, R = p[None], R[None]
    if p.ndim != 2 or p.shape[-1] != 3 or R.shape != (len(p), 3, 3):
        raise InvalidRequestError(
            f"poses: expected positions (N, 3) and rotations (N, 3, 3), got {p.shape} and {R.shape}"
        )
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(R))):
        raise InvalidRequestError("poses: expected finite numbers, got NaN or inf")
    return p, R


@dataclass(frozen=True, eq=False)
class _Constants:
    """Per-robot constants of the batch kernel, derived once from the model.

    The kernel works chain-major: every intermediate is a (6, B) array, so per-chain
    constants are (6, 1) columns that broadcast along the contiguous batch axis (an
    inner loop of length 6 would cost numpy several times more per element).
    ``W[k]`` (6, 9) maps vec(R) of a batch of rotations to one R-linear quantity of all
    six chains: k = 0…2 the arm components (R a_i)_k, k = 3…11 the entries
    M_i[a, b] = u_a · R R_homeᵀ u_b of the platform's rotation since home, seen in chain
    i's joint frame F_i = [u1, u2, u3].
    """

    W: Array  # (12, 6, 9)
    F: Array  # (3, 3, 6, 1): F[a, k] = component k of axis u_a, per chain
    a0: Array  # (6, 1): home rod in the joint frame, u1 component, divided by l²
    c0: Array  # (6, 1): the same, u3 component (its u2 component is 0)
    rail_y: Array  # (6, 1)
    rail_z: Array  # (6, 1)
    l2: Array  # (6, 1): rod length squared
    floor: Array  # (6, 1): smallest n_x² kept, so unreachable chains stay finite
    sign: Array  # (6, 1): assembly modes
    home: Array  # (6, 1): home slider positions
    lo: Array  # (6, 1): stroke minimum
    hi: Array  # (6, 1): stroke maximum
    short: Array  # (6, 1): n_x² below which the chain counts as ill-conditioned


@lru_cache(maxsize=16)
def _constants(robot: Robot) -> _Constants:
    F = robot.spherical_axes  # (6 chains, 3 axes, 3 comps): u1, u2, u3 = u1 × u2
    G = np.einsum("ji,naj->nia", robot.g_st0[:3, :3], F)  # R_homeᵀ u_b, (6, 3 comps, 3 b)
    W = np.zeros((12, 6, 9))
    for i in range(6):
        for k in range(3):
            W[k, i] = np.kron(np.eye(3)[k], robot.platform_joints[i])
        for a in range(3):
            for b in range(3):
                W[3 + 3 * a + b, i] = np.kron(F[i, a], G[i, :, b])
    rod = robot.joint_centres_home[:, 1] - robot.joint_centres_home[:, 0]
    l2 = robot.rod_length**2

    def col(v: Array) -> Array:
        return np.ascontiguousarray(v, dtype=float).reshape(6, 1)

    return _Constants(
        W=W,
        F=F.transpose(1, 2, 0)[..., None].copy(),
        a0=col(np.sum(rod * F[:, 0], axis=1) / l2),
        c0=col(np.sum(rod * F[:, 2], axis=1) / l2),
        rail_y=col(robot.rail_y),
        rail_z=col(robot.rail_z),
        l2=col(l2),
        floor=col((1e-9 * robot.rod_length) ** 2),
        sign=col(robot.assembly),
        home=col(robot.home_sliders),
        lo=col(robot.stroke[:, 0]),
        hi=col(robot.stroke[:, 1]),
        short=col((robot.limits.joints.min_rod_rail_cosine * robot.rod_length) ** 2),
    )


def _step1(
    c: _Constants, p: Array, ax: Array, ay: Array, az: Array, J: Array
) -> tuple[Array, Array, Array, Array, Array]:
    """Slider positions (paper §1 step 1) from the arms (6, B) per component, and the
    Jacobian rows [n'_i, R_i × n'_i] with n'_i = n_i / n_ix (paper eq. 14, 16) into
    ``J`` (B, 6, 6).

    Returns (sliders, nx, dy, dz, disc), each (6, B): the rod n_i = (nx, dy, dz) and
    disc = l² − Δy² − Δz² = n_x² (≤ 0 where the rod is too short).
    """
    dy = ay + (p[:, 1] - c.rail_y)
    dz = az + (p[:, 2] - c.rail_z)
    disc = c.l2 - dy * dy - dz * dz
    # Clamp so an unreachable chain still gets finite numbers; its status flags it.
    nx = np.sqrt(np.maximum(disc, c.floor))
    nx *= c.sign
    sliders = ax + (p[:, 0] - nx)
    jy, jz = dy / nx, dz / nx
    J[..., 0] = 1.0
    J[..., 1] = jy.T
    J[..., 2] = jz.T
    J[..., 3] = (ay * jz - az * jy).T
    J[..., 4] = (az - ax * jz).T
    J[..., 5] = (ax * jy - ay).T
    return sliders, nx, dy, dz, disc


def sliders_and_jacobian(
    robot: Robot, position: ArrayLike, rotation: ArrayLike
) -> tuple[Array, Array, Array]:
    """Step 1 of the inverse kinematics and the Jacobian, for N poses.

    Slider i solves ‖A_i − B_i‖² = l_i² with B_i = (q_i, y_i, z_i) on its rail (paper §1,
    step 1); of the two roots the assembly mode σ_i = sign(n_ix) picks one:
    q_i = A_ix − σ_i √(l_i² − Δy² − Δz²). Jacobian rows: paper eq. 14/16.

    Returns (sliders (N, 6), jacobian (N, 6, 6), disc (N, 6)) with
    ``disc`` = l² − Δy² − Δz² = n_x² (≤ 0 where the rod is too short).
    """
    p, R = _as_batch(position, rotation)
    c = _constants(robot)
    R9t = R.reshape(-1, 9).T
    J = np.empty((len(p), 6, 6))
    sliders, _, _, _, disc = _step1(c, p, c.W[0] @ R9t, c.W[1] @ R9t, c.W[2] @ R9t, J)
    return sliders.T, J, disc.T


def inverse_kinematics(robot: Robot, position: ArrayLike, rotation: ArrayLike) -> IKResult:
    """Complete inverse kinematics (every joint of every chain) of N poses.

    Parameters
    ----------
    position : (N, 3) platform origin in the base frame [m]
    rotation : (N, 3, 3) platform orientation in the base frame

    Implements paper eq. 4–8 with the reference configuration g_st(0) = home:

    .. math::
        e^{\\hat\\xi_2\\theta_2} e^{\\hat\\xi_3\\theta_3} q_a = e^{-\\hat\\xi_1\\theta_1} g_1 q_a,
        \\quad e^{\\hat\\xi_4\\theta_4} e^{\\hat\\xi_5\\theta_5} q_d = g_2 q_d,
        \\quad e^{\\hat\\xi_6\\theta_6} t = g_3 t

    Both subproblems 2 have perpendicular axes (u1 ⊥ u2, ξ4 ⊥ ξ5), so Murray's
    construction c = α k1 + β k2 ± γ k1×k2 has α = k1·q, β = k2·p, γ = ±√(|p|² − α² − β²)
    (Murray, Li, Sastry 1994, §3.2.2 with k1·k2 = 0); the sign of γ is the joint's
    assembly branch, the one that holds at home. In chain i's joint frame
    F_i = [u1, u2, u1×u2] every rotation left is planar, so the kernel solves them by
    atan2 and carries cosines and sines between the steps instead of 3×3 matrices.
    Eq. 8 (subproblem 1 for θ6) is applied to a point on ξ4, which is off ξ6 (the paper
    uses the platform origin, which can lie on ξ6 for some layouts); any such point gives
    the same θ6. Everything linear in R is one small matrix product per quantity; the rest
    is elementwise arithmetic on contiguous (N, 6) arrays. The general solvers of
    :mod:`control.screws` give the same angles (``tests/control/test_kinematics.py``).
    """
    p, R = _as_batch(position, rotation)
    n = len(p)
    out = _IKBuffers(
        sliders=np.empty((n, 6)),
        joints=np.empty((n, 6, 6)),
        jacobian=np.empty((n, 6, 6)),
        status=np.empty((n, 6), dtype=np.uint8),
        rod_x=np.empty((n, 6)),
    )
    R9 = R.reshape(n, 9)
    # The kernel is memory-bound: ~150 elementwise passes over (N, 6) arrays. Blocks of
    # _BLOCK poses keep every temporary in L2 cache, which made 10,000 poses about twice
    # as fast as one pass over all of them (see benchmarks/bench_kinematics.py).
    for s in range(0, n, _BLOCK):
        _ik_block(robot, p[s : s + _BLOCK], R9[s : s + _BLOCK], out, slice(s, s + _BLOCK))
    return IKResult(
        sliders=out.sliders,
        _joints=out.joints,
        status=out.status,
        jacobian=out.jacobian,
        scale=robot.characteristic_length,
        max_condition=robot.limits.joints.max_condition,
        position=p,
        rotation=R,
        rod_x=out.rod_x,
        _robot=robot,
    )


_BLOCK = 1024


@dataclass(frozen=True)
class _IKBuffers:
    sliders: Array
    joints: Array
    jacobian: Array
    status: NDArray[np.uint8]
    rod_x: Array


def _ik_block(robot: Robot, p: Array, R9: Array, out: _IKBuffers, rows: slice) -> None:
    """The four steps for one block of poses, written into ``out[rows]``."""
    lim = robot.limits.joints
    c = _constants(robot)
    R9t = R9.T
    ax, ay, az = (c.W[k] @ R9t for k in range(3))
    sliders, nx, dy, dz, disc = _step1(c, p, ax, ay, az, out.jacobian[rows])

    # Step 2, subproblem 2 at the universal joint: R(u1,θ2) R(u2,θ3) d0 = n, in F_i.
    (x1, y1, z1), (x2, y2, z2), (x3, y3, z3) = c.F
    n1 = x1 * nx + y1 * dy + z1 * dz
    n2 = x2 * nx + y2 * dy + z2 * dz
    n3 = x3 * nx + y3 * dy + z3 * dz
    # c = R(u2,θ3) d0 keeps u1·c = n1 and u2·c = 0, so c = (n1, 0, γ), γ on the side of
    # the home rod d0 = (a0, 0, c0) (the joint's assembly branch).
    gamma = np.copysign(np.sqrt(np.maximum(c.l2 - n1 * n1, 0.0)), c.c0)
    c3 = c.a0 * n1 + c.c0 * gamma  # a0, c0 carry 1/l², so (c3, s3) is a unit vector
    s3 = c.c0 * n1 - c.a0 * gamma
    # R(u1,θ2) turns (0, γ) into (n2, n3) in the u2–u3 plane; n2² + n3² = l² − n1² = γ²,
    # so cos θ2 = n3/γ and sin θ2 = −n2/γ. γ = 0 only where the rod lies along u1 (a
    # singular universal joint, then |θ3| = 90° is flagged below); θ2 = 0 keeps it finite.
    g_zero = gamma == 0.0
    inv_g = 1.0 / np.where(g_zero, 1.0, gamma)
    c2 = n3 * inv_g
    s2 = -n2 * inv_g
    c2[g_zero] = 1.0
    th2 = np.arctan2(s2, c2)
    th3 = np.arctan2(s3, c3)

    # Steps 3–4: Rx(θ4) Ry(θ5) Rz(θ6) = Ry(−θ3) Rx(−θ2) M =: S in the joint frame.
    # θ4, θ5 from S's third column (subproblem 2 on q_d = A_i + u3), θ6 from its first
    # row (subproblem 1 on A_i + u1).
    M = [c.W[3 + k] @ R9t for k in range(9)]  # M[3a + b]
    c3s2, c3c2, s3s2, s3c2 = c3 * s2, c3 * c2, s3 * s2, s3 * c2
    s00 = c3 * M[0] + s3s2 * M[3] - s3c2 * M[6]
    s01 = c3 * M[1] + s3s2 * M[4] - s3c2 * M[7]
    s02 = c3 * M[2] + s3s2 * M[5] - s3c2 * M[8]
    s12 = c2 * M[5] + s2 * M[8]
    s22 = s3 * M[2] - c3s2 * M[5] + c3c2 * M[8]
    joints = out.joints[rows]
    joints[..., 0] = (sliders - c.home).T
    joints[..., 1] = th2.T
    joints[..., 2] = th3.T
    joints[..., 3] = np.arctan2(-s12, s22).T
    joints[..., 4] = np.arctan2(s02, np.sqrt(s12 * s12 + s22 * s22)).T
    joints[..., 5] = np.arctan2(-s01, s00).T

    # Spherical cone: the rod against the socket axis, the home rod carried by the
    # platform; in F_i its cosine is n · M d0 / l² (a0, c0 carry the 1/l²).
    cone = n1 * (M[0] * c.a0 + M[2] * c.c0)
    cone += n2 * (M[3] * c.a0 + M[5] * c.c0)
    cone += n3 * (M[6] * c.a0 + M[8] * c.c0)
    status = (disc <= 0) * np.uint8(ChainStatus.ROD_TOO_SHORT)
    status |= ((sliders < c.lo) | (sliders > c.hi)) * np.uint8(ChainStatus.STROKE_EXCEEDED)
    status |= (np.maximum(np.abs(th2), np.abs(th3)) > lim.universal) * np.uint8(
        ChainStatus.UNIVERSAL_LIMIT
    )
    status |= (cone < np.cos(lim.spherical_cone)) * np.uint8(ChainStatus.SPHERICAL_LIMIT)
    status |= (disc < c.short) * np.uint8(ChainStatus.ILL_CONDITIONED)
    out.status[rows] = status.T
    out.sliders[rows] = sliders.T
    out.rod_x[rows] = nx.T


def inverse_kinematics_rpy(robot: Robot, poses: ArrayLike) -> IKResult:
    """:func:`inverse_kinematics` of poses given as ``(N, 6)`` [x, y, z, roll, pitch, yaw]."""
    x = np.atleast_2d(np.asarray(poses, dtype=float))
    if x.shape[-1] != 6 or x.ndim != 2:
        raise InvalidRequestError(f"poses: expected shape (N, 6), got {x.shape}")
    return inverse_kinematics(robot, x[:, :3], matrix_from_rpy(x[:, 3:]))


def _scaled(J: Array, scale: float) -> Array:
    Js = np.array(J, dtype=float)
    Js[..., 3:] /= scale
    return Js


def jacobian_singular_values(J: Array, scale: float) -> Array:
    """Singular values (N, 6), descending, of the scaled Jacobian [J_v, J_ω / L]."""
    return np.asarray(np.linalg.svd(_scaled(J, scale), compute_uv=False), dtype=np.float64)


def jacobian_condition(J: Array, scale: float) -> Array:
    """Condition number (N,) of the scaled Jacobian [J_v, J_ω / L], by singular values."""
    s = jacobian_singular_values(J, scale)
    with np.errstate(divide="ignore"):
        return np.where(s[..., -1] > 0, s[..., 0] / s[..., -1], np.inf)


def well_conditioned(J: Array, scale: float, max_condition: float) -> NDArray[np.bool_]:
    """(N,) whether cond₂([J_v, J_ω / L]) ≤ ``max_condition``, exactly.

    Screens with the Frobenius bound cond₂ ≤ ‖J‖_F ‖J⁻¹‖_F (one batched inverse, cheaper
    than an SVD) and computes singular values only where the bound does not settle it.
    """
    Js = _scaled(J, scale)
    ok = np.zeros(len(Js), dtype=bool)
    try:  # the common case, every matrix invertible: one batched inverse
        inv_all = np.linalg.inv(Js)
    except np.linalg.LinAlgError:
        inv_all = None
    if inv_all is not None:
        bound = np.sqrt(np.sum(Js**2, axis=(1, 2)) * np.sum(inv_all**2, axis=(1, 2)))
        ok = bound <= max_condition
        unsure = np.flatnonzero(~ok)
        if unsure.size:
            s = np.linalg.svd(Js[unsure], compute_uv=False)
            ok[unsure] = s[:, 0] <= max_condition * s[:, -1]
        return ok
    det_ok = np.abs(np.linalg.det(Js)) > 1e-300
    if det_ok.any():
        inv = np.linalg.inv(Js[det_ok])
        bound = np.sqrt(np.sum(Js[det_ok] ** 2, axis=(1, 2)) * np.sum(inv**2, axis=(1, 2)))
        idx = np.flatnonzero(det_ok)
        ok[idx[bound <= max_condition]] = True
        unsure = idx[bound > max_condition]
        if unsure.size:
            s = np.linalg.svd(Js[unsure], compute_uv=False)
            ok[unsure] = s[:, 0] <= max_condition * s[:, -1]
    return ok


def _one_pose(robot: Robot, p: Array, R: Array) -> tuple[Array, Array, Array]:
    """Sliders (6,), Jacobian (6, 6) and disc (6,) of a single pose: the lean path for FK.

    Same equations as :func:`_step1`; a batch of one would spend its time in overhead.
    """
    arm = robot.platform_joints @ R.T
    ax, ay, az = arm[:, 0], arm[:, 1], arm[:, 2]
    dy = ay + (p[1] - robot.rail_y)
    dz = az + (p[2] - robot.rail_z)
    disc = robot.rod_length**2 - dy * dy - dz * dz
    nx = robot.assembly * np.sqrt(np.maximum(disc, (1e-9 * robot.rod_length) ** 2))
    jy, jz = dy / nx, dz / nx
    J = np.empty((6, 6))
    J[:, 0] = 1.0
    J[:, 1] = jy
    J[:, 2] = jz
    J[:, 3] = ay * jz - az * jy
    J[:, 4] = az - ax * jz
    J[:, 5] = ax * jy - ay
    return ax + (p[0] - nx), J, disc


def _exp_so3(w: Array) -> Array:
    """Rodrigues' formula for one rotation vector (Murray eq. 2.14), on Python floats:
    the batch version's overhead would dominate a 3×3 result."""
    x, y, z = float(w[0]), float(w[1]), float(w[2])
    t2 = x * x + y * y + z * z
    if t2 < 1e-16:  # series to second order: exact to double precision for |w| < 1e-8
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    return np.array(
        [
            [1.0 - b * (y * y + z * z), b * x * y - a * z, b * x * z + a * y],
            [b * x * y + a * z, 1.0 - b * (x * x + z * z), b * y * z - a * x],
            [b * x * z - a * y, b * y * z + a * x, 1.0 - b * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True)
class FKResult:
    """Forward kinematics of one slider vector."""

    position: Array  # (3,) [m]
    rotation: Array  # (3, 3)
    iterations: int
    residual: float  # max |q_i(pose) − q_i| [m]

    @property
    def rpy(self) -> Array:
        return rpy_from_matrix(self.rotation)


def forward_kinematics(
    robot: Robot,
    sliders: ArrayLike,
    guess: tuple[ArrayLike, ArrayLike] | None = None,
    *,
    tol: float = 1e-12,
    max_iterations: int = 20,
) -> FKResult:
    """Platform pose from six slider positions by Newton's method on the inverse kinematics.

    Each step solves J δ = q − q(x) for the twist δ = [δv; δω] and updates
    p ← p + δv, R ← exp(δω) R (the Jacobian's convention: ω in the base frame), so the
    iteration converges quadratically near the solution. A step that would leave the rods'
    reach is halved until it does not (backtracking). ``guess`` is (position, rotation),
    default home. Raises :class:`ForwardKinematicsError` after ``max_iterations`` (as
    LinuxCNC's genhexkins reports its iteration limit) or when no step stays in reach.
    """
    q = np.asarray(sliders, dtype=float).reshape(6)
    if not np.isfinite(q).all():
        raise InvalidRequestError(f"sliders: expected 6 finite numbers, got {q.tolist()}")
    if guess is None:
        p, R = np.array(robot.home.position), robot.home.rotation
    else:
        p, R = np.array(guess[0], dtype=float).reshape(3), np.array(guess[1], dtype=float)
    qs, J, disc = _one_pose(robot, p, R)
    if disc.min() <= 0:
        chain = int(np.argmin(disc))
        raise ForwardKinematicsError(
            f"forward kinematics: the guess is outside the workspace (rod {chain} cannot "
            "reach its platform joint)",
            iterations=0,
            chain=chain,
        )
    residual = np.inf
    for it in range(max_iterations + 1):
        err = q - qs
        residual = float(np.abs(err).max())
        if residual <= tol:
            return FKResult(p, R, it, residual)
        if it == max_iterations:
            break
        delta = np.asarray(np.linalg.solve(J, err), dtype=np.float64)
        for _ in range(30):
            p_new, R_new = p + delta[:3], _exp_so3(delta[3:]) @ R
            qs, J, disc = _one_pose(robot, p_new, R_new)
            if disc.min() > 0:
                break
            delta = 0.5 * delta
        else:
            raise ForwardKinematicsError(
                f"forward kinematics left the workspace at iteration {it}",
                iterations=it,
                residual=residual,
            )
        p, R = p_new, R_new
    raise ForwardKinematicsError(
        f"forward kinematics did not converge in {max_iterations} iterations "
        f"(slider residual {residual:.3g} m)",
        iterations=max_iterations,
        residual=residual,
    )


def require_reachable(result: IKResult, what: str = "pose") -> None:
    """Raise :class:`UnreachableError` (or :class:`SingularError` when only the
    conditioning fails) naming the first bad pose (its index when there are several) and
    every failing chain with its reason."""
    bad = np.flatnonzero(~result.reachable)
    if bad.size == 0:
        return
    n = int(bad[0])
    name = what if len(result.sliders) == 1 else f"{what} {n}"
    chains = {str(i): explain(int(s)) for i, s in enumerate(result.status[n]) if s}
    if not chains:
        from control.errors import SingularError

        raise SingularError(
            f"{name}: Jacobian condition number {result.condition[n]:.3g} exceeds "
            f"{result.max_condition:g}",
            index=n,
            condition=float(result.condition[n]),
        )
    raise UnreachableError(
        f"{name} is not reachable: " + "; ".join(result.why(n)), index=n, chains=chains
    )
