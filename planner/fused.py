"""One compiled pass from platform samples to slider commands: the fast path of
:func:`planner.trajectory.build_trajectory`.

Every planned sample (1 ms) goes through the complete inverse kinematics, the Jacobian,
the chain rates, the slider jerk and the complete inverse dynamics. The numpy kernels of
:mod:`control` do this in a few hundred elementwise passes over (6, B) arrays, which is
memory-bound; here one numba-compiled loop over the samples does all of it per sample,
in registers, with the same equations:

- inverse kinematics: paper eq. 4–8 as in :func:`control.kinematics.inverse_kinematics`
  (rod quadratic q_i = A_ix − σ_i √(l² − Δy² − Δz²), then the universal joint by
  subproblem 2 as far as its limit needs: the status flags of every chain; the joint
  angles themselves are left to :attr:`~control.kinematics.IKResult.joints`, which solves
  them on first use); Jacobian rows [n', r × n'] (eq. 14, 16);
- conditioning: the Frobenius screen cond₂ ≤ ‖J_s‖_F ‖J_s⁻¹‖_F of
  :func:`control.kinematics.well_conditioned`; samples it does not settle go to numpy's
  SVD afterwards, so the flag is exact;
- rates: q̇ = n · v_A / n_x, q̈ = (n · a_A + |ṅ|²) / n_x and the rod's ω, α in its frame
  (:mod:`control.rates`);
- jerk: q⃛ = (ṅ · a_A + n · j_A + 2 ṅ · n̈ − ṅ_x q̈) / n_x
  (:func:`planner.limits.slider_jerk`);
- forces: the complete model's virtual work (:mod:`control.dynamics`),
  τ = J⁻ᵀ(−W_platform − Σ_i [G_A,i; r_i × G_A,i]) − L, the 6 × 6 system solved by
  Gaussian elimination with partial pivoting.

Smaller loops below serve the planner around it: the angular path derivatives ω', ω'',
ω''' (:func:`omega_terms`), the term table's interpolation (:func:`table_at`), the knot
crossings of a speed profile (:func:`crossings`), ruckig's piecewise cubics
(:func:`piecewise_cubics`), exp(φ) R0 (:func:`rotations`) and the maxima of the limited
series (:func:`limit_maxima`).

The numpy code stays the reference and the fallback: ``tests/planner/test_fused.py``
compares every loop with it (to 1e-9 relative or better). Which of the two a process runs
is its choice (:func:`use_compiled`, before it plans; the service chooses by its clock):
by default the compiled loops where numba is installed, unless ``PRRS_NUMBA=0`` is in the
environment. numba is imported only once the compiled loops are first used: importing it
and loading its compiled code costs a process about 1 s (0.2 s for the import, the rest on
the first call, even from the cache), which a plan of a few milliseconds never earns back
in a short-lived process. The compiled code is cached next to this file (``cache=True``):
the first run on a machine compiles for about 12 s (once).
"""

from __future__ import annotations

import importlib.util
import math
import os
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from control.kinematics import IKResult, inverse_kinematics
from control.robot import Robot
from control.screws import exp_so3

Array = NDArray[np.float64]


class NumbaMissingError(ImportError):
    """The compiled loops were chosen where numba is not installed."""


_choice: list[bool] = []  # this process's choice (use_compiled), empty until made


def numba_installed() -> bool:
    """Whether numba can be imported here (without importing it)."""
    return importlib.util.find_spec("numba") is not None


def use_compiled(compiled: bool) -> None:
    """Choose the compiled loops (``True``) or the numpy code for every later plan of this
    process. Either gives the same results to 1e-9 relative (not to the bit: a process
    that must repeat itself exactly keeps one choice). Raises :class:`NumbaMissingError`
    for the compiled loops without numba."""
    if compiled and not numba_installed():
        raise NumbaMissingError("the compiled planner kernels need numba, which is missing")
    _choice[:] = [compiled]


def available() -> bool:
    """Whether the compiled loops are in use: as chosen (:func:`use_compiled`), else
    wherever numba is installed and ``PRRS_NUMBA=0`` is not in the environment."""
    if not _choice:
        _choice.append(os.environ.get("PRRS_NUMBA", "1") != "0" and numba_installed())
    return _choice[0]


@dataclass(frozen=True)
class _Compiled:
    """The numba dispatchers of the loops below (see :func:`_compiled`)."""

    samples: Any
    omega: Any
    maxima: Any
    cubic: Any
    rotations: Any
    table: Any
    crossings: Any
    projected: Any


@lru_cache(maxsize=1)
def _compiled() -> _Compiled:
    """numba, imported and applied on first use (module docstring)."""
    global _left_coefficients, _omega_rate
    import numba

    njit = numba.njit(cache=True, nogil=True, error_model="numpy")
    # The omega loop calls these two: as module globals, compiled, when it compiles.
    _left_coefficients = njit(_left_coefficients)
    _omega_rate = njit(_omega_rate)
    return _Compiled(
        samples=njit(_kernel),
        omega=njit(_omega_kernel),
        maxima=njit(_maxima_kernel),
        cubic=njit(_cubic_kernel),
        rotations=njit(_rotations_kernel),
        table=njit(_table_kernel),
        crossings=njit(_crossings_kernel),
        projected=njit(_projected_kernel),
    )


@dataclass(frozen=True, eq=False)
class _Constants:
    """Per-robot constants of the kernel, per chain i (see :mod:`control.kinematics`,
    :mod:`control.rates` and :mod:`control.dynamics` for their meaning)."""

    chain: Array  # (6, 17) scalars per chain, columns as in _C_* below
    arm: Array  # (6, 3) platform joints a_i, platform frame
    axes: Array  # (6, 3, 3) joint frame F_i = [u1, u2, u3] (spherical axes at home)
    socket: Array  # (6, 3) R_homeᵀ d0 / l², d0 the home rod
    u1: Array  # (6, 3) first universal-joint axis (slider-fixed)
    rod_inertia: Array  # (6, 3, 3) rod frame
    platform: Array  # (17,) mass, com (3), inertia (9), max_condition, scale, cos of the
    # universal-joint limit, cos of the cone limit


# Columns of _Constants.chain.
_C_RAIL_Y, _C_RAIL_Z, _C_L2, _C_FLOOR, _C_SIGN, _C_HOME, _C_LO, _C_HI = range(8)
_C_SHORT, _C_A0, _C_C0, _C_INV_L, _C_MF, _C_MFF, _C_MF1F, _C_LOADG = range(8, 16)
_C_LOADQ = 16


@lru_cache(maxsize=16)
def _constants(robot: Robot) -> tuple[Array, ...]:
    F = robot.spherical_axes
    rod = robot.joint_centres_home[:, 1] - robot.joint_centres_home[:, 0]
    l = robot.rod_length
    l2 = l**2
    f, m, m_s = robot.rod_com_fraction, robot.rod_mass, robot.slider_mass
    chain = np.column_stack([
        robot.rail_y, robot.rail_z, l2, (1e-9 * l) ** 2, robot.assembly, robot.home_sliders,
        robot.stroke[:, 0], robot.stroke[:, 1],
        (robot.limits.joints.min_rod_rail_cosine * l) ** 2,
        np.sum(rod * F[:, 0], axis=1) / l2, np.sum(rod * F[:, 2], axis=1) / l2, 1.0 / l,
        m * f, m * f * f, m * f * (1.0 - f), m_s + m * (1.0 - f), m_s + m * (1.0 - f) ** 2,
    ]).astype(float)  # fmt: skip
    socket = (rod / l2[:, None]) @ robot.g_st0[:3, :3]  # rows R_homeᵀ d0 / l²
    lim = robot.limits.joints
    platform = np.concatenate([
        [robot.platform_mass], robot.platform_com, robot.platform_inertia.ravel(),
        [lim.max_condition, robot.characteristic_length, np.cos(lim.universal),
         np.cos(lim.spherical_cone)],
    ]).astype(float)  # fmt: skip
    return (
        np.ascontiguousarray(chain),
        np.ascontiguousarray(robot.platform_joints, dtype=float),
        np.ascontiguousarray(F, dtype=float),
        np.ascontiguousarray(socket, dtype=float),
        np.ascontiguousarray(robot.universal_axes[:, 0], dtype=float),
        np.ascontiguousarray(robot.rod_inertia, dtype=float),
        platform,
    )


def _kernel(
    chain: Array, arm: Array, axes: Array, socket: Array, u1: Array, rod_inertia: Array,
    platform: Array, gravity: Array, P: Array, R: Array, tw: Array, ac: Array, jk: Array,
    sliders: Array, jac: Array, status: Array, rod_x: Array, qd_o: Array,
    qdd_o: Array, qddd_o: Array, tau_o: Array, screen: Array,
) -> None:  # fmt: skip
    """The samples' IK, Jacobian, rates, jerk and forces (module docstring), per sample.

    ``screen`` (N,) gets 1 where the Frobenius bound proves the conditioning, 0 where
    only the SVD can tell, −1 where the elimination met a zero pivot.
    """
    n = P.shape[0]
    m_p = platform[0]
    cx, cy, cz = platform[1], platform[2], platform[3]
    Ip = platform[4:13]
    max_cond, scale, cos_univ, cos_cone = platform[13], platform[14], platform[15], platform[16]
    gx, gy, gz = gravity[0], gravity[1], gravity[2]
    A = np.empty((6, 7))
    Js = np.empty((6, 6))
    Inv = np.empty((6, 6))
    load = np.empty(6)
    Wr = np.empty(6)
    for k in range(n):
        px, py, pz = P[k, 0], P[k, 1], P[k, 2]
        r00, r01, r02 = R[k, 0, 0], R[k, 0, 1], R[k, 0, 2]
        r10, r11, r12 = R[k, 1, 0], R[k, 1, 1], R[k, 1, 2]
        r20, r21, r22 = R[k, 2, 0], R[k, 2, 1], R[k, 2, 2]
        vx, vy, vz, wx, wy, wz = tw[k, 0], tw[k, 1], tw[k, 2], tw[k, 3], tw[k, 4], tw[k, 5]
        ax_, ay_, az_ = ac[k, 0], ac[k, 1], ac[k, 2]
        ex, ey, ez = ac[k, 3], ac[k, 4], ac[k, 5]
        jx, jy_, jz_ = jk[k, 0], jk[k, 1], jk[k, 2]
        hx, hy, hz = jk[k, 3], jk[k, 4], jk[k, 5]
        Wr[:] = 0.0
        for i in range(6):
            c = chain[i]
            # Arm r = R a_i and the rod quadratic (step 1).
            a0, a1, a2 = arm[i, 0], arm[i, 1], arm[i, 2]
            rx = r00 * a0 + r01 * a1 + r02 * a2
            ry = r10 * a0 + r11 * a1 + r12 * a2
            rz = r20 * a0 + r21 * a1 + r22 * a2
            dy = ry + (py - c[_C_RAIL_Y])
            dz = rz + (pz - c[_C_RAIL_Z])
            disc = c[_C_L2] - dy * dy - dz * dz
            nx = np.sqrt(max(disc, c[_C_FLOOR])) * c[_C_SIGN]
            q = rx + (px - nx)
            jy = dy / nx
            jz = dz / nx
            jac[k, i, 0] = 1.0
            jac[k, i, 1] = jy
            jac[k, i, 2] = jz
            jac[k, i, 3] = ry * jz - rz * jy
            jac[k, i, 4] = rz - rx * jz
            jac[k, i, 5] = rx * jy - ry
            sliders[k, i] = q
            rod_x[k, i] = nx
            # Steps 2–4 in the joint frame F_i.
            F = axes[i]
            n1 = F[0, 0] * nx + F[0, 1] * dy + F[0, 2] * dz
            n2 = F[1, 0] * nx + F[1, 1] * dy + F[1, 2] * dz
            n3 = F[2, 0] * nx + F[2, 1] * dy + F[2, 2] * dz
            hom_a0, hom_c0 = c[_C_A0], c[_C_C0]
            gamma = np.copysign(np.sqrt(max(c[_C_L2] - n1 * n1, 0.0)), hom_c0)
            c3 = hom_a0 * n1 + hom_c0 * gamma
            s3 = hom_c0 * n1 - hom_a0 * gamma
            if gamma == 0.0:
                c2 = 1.0
                s2 = -n2
            else:
                c2 = n3 / gamma
                s2 = -n2 / gamma
            # Spherical cone: n · R R_homeᵀ d0 / l² (the home rod carried by the platform).
            h0, h1, h2 = socket[i, 0], socket[i, 1], socket[i, 2]
            cone = nx * (r00 * h0 + r01 * h1 + r02 * h2)
            cone += dy * (r10 * h0 + r11 * h1 + r12 * h2)
            cone += dz * (r20 * h0 + r21 * h1 + r22 * h2)
            st = 0
            if disc <= 0.0:
                st |= 1
            if q < c[_C_LO] or q > c[_C_HI]:
                st |= 2
            # |θ| > limit ⟺ cos θ < cos(limit) (θ = atan2(s, c) ∈ [−π, π]).
            if c2 < cos_univ * np.sqrt(c2 * c2 + s2 * s2) or c3 < cos_univ * np.sqrt(
                c3 * c3 + s3 * s3
            ):
                st |= 4
            if cone < cos_cone:
                st |= 8
            if disc < c[_C_SHORT]:
                st |= 16
            status[k, i] = st

            # Rates: v_A = v + ω × r, a_A = v̇ + ω̇ × r + ω × (ω × r).
            wrx = wy * rz - wz * ry
            wry = wz * rx - wx * rz
            wrz = wx * ry - wy * rx
            vAx, vAy, vAz = vx + wrx, vy + wry, vz + wrz
            aAx = ax_ + (ey * rz - ez * ry) + (wy * wrz - wz * wry)
            aAy = ay_ + (ez * rx - ex * rz) + (wz * wrx - wx * wrz)
            aAz = az_ + (ex * ry - ey * rx) + (wx * wry - wy * wrx)
            qd = vAx + jy * vAy + jz * vAz
            ndx, ndy, ndz = vAx - qd, vAy, vAz
            qdd = (ndx * ndx + ndy * ndy + ndz * ndz) / nx + (aAx + jy * aAy + jz * aAz)
            nddx, nddy, nddz = aAx - qdd, aAy, aAz
            # Jerk of the joint centre and of the slider.
            edx = ey * rz - ez * ry  # ω̇ × r
            edy = ez * rx - ex * rz
            edz = ex * ry - ey * rx
            t1x = ey * wrz - ez * wry  # ω̇ × (ω × r)
            t1y = ez * wrx - ex * wrz
            t1z = ex * wry - ey * wrx
            t2x = wy * edz - wz * edy  # ω × (ω̇ × r)
            t2y = wz * edx - wx * edz
            t2z = wx * edy - wy * edx
            wwx = wy * wrz - wz * wry  # ω × (ω × r)
            wwy = wz * wrx - wx * wrz
            wwz = wx * wry - wy * wrx
            t3x = wy * wwz - wz * wwy  # ω × (ω × (ω × r))
            t3y = wz * wwx - wx * wwz
            t3z = wx * wwy - wy * wwx
            jAx = jx + (hy * rz - hz * ry) + 2.0 * t1x + t2x + t3x
            jAy = jy_ + (hz * rx - hx * rz) + 2.0 * t1y + t2y + t3y
            jAz = jz_ + (hx * ry - hy * rx) + 2.0 * t1z + t2z + t3z
            num = ndx * aAx + ndy * aAy + ndz * aAz
            num += nx * (jAx + jy * jAy + jz * jAz)
            num += 2.0 * (ndx * nddx + ndy * nddy + ndz * nddz) - ndx * qdd
            qd_o[k, i] = qd
            qdd_o[k, i] = qdd
            qddd_o[k, i] = num / nx

            # The rod frame e = [u2', d × u2', d] and the rod's ω, α in it.
            inv_l = c[_C_INV_L]
            dx = nx * inv_l
            ddy, ddz = dx * jy, dx * jz
            ux, uy, uz = u1[i, 0], u1[i, 1], u1[i, 2]
            px_ = uy * ddz - uz * ddy
            py_ = uz * dx - ux * ddz
            pz_ = ux * ddy - uy * dx
            sin = np.sqrt(px_ * px_ + py_ * py_ + pz_ * pz_)
            inv_s = 1.0 / sin
            cos = ux * dx + uy * ddy + uz * ddz
            e1x, e1y, e1z = px_ * inv_s, py_ * inv_s, pz_ * inv_s
            e2x = (ux - cos * dx) * inv_s
            e2y = (uy - cos * ddy) * inv_s
            e2z = (uz - cos * ddz) * inv_s
            cot = cos * inv_s
            x1 = (e1x * ndx + e1y * ndy + e1z * ndz) * inv_l
            x2 = (e2x * ndx + e2y * ndy + e2z * ndz) * inv_l
            y1 = (e1x * nddx + e1y * nddy + e1z * nddz) * inv_l
            y2 = (e2x * nddx + e2y * nddy + e2z * nddz) * inv_l
            o1, o2 = -x2, x1
            o3 = cot * o2
            al1 = o3 * o2 - y2
            al2 = y1 - o3 * o1
            al3 = cot * al2 - (o2 * inv_s) * (o1 * inv_s)
            # Rod moment N = I α + ω × I ω (rod frame), then Pᵀ M and the end force G_A.
            I = rod_inertia[i]
            Io1 = I[0, 0] * o1 + I[0, 1] * o2 + I[0, 2] * o3
            Io2 = I[1, 0] * o1 + I[1, 1] * o2 + I[1, 2] * o3
            Io3 = I[2, 0] * o1 + I[2, 1] * o2 + I[2, 2] * o3
            N1 = I[0, 0] * al1 + I[0, 1] * al2 + I[0, 2] * al3 + (o2 * Io3 - o3 * Io2)
            N2 = I[1, 0] * al1 + I[1, 1] * al2 + I[1, 2] * al3 + (o3 * Io1 - o1 * Io3)
            N3 = I[2, 0] * al1 + I[2, 1] * al2 + I[2, 2] * al3 + (o1 * Io2 - o2 * Io1)
            m1 = N1 * inv_l
            m2 = -(N2 + N3 * cot) * inv_l
            PMx = m1 * e2x + m2 * e1x
            PMy = m1 * e2y + m2 * e1y
            PMz = m1 * e2z + m2 * e1z
            mff, mf1f, mf = c[_C_MFF], c[_C_MF1F], c[_C_MF]
            Gx = PMx - mff * aAx - mf1f * qdd + mf * gx
            Gy = PMy - mff * aAy + mf * gy
            Gz = PMz - mff * aAz + mf * gz
            Wr[0] += Gx
            Wr[1] += Gy
            Wr[2] += Gz
            Wr[3] += ry * Gz - rz * Gy
            Wr[4] += rz * Gx - rx * Gz
            Wr[5] += rx * Gy - ry * Gx
            load[i] = c[_C_LOADG] * gx - (c[_C_LOADQ] * qdd + mf1f * aAx + PMx)

        # The platform's wrench about its origin.
        rcx = r00 * cx + r01 * cy + r02 * cz
        rcy = r10 * cx + r11 * cy + r12 * cz
        rcz = r20 * cx + r21 * cy + r22 * cz
        wcx = wy * rcz - wz * rcy
        wcy = wz * rcx - wx * rcz
        wcz = wx * rcy - wy * rcx
        acx = ax_ + (ey * rcz - ez * rcy) + (wy * wcz - wz * wcy)
        acy = ay_ + (ez * rcx - ex * rcz) + (wz * wcx - wx * wcz)
        acz = az_ + (ex * rcy - ey * rcx) + (wx * wcy - wy * wcx)
        Fx, Fy, Fz = m_p * (gx - acx), m_p * (gy - acy), m_p * (gz - acz)
        wbx = r00 * wx + r10 * wy + r20 * wz
        wby = r01 * wx + r11 * wy + r21 * wz
        wbz = r02 * wx + r12 * wy + r22 * wz
        dbx = r00 * ex + r10 * ey + r20 * ez
        dby = r01 * ex + r11 * ey + r21 * ez
        dbz = r02 * ex + r12 * ey + r22 * ez
        Iw0 = Ip[0] * wbx + Ip[1] * wby + Ip[2] * wbz
        Iw1 = Ip[3] * wbx + Ip[4] * wby + Ip[5] * wbz
        Iw2 = Ip[6] * wbx + Ip[7] * wby + Ip[8] * wbz
        T0 = Ip[0] * dbx + Ip[1] * dby + Ip[2] * dbz + (wby * Iw2 - wbz * Iw1)
        T1 = Ip[3] * dbx + Ip[4] * dby + Ip[5] * dbz + (wbz * Iw0 - wbx * Iw2)
        T2 = Ip[6] * dbx + Ip[7] * dby + Ip[8] * dbz + (wbx * Iw1 - wby * Iw0)
        Wp3 = rcy * Fz - rcz * Fy - (r00 * T0 + r01 * T1 + r02 * T2)
        Wp4 = rcz * Fx - rcx * Fz - (r10 * T0 + r11 * T1 + r12 * T2)
        Wp5 = rcx * Fy - rcy * Fx - (r20 * T0 + r21 * T1 + r22 * T2)
        # Jᵀ τ = −(W_p + W_r), partial pivoting; then τ − L.
        for row in range(6):
            for col in range(6):
                A[row, col] = jac[k, col, row]
        A[0, 6] = -(Fx + Wr[0])
        A[1, 6] = -(Fy + Wr[1])
        A[2, 6] = -(Fz + Wr[2])
        A[3, 6] = -(Wp3 + Wr[3])
        A[4, 6] = -(Wp4 + Wr[4])
        A[5, 6] = -(Wp5 + Wr[5])
        for col in range(6):
            piv = col
            big = abs(A[col, col])
            for row in range(col + 1, 6):
                if abs(A[row, col]) > big:
                    big = abs(A[row, col])
                    piv = row
            if piv != col:
                for j in range(col, 7):
                    A[col, j], A[piv, j] = A[piv, j], A[col, j]
            for row in range(col + 1, 6):
                f = A[row, col] / A[col, col]
                for j in range(col + 1, 7):
                    A[row, j] -= f * A[col, j]
        for row in range(5, -1, -1):
            s = A[row, 6]
            for j in range(row + 1, 6):
                s -= A[row, j] * tau_o[k, j]
            tau_o[k, row] = s / A[row, row]
        for i in range(6):
            tau_o[k, i] -= load[i]

        # Conditioning screen: ‖J_s‖_F ‖J_s⁻¹‖_F ≤ max_condition (Gauss–Jordan inverse).
        fro = 0.0
        for row in range(6):
            for col in range(6):
                v = jac[k, row, col] / scale if col >= 3 else jac[k, row, col]
                Js[row, col] = v
                fro += v * v
                Inv[row, col] = 1.0 if row == col else 0.0
        singular = False
        for col in range(6):
            piv = col
            big = abs(Js[col, col])
            for row in range(col + 1, 6):
                if abs(Js[row, col]) > big:
                    big = abs(Js[row, col])
                    piv = row
            if big == 0.0:
                singular = True
                break
            if piv != col:
                for j in range(6):
                    Js[col, j], Js[piv, j] = Js[piv, j], Js[col, j]
                    Inv[col, j], Inv[piv, j] = Inv[piv, j], Inv[col, j]
            d = 1.0 / Js[col, col]
            for j in range(6):
                Js[col, j] *= d
                Inv[col, j] *= d
            for row in range(6):
                if row != col:
                    f = Js[row, col]
                    if f != 0.0:
                        for j in range(6):
                            Js[row, j] -= f * Js[col, j]
                            Inv[row, j] -= f * Inv[col, j]
        if singular:
            screen[k] = -1
        else:
            fi = 0.0
            for row in range(6):
                for col in range(6):
                    fi += Inv[row, col] * Inv[row, col]
            screen[k] = 1 if np.sqrt(fro * fi) <= max_cond else 0


@dataclass(frozen=True, eq=False)
class Mapped:
    """What :func:`map_samples` gives: the IK of every sample and its slider commands."""

    ik: IKResult
    qd: Array  # (N, 6) [m/s]
    qdd: Array  # (N, 6) [m/s²]
    qddd: Array  # (N, 6) [m/s³]
    tau: Array  # (N, 6) [N], complete model, no friction


def map_samples(
    robot: Robot,
    position: Array,
    rotation: Array,
    twist: Array,
    accel: Array,
    jerk: Array,
    *,
    gravity: bool = True,
    kernel: Any = None,
) -> Mapped:
    """IK, Jacobian, conditioning, q̇, q̈, q⃛ and the complete model's τ of N samples in
    one compiled pass (module docstring). Arrays (N, 3), (N, 3, 3), (N, 6) × 3, base frame.

    ``kernel`` selects the implementation (default the compiled one); passing
    :func:`_kernel` itself runs the same loop interpreted, for tests on a few samples.
    """
    if kernel is None and not numba_installed():
        raise NumbaMissingError("the compiled kernel is not available (numba missing)")
    fn = kernel if kernel is not None else _compiled().samples
    p = np.ascontiguousarray(position, dtype=float).reshape(-1, 3)
    n = len(p)
    R = np.ascontiguousarray(rotation, dtype=float).reshape(n, 3, 3)
    tw, ac, jk = (np.ascontiguousarray(x, dtype=float).reshape(n, 6) for x in (twist, accel, jerk))
    g = np.asarray(robot.gravity, dtype=float) if gravity else np.zeros(3)
    out = [np.empty((n, 6)), np.empty((n, 6, 6))]
    status = np.empty((n, 6), dtype=np.uint8)
    rod_x, qd, qdd, qddd, tau = (np.empty((n, 6)) for _ in range(5))
    screen = np.empty(n, dtype=np.int8)
    fn(*_constants(robot), g, p, R, tw, ac, jk, *out, status, rod_x, qd, qdd, qddd, tau, screen)
    sliders, jac = out
    ok = screen == 1
    unsure = np.flatnonzero(screen != 1)
    if unsure.size:
        Js = jac[unsure].copy()
        Js[..., 3:] /= robot.characteristic_length
        s = np.linalg.svd(Js, compute_uv=False)
        ok[unsure] = s[:, 0] <= robot.limits.joints.max_condition * s[:, -1]
    ik = IKResult.without_joints(robot, p, R, sliders, status, jac, rod_x, conditioned=ok)
    return Mapped(ik, qd, qdd, qddd, tau)


# ---- the platform's angular path derivatives ------------------------------------------

# 1/(2k+2)!, 1/(2k+3)! with alternating signs, and the same times 2k: the Taylor series
# of control.screws._left_jacobian_coefficients, term for term.
_SERIES = np.array(
    [
        [
            (-1.0) ** k / math.factorial(2 * k + 2),
            (-1.0) ** k / math.factorial(2 * k + 3),
            (-1.0) ** k * 2 * k / math.factorial(2 * k + 2),
            (-1.0) ** k * 2 * k / math.factorial(2 * k + 3),
        ]
        for k in range(12)
    ]
)


def _left_coefficients(theta: float, series: Array) -> tuple[float, float, float, float]:
    """a = (1 − cos θ)/θ², b = (θ − sin θ)/θ³, (1/θ) da/dθ, (1/θ) db/dθ, as in
    :func:`control.screws._left_jacobian_coefficients` (series below θ = 1)."""
    if theta < 1.0:
        t2 = theta * theta
        a = b = da = db = 0.0
        for k in range(11, -1, -1):
            a = a * t2 + series[k, 0]
            b = b * t2 + series[k, 1]
            if k >= 1:
                da = da * t2 + series[k, 2]
                db = db * t2 + series[k, 3]
        return a, b, da, db
    c, s = np.cos(theta), np.sin(theta)
    t2 = theta * theta
    return (
        (1 - c) / t2,
        (theta - s) / (t2 * theta),
        (theta * s - 2 * (1 - c)) / (t2 * t2),
        (3 * s - theta * c - 2 * theta) / (t2 * t2 * theta),
    )


def _omega_rate(
    p0: float, p1: float, p2: float, f0: float, f1: float, f2: float,
    g0: float, g1: float, g2: float, series: Array,
) -> tuple[float, float, float]:  # fmt: skip
    """ω'' = J_l(φ) φ'' + J̇_l(φ, φ') φ' for φ = p, φ' = f, φ'' = g (Barfoot 2017,
    eq. 7.77a, differentiated by the product rule on a(θ), b(θ))."""
    theta = np.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    a, b, da, db = _left_coefficients(theta, series)
    pp = p0 * f0 + p1 * f1 + p2 * f2
    # J_l g = g + a φ × g + b φ × (φ × g)
    x0, x1, x2 = p1 * g2 - p2 * g1, p2 * g0 - p0 * g2, p0 * g1 - p1 * g0
    y0, y1, y2 = p1 * x2 - p2 * x1, p2 * x0 - p0 * x2, p0 * x1 - p1 * x0
    # J̇_l f = da pp φ × f + a f × f (= 0) + db pp φ × (φ × f) + b (f × (φ × f) + φ × (f × f))
    u0, u1, u2 = p1 * f2 - p2 * f1, p2 * f0 - p0 * f2, p0 * f1 - p1 * f0  # φ × f
    v0, v1, v2 = p1 * u2 - p2 * u1, p2 * u0 - p0 * u2, p0 * u1 - p1 * u0  # φ × (φ × f)
    z0, z1, z2 = f1 * u2 - f2 * u1, f2 * u0 - f0 * u2, f0 * u1 - f1 * u0  # f × (φ × f)
    return (
        g0 + a * x0 + b * y0 + da * pp * u0 + db * pp * v0 + b * z0,
        g1 + a * x1 + b * y1 + da * pp * u1 + db * pp * v1 + b * z1,
        g2 + a * x2 + b * y2 + da * pp * u2 + db * pp * v2 + b * z2,
    )


def _omega_kernel(
    phi: Array, f1: Array, f2: Array, f3: Array, eps: float, taylor: float, series: Array,
    w1: Array, w2: Array, w3: Array,
) -> None:  # fmt: skip
    """ω' = J_l φ', ω'' and ω''' (central difference of ω'' ±``eps`` along the cubic of φ)
    for every sample: with ``taylor`` 0 the first-order shifts of
    :meth:`planner.path.GeometricPath.platform`, with 1 the local cubic's full Taylor
    shifts of :func:`planner.ptp._platform_motion` (derivatives in time there)."""
    q2, q3 = taylor * eps * eps / 2, taylor * eps * eps * eps / 6
    for k in range(phi.shape[0]):
        p0, p1, p2 = phi[k, 0], phi[k, 1], phi[k, 2]
        a0, a1, a2 = f1[k, 0], f1[k, 1], f1[k, 2]
        b0, b1, b2 = f2[k, 0], f2[k, 1], f2[k, 2]
        c0, c1, c2 = f3[k, 0], f3[k, 1], f3[k, 2]
        theta = np.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        a, b, _, _ = _left_coefficients(theta, series)
        x0, x1, x2 = p1 * a2 - p2 * a1, p2 * a0 - p0 * a2, p0 * a1 - p1 * a0
        y0, y1, y2 = p1 * x2 - p2 * x1, p2 * x0 - p0 * x2, p0 * x1 - p1 * x0
        w1[k, 0] = a0 + a * x0 + b * y0
        w1[k, 1] = a1 + a * x1 + b * y1
        w1[k, 2] = a2 + a * x2 + b * y2
        w2[k, 0], w2[k, 1], w2[k, 2] = _omega_rate(p0, p1, p2, a0, a1, a2, b0, b1, b2, series)
        h0, h1, h2 = _omega_rate(
            p0 + eps * a0 + (q2 * b0 + q3 * c0), p1 + eps * a1 + (q2 * b1 + q3 * c1),
            p2 + eps * a2 + (q2 * b2 + q3 * c2), a0 + eps * b0 + q2 * c0,
            a1 + eps * b1 + q2 * c1, a2 + eps * b2 + q2 * c2, b0 + eps * c0, b1 + eps * c1,
            b2 + eps * c2, series,
        )  # fmt: skip
        l0, l1, l2 = _omega_rate(
            p0 - eps * a0 + (q2 * b0 - q3 * c0), p1 - eps * a1 + (q2 * b1 - q3 * c1),
            p2 - eps * a2 + (q2 * b2 - q3 * c2), a0 - eps * b0 + q2 * c0,
            a1 - eps * b1 + q2 * c1, a2 - eps * b2 + q2 * c2, b0 - eps * c0, b1 - eps * c1,
            b2 - eps * c2, series,
        )  # fmt: skip
        w3[k, 0] = (h0 - l0) / (2 * eps)
        w3[k, 1] = (h1 - l1) / (2 * eps)
        w3[k, 2] = (h2 - l2) / (2 * eps)


def omega_terms(
    phi: Array, f1: Array, f2: Array, f3: Array, eps: float, *, taylor: bool = False
) -> tuple[Array, Array, Array]:
    """ω', ω'', ω''' (M, 3) of the rotation-vector path φ with its first three derivatives
    (M, 3): the compiled :meth:`planner.path.GeometricPath.platform` terms, or with
    ``taylor`` those of :func:`planner.ptp._platform_motion` (same equations)."""
    n = len(phi)
    w1, w2, w3 = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    args = [np.ascontiguousarray(x, dtype=float) for x in (phi, f1, f2, f3)]
    _compiled().omega(*args, float(eps), 1.0 if taylor else 0.0, _SERIES, w1, w2, w3)
    return w1, w2, w3


# ---- what the planner needs around the kernel ------------------------------------------


def _maxima_kernel(
    qd: Array, qdd: Array, qddd: Array, tau: Array, tw: Array, ac: Array, jk: Array,
    value: Array, index: Array,
) -> None:  # fmt: skip
    """Largest value and its sample of the ten series of :func:`planner.limits.evaluate_limits`,
    in its order: |q̇|, |q̈|, |q⃛|, |τ| (max over sliders), then |v|, |ω|, |v̇|, |ω̇|, |v⃛|, |ω̈|."""
    value[:] = -1.0
    index[:] = 0
    for k in range(qd.shape[0]):
        for s, x in enumerate((qd, qdd, qddd, tau)):
            m = 0.0
            for i in range(6):
                m = max(m, abs(x[k, i]))
            if m > value[s]:
                value[s] = m
                index[s] = k
        for s, x in enumerate((tw, ac, jk)):
            for h in range(2):
                o = 3 * h
                m = np.sqrt(x[k, o] ** 2 + x[k, o + 1] ** 2 + x[k, o + 2] ** 2)
                if m > value[4 + 2 * s + h]:
                    value[4 + 2 * s + h] = m
                    index[4 + 2 * s + h] = k


def _cubic_kernel(
    starts: Array, p: Array, v: Array, a: Array, j: Array, t: Array, out: Array, col: int
) -> None:
    """Position, velocity, acceleration, jerk of one piecewise-cubic coordinate at times t
    (segment i from starts[i] to starts[i + 1], at rest after the last) into out[:, col],
    out[:, 6 + col], out[:, 12 + col], out[:, 18 + col], as :func:`planner.ptp._sample`."""
    n_seg = len(p)
    i = 0
    for k in range(len(t)):
        tk = t[k]
        while i < n_seg - 1 and tk >= starts[i + 1]:
            i += 1
        h = min(tk - starts[i], starts[i + 1] - starts[i])
        out[k, col] = p[i] + h * (v[i] + h * (a[i] / 2 + h * j[i] / 6))
        out[k, 6 + col] = v[i] + h * (a[i] + h * j[i] / 2)
        out[k, 12 + col] = a[i] + h * j[i]
        out[k, 18 + col] = 0.0 if tk >= starts[n_seg] else j[i]


def limit_maxima(
    qd: Array, qdd: Array, qddd: Array, tau: Array, tw: Array, ac: Array, jk: Array
) -> tuple[Array, NDArray[np.int64]]:
    """(10,) maxima and (10,) their samples of the limited series (see :func:`_maxima_kernel`)."""
    value, index = np.empty(10), np.empty(10, dtype=np.int64)
    args = [np.ascontiguousarray(x, dtype=float) for x in (qd, qdd, qddd, tau, tw, ac, jk)]
    _compiled().maxima(*args, value, index)
    return value, index


def piecewise_cubics(segments: list[tuple[Array, Array, Array, Array, Array]], t: Array) -> Array:
    """(N, 24) [x, ẋ, ẍ, x⃛] of six piecewise-cubic coordinates at sorted times t; each
    segment table is (starts (S + 1,), p, v, a, j (S,))."""
    out = np.empty((len(t), 24))
    tt = np.ascontiguousarray(t, dtype=float)
    for col, seg in enumerate(segments):
        _compiled().cubic(*(np.ascontiguousarray(x, dtype=float) for x in seg), tt, out, col)
    return out


def reach(robot: Robot, position: Array, rotation: Array) -> IKResult:
    """The inverse kinematics of poses (N, 3), (N, 3, 3) or one pose, for their
    reachability: compiled when available, else :func:`control.kinematics.inverse_kinematics`."""
    if not available():
        return inverse_kinematics(robot, position, rotation)
    p = np.asarray(position, dtype=float).reshape(-1, 3)
    zero = np.zeros((len(p), 6))
    return map_samples(robot, p, np.asarray(rotation).reshape(-1, 3, 3), zero, zero, zero).ik


def _rotations_kernel(phi: Array, R0: Array, out: Array) -> None:
    """exp(φ_k) R0 for every rotation vector φ_k: Rodrigues, R = cos θ I + (sin θ/θ) φ̂ +
    ((1 − cos θ)/θ²) φ φᵀ, with the coefficients of :func:`control.screws.exp_so3`."""
    for k in range(phi.shape[0]):
        x, y, z = phi[k, 0], phi[k, 1], phi[k, 2]
        t2 = x * x + y * y + z * z
        t = np.sqrt(t2)
        if t < 1e-2:  # control.screws._SERIES_ANGLE
            a = 1 - t2 / 6 * (1 - t2 / 20 * (1 - t2 / 42))
            b = 0.5 - t2 / 24 * (1 - t2 / 30 * (1 - t2 / 56))
        else:
            a = np.sin(t) / t
            b = 2 * np.sin(t / 2) ** 2 / t2
        c = np.cos(t)
        E = (
            (c + b * x * x, b * x * y - a * z, b * x * z + a * y),
            (b * x * y + a * z, c + b * y * y, b * y * z - a * x),
            (b * x * z - a * y, b * y * z + a * x, c + b * z * z),
        )
        for i in range(3):
            for j in range(3):
                out[k, i, j] = E[i][0] * R0[0, j] + E[i][1] * R0[1, j] + E[i][2] * R0[2, j]


def rotations(phi: Array, R0: Array) -> Array:
    """(N, 3, 3) exp(φ) R0 for rotation vectors φ (N, 3): compiled
    ``control.screws.exp_so3(phi) @ R0`` when available."""
    if not available():
        out: Array = exp_so3(phi) @ R0
        return out
    res = np.empty((len(phi), 3, 3))
    _compiled().rotations(
        np.ascontiguousarray(phi, dtype=float), np.ascontiguousarray(R0, dtype=float), res
    )
    return res


def _table_kernel(
    s: Array, knots: Array, n: NDArray[np.int64], offset: NDArray[np.int64], Y: Array,
    herm: NDArray[np.int64], deriv: NDArray[np.int64], lin: NDArray[np.int64], out: Array,
    slope: Array,
) -> None:  # fmt: skip
    """Columns of the table ``Y`` at path positions s, as :meth:`planner.path.TermTable.at`:
    segment i of the knots holds n[i] uniform intervals from row offset[i]; columns
    ``herm`` by cubic Hermite interpolation with the derivative columns ``deriv`` (per
    metre of s), columns ``lin`` linearly, with their slopes d/ds in ``slope`` (one column
    per ``lin`` column)."""
    W = len(knots)
    for k in range(len(s)):
        x = min(max(s[k], 0.0), knots[W - 1])
        i = min(max(np.searchsorted(knots, x, side="right") - 1, 0), W - 2)
        L = knots[i + 1] - knots[i]
        pos = (x - knots[i]) / L * n[i]
        j = min(max(int(np.floor(pos)), 0), n[i] - 1)
        t = pos - j
        i0 = offset[i] + j
        i1 = i0 + 1
        step = L / n[i]
        t2, t3 = t * t, t * t * t
        h00, h10 = 2 * t3 - 3 * t2 + 1, (t3 - 2 * t2 + t) * step
        h01, h11 = -2 * t3 + 3 * t2, (t3 - t2) * step
        for c in range(len(herm)):
            a, d = herm[c], deriv[c]
            out[k, a] = h00 * Y[i0, a] + h10 * Y[i0, d] + h01 * Y[i1, a] + h11 * Y[i1, d]
        for c in range(len(lin)):
            a = lin[c]
            out[k, a] = Y[i0, a] + t * (Y[i1, a] - Y[i0, a])
            slope[k, c] = (Y[i1, a] - Y[i0, a]) / step


def table_at(
    s: Array, knots: Array, n: Array, offset: Array, Y: Array, herm: Array, deriv: Array,
    lin: Array,
) -> tuple[Array, Array]:  # fmt: skip
    """(M, columns of Y) interpolated at s and (M, len(lin)) the slopes of the linearly
    interpolated columns (see :func:`_table_kernel`), compiled."""
    out = np.empty((len(s), Y.shape[1]))
    slope = np.empty((len(s), len(lin)))
    ints = (np.ascontiguousarray(x, dtype=np.int64) for x in (n, offset, herm, deriv, lin))
    n_, off_, herm_, deriv_, lin_ = ints
    _compiled().table(
        np.ascontiguousarray(s, dtype=float), np.ascontiguousarray(knots, dtype=float), n_,
        off_, Y, herm_, deriv_, lin_, out, slope,
    )  # fmt: skip
    return out, slope


def _crossings_kernel(s: Array, v: Array, a: Array, h: float, targets: Array, out: Array) -> None:
    """Times at which the piecewise-cubic s(t) of the nodes (s, v, a) on t_k = k h reaches
    each target, as :func:`planner.retime._crossings`: 20 bisections on the monotone
    cubic of its interval, then two Newton steps."""
    K = len(s) - 1
    for m in range(len(targets)):
        g = targets[m]
        k = min(max(np.searchsorted(s, g, side="left") - 1, 0), K - 1)
        j = (a[k + 1] - a[k]) / h
        lo, hi = 0.0, h
        for _ in range(20):
            mid = 0.5 * (lo + hi)
            if s[k] + mid * (v[k] + mid * (a[k] / 2 + mid * j / 6)) < g:
                lo = mid
            else:
                hi = mid
        tau = 0.5 * (lo + hi)
        for _ in range(2):
            sv = s[k] + tau * (v[k] + tau * (a[k] / 2 + tau * j / 6))
            vv = v[k] + tau * (a[k] + tau * j / 2)
            if vv > 0:
                tau = tau - (sv - g) / vv
            tau = min(max(tau, 0.0), h)
        out[m] = k * h + tau


def crossings(nodes: tuple[Array, Array, Array], h: float, targets: Array) -> Array:
    """Compiled :func:`planner.retime._crossings` (see :func:`_crossings_kernel`)."""
    out = np.empty(len(targets))
    s, v, a = (np.ascontiguousarray(x, dtype=float) for x in nodes)
    _compiled().crossings(s, v, a, float(h), np.ascontiguousarray(targets, dtype=float), out)
    return out


def _projected_kernel(
    y1: Array, y2: Array, y3: Array, y4: Array, c1: Array, c2: Array, c3: Array, out: Array
) -> None:
    """For every point m: the unit vector e of w = c1 y1 + c2 y2 + c3 y3 (where w vanishes,
    of y1, else y2, as :func:`planner.retime._unit`) and its dot products with y1, y2, y3,
    y4 into out[m] (the norm constraint |w| ≤ B linearized as e · w ≤ B; y4 is the next
    path derivative of y3, for the linearization in s)."""
    for m in range(y1.shape[0]):
        w0 = c1[m] * y1[m, 0] + c2[m] * y2[m, 0] + c3[m] * y3[m, 0]
        w1 = c1[m] * y1[m, 1] + c2[m] * y2[m, 1] + c3[m] * y3[m, 1]
        w2 = c1[m] * y1[m, 2] + c2[m] * y2[m, 2] + c3[m] * y3[m, 2]
        for f in (y1, y2):
            nf = np.sqrt(f[m, 0] ** 2 + f[m, 1] ** 2 + f[m, 2] ** 2)
            if np.sqrt(w0 * w0 + w1 * w1 + w2 * w2) < 1e-12 * (1 + nf):
                w0, w1, w2 = f[m, 0], f[m, 1], f[m, 2]
        n = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        if n > 0:
            w0, w1, w2 = w0 / n, w1 / n, w2 / n
        else:
            w0 = w1 = w2 = 0.0
        out[m, 0] = w0 * y1[m, 0] + w1 * y1[m, 1] + w2 * y1[m, 2]
        out[m, 1] = w0 * y2[m, 0] + w1 * y2[m, 1] + w2 * y2[m, 2]
        out[m, 2] = w0 * y3[m, 0] + w1 * y3[m, 1] + w2 * y3[m, 2]
        out[m, 3] = w0 * y4[m, 0] + w1 * y4[m, 1] + w2 * y4[m, 2]


def projected(
    y1: Array, y2: Array, y3: Array, y4: Array, c1: Array, c2: Array, c3: Array
) -> tuple[Array, Array, Array, Array]:
    """(M, 1) each: e · y1, e · y2, e · y3, e · y4 with e the unit vector of c1 y1 + c2 y2 +
    c3 y3 (see :func:`_projected_kernel`); y (M, 3), c (M,)."""
    out = np.empty((len(y1), 4))
    ys = [np.ascontiguousarray(y, dtype=float) for y in (y1, y2, y3, y4)]
    cs = [np.ascontiguousarray(c, dtype=float).reshape(-1) for c in (c1, c2, c3)]
    _compiled().projected(*ys, *cs, out)
    return out[:, 0:1], out[:, 1:2], out[:, 2:3], out[:, 3:4]
