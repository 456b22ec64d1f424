"""Inverse dynamics of the 6-PRRS robot: the complete model and the paper's, one interface.

Both map N samples of platform motion (pose, twist [v; ω], acceleration [v̇; ω̇], base
frame, v of the platform origin) to the six slider forces τ (N, 6), τ_i the force drive i
applies to its slider along +X.

**Complete model** (the default). Every body with its own mass, centre of mass and inertia
tensor and its own gravity: the platform (full tensor, gyroscopic term), each rod turning
in its universal joint, each slider; optional slider friction. By the principle of virtual
work (Tsai, ASME J. Mech. Design 122(1):3–9, 2000) the drives balance each body's applied
wrench (gravity minus inertia) mapped through its velocity Jacobian:

    Jᵀ τ + Σ_b J_bᵀ W_b = 0,   W_b = [m_b (g − a_b);  −(I_b α_b + ω_b × I_b ω_b)].

We apply J_bᵀ without forming J_b: a rod's wrench (F at its centre of mass c = B + f n,
moment M) does the same virtual work as the forces G_A = f F + Pᵀ M at its platform end
and G_B = (1 − f) F − Pᵀ M at its slider end, where P maps ṅ to the rod's angular velocity
(see :mod:`control.rates`). G_A acts on the platform; the X part of G_B, with the slider's
own load, acts on the slider directly. Hence

    τ = −J⁻ᵀ (W_platform + Σ_i [G_A,i; r_i × G_A,i]) − (m_s,i (g_x − q̈_i) + G_B,i·x̂) + τ_friction.

In the rod frame e = [u2', d × u2', d] (where the rod's inertia tensor is given, and where
:mod:`control.rates` has ω and α) the rod's moment is M = −(I α + ω × I ω) with the
constant tensor, and with P = (I − d kᵀ/(d·k)) [d]× / l, k = u1 × u2' = c e2 − s e3
(s = |u1 × d|, c = u1 · d): Pᵀ M = ((M2 + M3 c/s) e1 − M1 e2) / l. The platform's moment
is likewise R (I_c ω̇_p + ω_p × I_c ω_p) with ω_p = Rᵀ ω in the platform frame.

**Paper model** (Liu, Zhao, Cai 2008, eq. 17–22) exactly as written: kinetic energy
K = ½ m_c|v|² + ½ J_c|ω|² + ½ Σ (m_a + m_b) q̇_i² (eq. 18; the rod's mass moves with the
slider's speed, the platform inertia is a scalar, here J_c = trace(I_c)/3), potential
energy m_c g Z only; F = M ẍ − ∂Q/∂x + ∂P/∂x (eq. 20–21, with d/dt(∂L/∂ẋ) taken as M ẍ as
in eq. 20, i.e. without Ṁ ẋ), and τ = (Jᵀ)⁻¹ F (eq. 22). It ignores rod rotation, rod and
slider gravity and the gyroscopic term; it is kept to show how far off it is.

Both are evaluated chain-major in blocks of samples (:mod:`control.chain_blocks`), on the
chain motion of :mod:`control.rates`; the one 6 × 6 solve per sample is a Gaussian
elimination vectorised over the block (see :func:`_solve_transpose`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from control.chain_blocks import (
    BLOCK,
    Array,
    Vec3,
    blocks,
    blocks_of,
    chain_tile,
    components,
    cross,
    dot,
    jacobian_rows,
    rod_x_rows,
    rotation_rows,
    sum_of_products,
)
from control.errors import InvalidRequestError
from control.kinematics import IKResult, inverse_kinematics, sliders_and_jacobian
from control.rates import (
    ChainMotion,
    ChainRates,
    chain_motion,
    checked_motion,
    joint_centre_map,
    motion_maps,
)
from control.robot import Robot


@dataclass(frozen=True)
class SliderFriction:
    """Friction on each slider: viscous plus Coulomb, smoothed near zero speed."""

    viscous: float = 0.0  # [N s/m]
    coulomb: float = 0.0  # [N]
    smoothing: float = 1e-3  # [m/s], Coulomb term is coulomb · tanh(q̇ / smoothing)

    def force(self, qd: Array) -> Array:
        """Force the drive must add to overcome friction at slider speeds ``qd`` [N]."""
        return self.viscous * qd + self.coulomb * np.tanh(qd / self.smoothing)


NO_FRICTION = SliderFriction()

# A 3 × 3 matrix as its rows of (column, coefficient) pairs, all-zero entries left out
# (the coefficients are per-chain (6, b) tiles or floats): inertia tensors are often
# diagonal or nearly, and a product with a zero costs as much as any other.
_Sparse = tuple[tuple[tuple[int, "Array | float"], ...], ...]


def _sparse(M: Array, b: int = 0) -> _Sparse:
    """``M`` (3, 3), or per chain (6, 3, 3) with coefficients tiled to (6, b)."""
    if M.ndim == 2:
        return tuple(
            tuple((j, float(M[i, j])) for j in range(3) if M[i, j] != 0.0) for i in range(3)
        )
    return tuple(
        tuple((j, chain_tile(M[:, i, j], b)) for j in range(3) if np.any(M[:, i, j]))
        for i in range(3)
    )


def _matvec(M: _Sparse, x: Vec3) -> Vec3:
    """M x for a :data:`_Sparse` M."""
    out = []
    for row in M:
        terms = [m * x[j] for j, m in row]
        out.append(sum(terms[1:], terms[0]) if terms else np.zeros_like(x[0]))
    return (out[0], out[1], out[2])


@dataclass(frozen=True, eq=False)
class _Constants:
    """Per-robot constants of the dynamics kernels; per-chain ones tiled to (6, b).

    With m = m_r, f the rod's centre-of-mass fraction and m_s the slider's mass, the
    rod's platform-end force and the slider load of the module docstring expand to
    G_A = m f g − m f (1 − f) q̈ x̂ − m f² a_A + Pᵀ M and
    L = (m_s + m (1 − f)) g_x − (m_s + m (1 − f)²) q̈ − m f (1 − f) a_A,x − (Pᵀ M)_x.
    """

    m_f: Array  # m f
    m_ff: Array  # m f²
    m_f1f: Array  # m f (1 − f)
    load_g: Array  # m_s + m (1 − f)
    load_q: Array  # m_s + m (1 − f)²
    inv_l: Array
    # Rod inertia about its centre of mass, rod frame: the diagonal (I1, I2, I3) and
    # (I3 − I2, I1 − I3, I2 − I1) for Euler's equations when it is diagonal for every
    # chain, else the tensor.
    I_rod_diag: tuple[Vec3, Vec3] | None
    I_rod: _Sparse
    m_ab: Array  # slider plus rod mass (the paper's m_a + m_b)
    m_p: float  # platform mass
    com: tuple[float, float, float]  # platform centre of mass, platform frame
    I_p: _Sparse  # platform inertia about its centre of mass, platform frame
    J_c: float  # the paper's scalar platform inertia trace(I_c)/3
    order: tuple[int, ...]  # equation order of Jᵀ τ = W for the elimination


@lru_cache(maxsize=16)
def _constants(robot: Robot, b: int) -> _Constants:
    f, m, m_s = robot.rod_com_fraction, robot.rod_mass, robot.slider_mass
    I = robot.rod_inertia
    diag = None
    if not np.any(I - I * np.eye(3)):
        I1, I2, I3 = (chain_tile(I[:, k, k], b) for k in range(3))
        diag = ((I1, I2, I3), (I3 - I2, I1 - I3, I2 - I1))
    com = robot.platform_com
    return _Constants(
        m_f=chain_tile(m * f, b),
        m_ff=chain_tile(m * f * f, b),
        m_f1f=chain_tile(m * f * (1.0 - f), b),
        load_g=chain_tile(m_s + m * (1.0 - f), b),
        load_q=chain_tile(m_s + m * (1.0 - f) ** 2, b),
        inv_l=chain_tile(1.0 / robot.rod_length, b),
        I_rod_diag=diag,
        I_rod=_sparse(I, b),
        m_ab=chain_tile(m_s + m, b),
        m_p=float(robot.platform_mass),
        com=(float(com[0]), float(com[1]), float(com[2])),
        I_p=_sparse(robot.platform_inertia),
        J_c=float(np.trace(robot.platform_inertia)) / 3.0,
        order=_pivot_order(robot),
    )


@lru_cache(maxsize=16)
def _pivot_order(robot: Robot) -> tuple[int, ...]:
    """Row order in which partial pivoting takes the equations Jᵀ τ = W at home.

    Fed in this order, the elimination of poses near home rarely needs a row swap (see
    :func:`_solve_transpose`).
    """
    home = robot.home
    _, J, _ = sliders_and_jacobian(robot, home.position, home.rotation)
    A = J[0].T.copy()
    order = list(range(6))
    for k in range(6):
        p = k + int(np.argmax(np.abs(A[k:, k])))
        A[[k, p]] = A[[p, k]]
        order[k], order[p] = order[p], order[k]
        A[k + 1 :, k:] -= np.outer(A[k + 1 :, k] / A[k, k], A[k, k:])
    return tuple(order)


def _solve_transpose(c: _Constants, JT: Array, W: list[Array]) -> Array:
    """τ (6, B) with Jᵀ τ = W for a block: JT (6, 6, B) the rows of Jᵀ, W six (B,) rows.

    Gaussian elimination vectorised over the samples: a batched ``np.linalg.solve`` makes
    one LAPACK call per 6 × 6 system, slower than these ~40 passes over (≤ 6, 7, B)
    arrays. It runs without row swaps and checks the multipliers instead: where none
    exceeds 1 in magnitude, partial pivoting (LAPACK's getrf) would have swapped nothing
    and the result is the same; the few samples where one does (with the equations in
    the home pose's pivot order) are solved again by ``np.linalg.solve``.
    """
    B = JT.shape[-1]
    A = np.empty((6, 7, B))
    for row, eq in enumerate(c.order):
        A[row, :6] = JT[eq]
        A[row, 6] = W[eq]
    big = []
    with np.errstate(divide="ignore", invalid="ignore"):  # singular samples go to LAPACK
        k0 = 0
        if c.order[0] == 0 and bool((JT[0] == 1.0).all()):
            # The first pivot row is Jᵀ's first row, all ones (n'_x = 1): its multipliers
            # are the first column itself and the update of the matrix part a subtraction.
            l0 = A[1:, 0]
            big.append(np.abs(l0).max(axis=0))
            A[1:, 6] -= l0 * A[0, 6]
            A[1:, 1:6] -= l0[:, None]
            k0 = 1
        for k in range(k0, 5):
            lk = A[k + 1 :, k] / A[k, k]
            big.append(np.abs(lk).max(axis=0))
            A[k + 1 :, k + 1 :] -= lk[:, None] * A[k, None, k + 1 :]
        x = A[:, 6]
        for k in range(5, -1, -1):
            if k or k0 == 0:  # the ones row has a unit pivot
                x[k] /= A[k, k]
            if k:
                x[:k] -= A[:k, k] * x[k]
        redo = np.flatnonzero(~(np.maximum.reduce(big) <= 1.0) | ~np.isfinite(x[0]))
    if redo.size:
        rhs = np.stack([W[k][redo] for k in range(6)], axis=-1)[..., None]
        x[:, redo] = np.linalg.solve(JT[:, :, redo].transpose(2, 0, 1), rhs)[..., 0].T
    return x


_Gravity = tuple["Array | float", "Array | float", "Array | float"]


def _platform_wrench(
    c: _Constants, R9: Array, tw: Array, ac: Array, Xa: Array, g: _Gravity
) -> list[Array]:
    """The platform's own wrench about its origin, six (n,) rows, for n samples
    (R9 (9, n) rows of vec(R), tw and ac (6, n) rows, Xa the acceleration map of
    :func:`~control.rates.motion_maps`): F_p = m (g − a_c) at the centre of mass rc = R c
    (a_c = v̇ + ([ω̇]× + [ω]×[ω]×) R c), and M_p + rc × F_p with
    M_p = −R (I ω̇_p + ω_p × I ω_p), ω_p = Rᵀ ω.
    """
    n = R9.shape[1]
    R, SR = R9.reshape(3, 3, n), Xa[:9].reshape(3, 3, n)
    w, wd = components(tw[3:]), components(ac[3:])

    def times_com(M: Array) -> Vec3:  # M c for per-sample 3 × 3 rows M (3, 3, n)
        out = []
        for k in range(3):
            terms = [c.com[j] * M[k, j] for j in range(3) if c.com[j] != 0.0]
            out.append(sum(terms[1:], terms[0]) if terms else np.zeros(n))
        return (out[0], out[1], out[2])

    def rotate_back(x: Vec3) -> Vec3:  # Rᵀ x
        return (
            dot(components(R[:, 0]), x),
            dot(components(R[:, 1]), x),
            dot(components(R[:, 2]), x),
        )

    rc, src = times_com(R), times_com(SR)
    F = (
        c.m_p * (g[0] - (ac[0] + src[0])),
        c.m_p * (g[1] - (ac[1] + src[1])),
        c.m_p * (g[2] - (ac[2] + src[2])),
    )
    wb, wdb = rotate_back(w), rotate_back(wd)
    Iw, Iwd = _matvec(c.I_p, wb), _matvec(c.I_p, wdb)
    gyro = cross(wb, Iw)
    T = (Iwd[0] + gyro[0], Iwd[1] + gyro[1], Iwd[2] + gyro[2])
    rcxF = cross(rc, F)
    return [*F, *(rcxF[k] - dot(components(R[k]), T) for k in range(3))]


def _rod_moment(c: _Constants, om: Vec3, al: Vec3) -> Vec3:
    """N = I α + ω × I ω = −M (rod frame): Euler's equations when I is diagonal."""
    if c.I_rod_diag is not None:
        (I1, I2, I3), (d1, d2, d3) = c.I_rod_diag
        return (
            sum_of_products((I1, al[0]), (d1, om[1] * om[2])),
            sum_of_products((I2, al[1]), (d2, om[2] * om[0])),
            sum_of_products((I3, al[2]), (d3, om[0] * om[1])),
        )
    Iom, Ial = _matvec(c.I_rod, om), _matvec(c.I_rod, al)
    gr = cross(om, Iom)
    return (Ial[0] + gr[0], Ial[1] + gr[1], Ial[2] + gr[2])


def _rod_wrench(c: _Constants, mo: ChainMotion, g: _Gravity) -> tuple[list[Array], Array]:
    """The rods' wrench on the platform, Σ_i [G_A,i; r_i × G_A,i] (six (B,) rows), and the
    slider-side loads L (6, B) of one block (see :class:`_Constants` and the module
    docstring). Pᵀ M = n1 e2 − n2 e1 with n1 = N1 / l, n2 = (N2 + N3 c/s) / l."""
    N1, N2, N3 = _rod_moment(c, mo.omega, mo.alpha)
    n1 = N1 * c.inv_l
    n2 = sum_of_products((N3, mo.cot), plus=N2)
    n2 *= -c.inv_l
    e1, e2 = mo.e1, mo.e2
    PtM = tuple(sum_of_products((n1, e2[k]), (n2, e1[k])) for k in range(3))
    aA, qdd = mo.point_accel, mo.qdd
    # G_A = m f g − m f (1 − f) q̈ x̂ − m f² a_A + Pᵀ M (see _Constants).
    G = [PtM[0] - c.m_ff * aA[0], PtM[1] - c.m_ff * aA[1], PtM[2] - c.m_ff * aA[2]]
    G[0] -= c.m_f1f * qdd
    for k in range(3):
        G[k] += c.m_f * g[k]
    rxG = cross(mo.arm, (G[0], G[1], G[2]))
    W = [G[0].sum(axis=0), G[1].sum(axis=0), G[2].sum(axis=0)]
    W += [rxG[0].sum(axis=0), rxG[1].sum(axis=0), rxG[2].sum(axis=0)]
    # L = (m_s + m (1 − f)) g_x − [(m_s + m (1 − f)²) q̈ + m f (1 − f) a_A,x + (Pᵀ M)_x].
    load = sum_of_products((c.load_q, qdd), (c.m_f1f, aA[0]), plus=PtM[0])
    np.subtract(c.load_g * g[0], load, out=load)
    return W, load


def _gravity(robot: Robot, gravity: bool) -> tuple[float, float, float]:
    gx, gy, gz = (float(x) for x in robot.gravity) if gravity else (0.0, 0.0, 0.0)
    return gx, gy, gz


def _rows_of(x: Array) -> Array:
    """(n, k) samples as contiguous (k, n) rows."""
    return np.ascontiguousarray(x.T)


def complete_inverse_dynamics(
    robot: Robot,
    ik: IKResult,
    twist: ArrayLike,
    accel: ArrayLike,
    *,
    friction: SliderFriction = NO_FRICTION,
    gravity: bool = True,
    rates: ChainRates | None = None,
) -> Array:
    """Slider forces (N, 6) [N] of the complete model (see the module docstring)."""
    if rates is None:
        tw, ac = checked_motion(ik, twist, accel)
    else:
        tw = np.asarray(twist, dtype=float).reshape(-1, 6)
        ac = np.asarray(accel, dtype=float).reshape(-1, 6)
    n = len(tw)
    g = _gravity(robot, gravity)
    out = np.empty((n, 6))
    # Everything per block, the platform's per-sample rows too: all-sample temporaries
    # of several MB would come back from the allocator as fresh pages on every call,
    # and their page faults cost more than the per-call overhead blocks add.
    for s in blocks(n):
        R9, twT, acT = rotation_rows(ik, s), _rows_of(tw[s]), _rows_of(ac[s])
        JT, nx = jacobian_rows(ik, s), rod_x_rows(ik, s)
        b = nx.shape[1]
        c = _constants(robot, b)
        Xv, Xa = motion_maps(R9, twT, acT)
        if rates is None:
            mo = chain_motion(robot, R9, Xv, Xa, JT[1], JT[2], nx)
        else:
            mo = rates.chains.take(s)
        W_p = _platform_wrench(c, R9, twT, acT, Xa, g)
        W_r, load = _rod_wrench(c, mo, g)
        tau = _solve_transpose(c, JT, [-(W_p[k] + W_r[k]) for k in range(6)]) - load
        if friction != NO_FRICTION:
            tau += friction.force(mo.qd)
        out[s] = tau.T
    return out


def _paper_terms(
    robot: Robot, c: _Constants, R9: Array, Xv: Array, JT: Array, nx: Array, tw: Array
) -> tuple[list[Array], Array]:
    """Velocity terms of the paper's model for one block (tw: (6, B) twist rows).

    −∂Q/∂x with Q = ½ Σ m_i q̇_i² (m_i = m_a + m_b) is −Σ_i m_i q̇_i ∂q̇_i/∂x, where (see
    :func:`_slider_speed_gradient`) n_x ∂q̇_i/∂x = [ṅ; r × ṅ] − J_i ṅ_x + n_x [0; n'(ω·r)
    − (n'·r) ω], n' = n / n_x. With μ = m q̇ and β = μ / n_x this is Jᵀ(β ṅ_x) − F_v,

        F_v = Σ_i [β ṅ;  β (r × ṅ) + μ (n' (ω·r) − (n'·r) ω)].

    Returns (F_v as six (B,) rows, β ṅ_x (6, B)).
    """
    b = nx.shape[1]
    arm_map = joint_centre_map(robot)
    r = components((arm_map[:, :9] @ R9).reshape(3, 6, b))
    vA = components((arm_map @ Xv).reshape(3, 6, b))
    jy, jz = JT[1], JT[2]
    w = components(tw[3:])
    qd = vA[0] + jy * vA[1] + jz * vA[2]
    ndot = (vA[0] - qd, vA[1], vA[2])
    mu = c.m_ab * qd
    beta = mu / nx
    rxn = cross(r, ndot)
    mu_wr = mu * (w[0] * r[0] + w[1] * r[1] + w[2] * r[2])
    mu_nr = mu * (r[0] + jy * r[1] + jz * r[2])
    spin = (mu_wr - mu_nr * w[0], jy * mu_wr - mu_nr * w[1], jz * mu_wr - mu_nr * w[2])
    F = [(beta * ndot[k]).sum(axis=0) for k in range(3)]
    F += [(beta * rxn[k] + spin[k]).sum(axis=0) for k in range(3)]
    return F, beta * ndot[0]


def paper_inverse_dynamics(
    robot: Robot,
    ik: IKResult,
    twist: ArrayLike,
    accel: ArrayLike,
    *,
    friction: SliderFriction = NO_FRICTION,
    gravity: bool = True,
    rates: ChainRates | None = None,
) -> Array:
    """Slider forces (N, 6) [N] of the paper's model (eq. 17–22, see the module docstring).

    ``friction`` and ``rates`` are accepted for a common signature; the paper has no
    friction, and its model needs only the Jacobian.

    With M = Jᵀ diag(m) J + D, D = diag(m_c, m_c, m_c, J_c, J_c, J_c) (eq. 19) and
    −∂Q/∂x = Jᵀ(β ṅ_x) − F_v (:func:`_paper_terms`), τ = J⁻ᵀ F splits into
    m ⊙ (J ẍ) + β ṅ_x + J⁻ᵀ (D ẍ − F_v + ∂P/∂x): the Jᵀ parts need no solve, and M is
    never formed.
    """
    tw = np.asarray(twist, dtype=float).reshape(-1, 6)
    ac = np.asarray(accel, dtype=float).reshape(-1, 6)
    n = len(tw)
    grav = -float(robot.platform_mass * robot.gravity[2]) if gravity else 0.0  # ∂(m_c g Z)/∂Z
    out = np.empty((n, 6))
    for s in blocks(n):
        R9, twT, acT = rotation_rows(ik, s), _rows_of(tw[s]), _rows_of(ac[s])
        JT, nx = jacobian_rows(ik, s), rod_x_rows(ik, s)
        c = _constants(robot, nx.shape[1])
        Xv, _ = motion_maps(R9, twT, acT)
        F_v, bnx = _paper_terms(robot, c, R9, Xv, JT, nx, twT)
        rhs = [c.m_p * acT[k] - F_v[k] for k in range(3)]
        rhs += [c.J_c * acT[k] - F_v[k] for k in range(3, 6)]
        rhs[2] = rhs[2] + grav
        Jx = JT[0] * acT[0] + JT[1] * acT[1] + JT[2] * acT[2]
        Jx += JT[3] * acT[3] + JT[4] * acT[4] + JT[5] * acT[5]
        out[s] = (_solve_transpose(c, JT, rhs) + (c.m_ab * Jx + bnx)).T
    return out


def _slider_speed_gradient(ik: IKResult, twist: Array) -> Array:
    """∂q̇_i/∂x_k (N, 6, 6) at fixed twist: how slider speeds change as the pose moves by a
    unit step along base-frame twist direction k (rotations as exp(δφ)·R).

    From n_x q̇ = n · v_A: δq̇ = (δn · v_A + n · δv_A − q̇ δn_x) / n_x, with
    δA = δp + δφ × r, δn = δA − (J δ) x̂ and δv_A = ω × (δφ × r). With ṅ = v_A − q̇ x̂ and
    n' = n / n_x this is (δA · ṅ − (J δ) ṅ_x) / n_x + n' · (ω × (δφ × r)), i.e.

        ∂q̇/∂p = (ṅ − J_v ṅ_x) / n_x,
        ∂q̇/∂φ = (r × ṅ − J_ω ṅ_x) / n_x + n' (ω · r) − (n' · r) ω.
    """
    tw = np.asarray(twist, dtype=float).reshape(-1, 6)
    J = ik.jacobian
    nx = ik.rod_x  # = ik.rods[..., 0], without building the (N, 6, 3) array
    jy, jz = J[..., 1], J[..., 2]
    ra = ik.arms
    r = (ra[..., 0], ra[..., 1], ra[..., 2])
    v = (tw[:, None, 0], tw[:, None, 1], tw[:, None, 2])
    w = (tw[:, None, 3], tw[:, None, 4], tw[:, None, 5])
    wxr = cross(w, r)
    vA = (v[0] + wxr[0], v[1] + wxr[1], v[2] + wxr[2])
    qd = vA[0] + jy * vA[1] + jz * vA[2]
    ndot = (vA[0] - qd, vA[1], vA[2])
    rxn = cross(r, ndot)
    wr = w[0] * r[0] + w[1] * r[1] + w[2] * r[2]
    nr = r[0] + jy * r[1] + jz * r[2]
    n_prime = (1.0, jy, jz)
    out = np.empty(J.shape)
    for k in range(3):
        out[..., k] = (ndot[k] - J[..., k] * ndot[0]) / nx
        out[..., 3 + k] = (rxn[k] - J[..., 3 + k] * ndot[0]) / nx + (n_prime[k] * wr - nr * w[k])
    return out


_Model = Callable[..., Array]
MODELS: dict[str, _Model] = {
    "complete": complete_inverse_dynamics,
    "paper": paper_inverse_dynamics,
}


def model_named(name: str) -> _Model:
    """The dynamics model called ``name``, or :class:`InvalidRequestError` listing them."""
    try:
        return MODELS[name]
    except KeyError:
        raise InvalidRequestError(
            f"dynamics model: got {name!r}; expected one of {sorted(MODELS)}"
        ) from None


def inverse_dynamics(
    robot: Robot,
    position: ArrayLike,
    rotation: ArrayLike,
    twist: ArrayLike,
    accel: ArrayLike,
    *,
    model: str = "complete",
    friction: SliderFriction = NO_FRICTION,
    ik: IKResult | None = None,
) -> Array:
    """Slider forces (N, 6) [N] for N samples of platform motion, by the named model.

    Parameters
    ----------
    position : (N, 3) [m];  rotation : (N, 3, 3);  twist : (N, 6) [v; ω];
    accel : (N, 6) [v̇; ω̇]; all in the base frame.
    model : "complete" (default) or "paper".
    ik : the poses' inverse kinematics, when the caller has it already.
    """
    fn = model_named(model)
    res = inverse_kinematics(robot, position, rotation) if ik is None else ik
    return fn(robot, res, twist, accel, friction=friction)


@dataclass(frozen=True, eq=False)
class PlatformDynamics:
    """Platform-space dynamics Jᵀτ = M(x) ẍ + h(x, ẋ) of N samples, for control laws.

    mass:    (N, 6, 6) M, symmetric positive definite
    bias:    (N, 6)    h: velocity-product terms plus gravity (and friction if given)
    gravity: (N, 6)    the gravity part of h alone
    """

    mass: Array
    bias: Array
    gravity: Array


def platform_dynamics(
    robot: Robot,
    ik: IKResult,
    twist: ArrayLike,
    *,
    model: str = "complete",
    friction: SliderFriction = NO_FRICTION,
) -> PlatformDynamics:
    """M, h and gravity terms of the chosen model, from its inverse dynamics.

    The inverse dynamics is affine in ẍ, so M's columns are Jᵀ(τ(ẍ = e_k) − τ(ẍ = 0))
    at zero twist and gravity, h = Jᵀ τ(ẋ, ẍ = 0), and the gravity term is Jᵀ τ(0, 0).
    Both built-in models give Jᵀ τ without solving for τ: Jᵀ τ = −W − Jᵀ(L − τ_friction)
    for the complete model (:func:`_complete_platform`), Jᵀ τ = F for the paper's.
    """
    fn = MODELS[model]
    tw = np.asarray(twist, dtype=float).reshape(-1, 6)
    if fn is complete_inverse_dynamics:
        return _complete_platform(robot, ik, tw, friction)
    if fn is paper_inverse_dynamics:
        return _paper_platform(robot, ik, tw)
    n = len(tw)
    Jt = np.swapaxes(ik.jacobian, -1, -2)
    zero = np.zeros((n, 6))
    cols = []
    for k in range(6):  # six unit accelerations
        e = np.zeros((n, 6))
        e[:, k] = 1.0
        cols.append(np.einsum("nij,nj->ni", Jt, fn(robot, ik, zero, e, gravity=False)))
    mass = np.stack(cols, axis=-1)
    bias = np.einsum("nij,nj->ni", Jt, fn(robot, ik, tw, zero, friction=friction))
    grav = np.einsum("nij,nj->ni", Jt, fn(robot, ik, zero, zero))
    return PlatformDynamics(mass=mass, bias=bias, gravity=grav)


def _complete_platform(
    robot: Robot, ik: IKResult, tw: Array, friction: SliderFriction
) -> PlatformDynamics:
    """:func:`platform_dynamics` of the complete model: its eight motions per pose (six
    unit accelerations without gravity, the twist, rest) side by side in one block."""
    n = len(tw)
    mass, bias, grav = np.empty((n, 6, 6)), np.empty((n, 6)), np.empty((n, 6))
    m = 8  # motions per pose: 0–5 unit accelerations, 6 the twist, 7 rest
    for s in blocks_of(n, max(1, BLOCK // m)):
        JT, nx = jacobian_rows(ik, s), rod_x_rows(ik, s)
        b = nx.shape[1]
        R9, JT, nx = (np.tile(x, m) for x in (rotation_rows(ik, s), JT, nx))
        twT, acT = np.zeros((6, m * b)), np.zeros((6, m * b))
        twT[:, 6 * b : 7 * b] = tw[s].T
        for k in range(6):
            acT[k, k * b : (k + 1) * b] = 1.0
        g = tuple(np.zeros(m * b) for _ in range(3))
        for gk, gv in zip(g, _gravity(robot, True), strict=True):
            gk[6 * b :] = gv
        c = _constants(robot, m * b)
        Xv, Xa = motion_maps(R9, twT, acT)
        mo = chain_motion(robot, R9, Xv, Xa, JT[1], JT[2], nx)
        W_p = _platform_wrench(c, R9, twT, acT, Xa, g)  # type: ignore[arg-type]
        W_r, load = _rod_wrench(c, mo, g)  # type: ignore[arg-type]
        if friction != NO_FRICTION:
            h = slice(6 * b, 7 * b)
            load[:, h] -= friction.force(mo.qd[:, h])
        # Jᵀ τ = −W − Jᵀ (L − τ_friction), no solve.
        JTtau = np.stack([-(W_p[j] + W_r[j]) - (JT[j] * load).sum(axis=0) for j in range(6)])
        JTtau = JTtau.reshape(6, m, b)
        mass[s] = JTtau[:, :6].transpose(2, 0, 1)
        bias[s] = JTtau[:, 6].T
        grav[s] = JTtau[:, 7].T
    return PlatformDynamics(mass=mass, bias=bias, gravity=grav)


def _paper_platform(robot: Robot, ik: IKResult, tw: Array) -> PlatformDynamics:
    """:func:`platform_dynamics` of the paper's model: M of eq. 19, h = −∂Q/∂x + ∂P/∂x."""
    n = len(tw)
    J = ik.jacobian
    m_ab = robot.slider_mass + robot.rod_mass
    mass = np.einsum("nik,i,nil->nkl", J, m_ab, J)
    mass[:, [0, 1, 2], [0, 1, 2]] += robot.platform_mass
    mass[:, [3, 4, 5], [3, 4, 5]] += float(np.trace(robot.platform_inertia)) / 3.0
    grav = np.zeros((n, 6))
    grav[:, 2] = -float(robot.platform_mass * robot.gravity[2])
    bias = np.empty((n, 6))
    for s in blocks(n):
        R9, twT = rotation_rows(ik, s), _rows_of(tw[s])
        JT, nx = jacobian_rows(ik, s), rod_x_rows(ik, s)
        c = _constants(robot, nx.shape[1])
        Xv, _ = motion_maps(R9, twT, np.zeros_like(twT))
        F_v, bnx = _paper_terms(robot, c, R9, Xv, JT, nx, twT)
        bias[s] = np.stack([(JT[j] * bnx).sum(axis=0) - F_v[j] for j in range(6)]).T
    bias += grav
    return PlatformDynamics(mass=mass, bias=bias, gravity=grav)
