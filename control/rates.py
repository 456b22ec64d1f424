"""Velocity and acceleration kinematics of the chains: sliders, rods and universal joints.

Given the platform pose (through its inverse kinematics), twist [v; ω] and acceleration
[v̇; ω̇] (base frame, v the velocity of the platform origin), every chain's motion follows
from the rigid rod |n_i| = l_i, n_i = A_i − B_i:

- slider speed (paper eq. 13): n · (v_A − q̇ x̂) = 0 ⇒ q̇ = n · v_A / n_x = J_i · [v; ω];
- slider acceleration, differentiating once more: n · (a_A − q̈ x̂) + |ṅ|² = 0 ⇒
  q̈ = (n · a_A + |ṅ|²) / n_x = J_i·[v̇; ω̇] + J̇_i·[v; ω], an exact J̇·twist;
- the rod's angular velocity ω_r: its part across the rod is d × ḋ (d = n/l); its part
  along the rod is fixed by the universal joint, ω_r ∈ span(u1, u2') with u2' = u1 × d /
  |u1 × d| the joint's second axis now. The same for the angular acceleration, where the
  joint adds θ̇2 θ̇3 (u1 × u2') (the second axis turns with the first).

Here v_A = v + ω × r and a_A = v̇ + ω̇ × r + ω × (ω × r) with r_i = R a_i, so both are a
per-sample 3 × 3 map of the constant arm a_i: [ω]× R and ([ω̇]× + [ω]×[ω]×) R.

Computed in the rod frame e = [u2', d × u2', d] (the frame the rod's inertia is given in),
the rest is a few products each. With s = |u1 × d| and c = u1 · d, the first axis is
u1 = s e2 + c e3 and k = u1 × u2' = c e2 − s e3, so with ḋ = Σ x_j e_j, d̈ = Σ y_j e_j:

- ω_r = (−x2, x1, c x1 / s) (ω_r · k = 0), θ̇3 = ω_r · u2' = −x2, θ̇2 = ω_r · u1 = x1 / s;
- α_r = d × (d̈ − ω_r × (ω_r × d)) + ((θ̇2 θ̇3 − α_⊥ · k)/(d · k)) d
      = (ω3 ω2 − y2, y1 − ω3 ω1, (c α2 − θ̇2 θ̇3)/s), θ̈3 = α1, θ̈2 = s α2 + c α3.

Arrays are (N, 6, 3) per chain vector, (N, 6) per chain scalar, the batch axis first.
Internally every quantity is chain-major, (6, B) per component, over blocks of B samples
(:mod:`control.chain_blocks`): per-chain constants are then rows along the contiguous
batch axis, and a block's temporaries stay in cache. That kernel (:func:`motion_maps`,
:func:`chain_motion`, :class:`ChainMotion`) is public because :mod:`control.dynamics`
runs it too, on its own blocks.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from control.chain_blocks import (
    Array,
    Vec3,
    blocks,
    chain_tile,
    components,
    dot,
    rod_x_rows,
    rotation_rows,
    sum_of_products,
)
from control.errors import InvalidRequestError
from control.kinematics import IKResult
from control.robot import Robot

# A constant per-chain vector as (6, b) tiles of its components, None where the component
# is zero for every chain (the slider-fixed universal axes of a robot are often ⊥ X).
Axis = tuple["Array | None", "Array | None", "Array | None"]


def _axis_dot(u: Axis, x: Vec3) -> Array:
    """u · x for a constant :data:`Axis` u (not zero)."""
    terms = [uk * xk for uk, xk in zip(u, x, strict=True) if uk is not None]
    return sum(terms[1:], terms[0])


def _axis_cross(u: Axis, x: Vec3) -> Vec3:
    """u × x for a constant :data:`Axis` u."""

    def diff(a: Array | None, xa: Array, b: Array | None, xb: Array) -> Array:  # a xa − b xb
        if a is None:
            return -(b * xb) if b is not None else np.zeros_like(xa)
        return a * xa - b * xb if b is not None else a * xa

    ux, uy, uz = u
    X, Y, Z = x
    return (diff(uy, Z, uz, Y), diff(uz, X, ux, Z), diff(ux, Y, uy, X))


def _axis(u: Array, b: int) -> Axis:
    """(6, 3) per-chain vectors as an :data:`Axis` tiled to (6, b)."""
    return (
        chain_tile(u[:, 0], b) if np.any(u[:, 0]) else None,
        chain_tile(u[:, 1], b) if np.any(u[:, 1]) else None,
        chain_tile(u[:, 2], b) if np.any(u[:, 2]) else None,
    )


@lru_cache(maxsize=16)
def joint_centre_map(robot: Robot) -> Array:
    """The (18, 12) map from a per-sample [vec(M) (row-major); t] to the points M a_i + t.

    Row 6 k + i gives component k for chain i, a_i being its spherical joint's centre in
    the platform frame (``robot.platform_joints``) [m]. With M = R and t = 0 (the first
    nine columns and :func:`~control.chain_blocks.rotation_rows`) the products are the
    arms r_i = R a_i; with the maps of :func:`motion_maps` the joint centres' velocity
    v_A,i = [ω]× R a_i + v and acceleration a_A,i = S R a_i + v̇. ``(map @ X).reshape(3,
    6, B)`` gives them chain-major for (12, B) rows X.
    """
    arm_map = np.zeros((3, 6, 12))
    for k in range(3):
        arm_map[k, :, 3 * k : 3 * k + 3] = robot.platform_joints
        arm_map[k, :, 9 + k] = 1.0
    return arm_map.reshape(18, 12)


@dataclass(frozen=True, eq=False)
class _Constants:
    """Per-robot constants of the chain-major kernel, tiled to (6, b) for blocks of b."""

    arm_map: Array  # :func:`joint_centre_map`
    u1: Axis  # first universal-joint axis (fixed to the slider)
    inv_l: Array  # 1 / rod length


@lru_cache(maxsize=16)
def _constants(robot: Robot, b: int) -> _Constants:
    return _Constants(
        arm_map=joint_centre_map(robot),
        u1=_axis(robot.universal_axes[:, 0], b),
        inv_l=chain_tile(1.0 / robot.rod_length, b),
    )


def motion_maps(R9: Array, tw: Array, ac: Array) -> tuple[Array, Array]:
    """Per-sample maps of the joint centres' motion, for n samples.

    v_A,i = v + ω × r_i = [ω]× R a_i + v and a_A,i = v̇ + ω̇ × r_i + ω × (ω × r_i) =
    S R a_i + v̇ with S = [ω̇]× + [ω]×[ω]× = [ω̇]× + ω ωᵀ − |ω|² I: linear in the constant
    arm a_i, so one product with :func:`joint_centre_map` per block gives every chain's.

    Parameters
    ----------
    R9 : (9, n) rows of vec(R) (row-major) of the platform rotations
    tw : (6, n) rows of the twist [v; ω] [m/s, rad/s], base frame
    ac : (6, n) rows of its time derivative [v̇; ω̇] [m/s², rad/s²]

    Returns
    -------
    X_v, X_a : (12, n) rows [vec([ω]× R); v] and [vec(S R); v̇]
    """
    n = R9.shape[1]
    R = R9.reshape(3, 3, n)
    (w0, w1, w2), (e0, e1, e2) = components(tw[3:]), components(ac[3:])
    ww = w0 * w0 + w1 * w1 + w2 * w2
    w01, w02, w12 = w0 * w1, w0 * w2, w1 * w2
    S = (
        (w0 * w0 - ww, w01 - e2, w02 + e1),
        (w01 + e2, w1 * w1 - ww, w12 - e0),
        (w02 - e1, w12 + e0, w2 * w2 - ww),
    )
    W = ((None, -w2, w1), (w2, None, -w0), (-w1, w0, None))  # [ω]×
    Xv, Xa = np.empty((12, n)), np.empty((12, n))
    for k in range(3):
        for j in range(3):
            Rj = (R[0, j], R[1, j], R[2, j])
            Xv[3 * k + j] = _axis_dot(W[k], Rj)
            Xa[3 * k + j] = dot(S[k], Rj)
    Xv[9:], Xa[9:] = tw[:3], ac[:3]
    return Xv, Xa


class ChainMotion(NamedTuple):
    """Chain-major rates of B samples: every array (6, B), vectors as component triples
    (:data:`~control.chain_blocks.Vec3`), base frame and SI units unless noted.

    ``omega`` and ``alpha`` are in the rod frame e = [u2', d × u2', d] (``e1``, ``e2``,
    ``d`` in the base frame); ``sin``, ``cos``, ``cot`` are s = |u1 × d|, c = u1 · d, c/s.
    """

    arm: Vec3  # r = A − p [m]
    qd: Array  # q̇ [m/s]
    qdd: Array  # q̈ [m/s²]
    rod_dot: Vec3  # ṅ [m/s]
    point_accel: Vec3  # a_A [m/s²]
    d: Vec3  # n / l, unit
    e1: Vec3  # u2', unit
    e2: Vec3  # d × u2', unit
    sin: Array
    cos: Array
    cot: Array
    omega: Vec3  # rod angular velocity [rad/s], rod frame
    alpha: Vec3  # rod angular acceleration [rad/s²], rod frame

    def take(self, s: slice) -> ChainMotion:
        """The samples ``s`` of every array (contiguous copies, for the kernels' fast path)."""

        def cut(x: Array) -> Array:
            return np.ascontiguousarray(x[:, s])

        fields: list[Any] = [tuple(map(cut, f)) if isinstance(f, tuple) else cut(f) for f in self]
        return ChainMotion(*fields)

    def put(self, s: slice, block: ChainMotion) -> None:
        """Write ``block`` into samples ``s``."""
        dst: Any
        src: Any
        for dst, src in zip(self, block, strict=True):
            pairs = zip(dst, src, strict=True) if isinstance(dst, tuple) else [(dst, src)]
            for dk, sk in pairs:
                dk[:, s] = sk


def _empty_motion(n: int) -> ChainMotion:
    """Storage for n samples: one buffer (large enough for numpy to ask for huge pages,
    whose few page faults cost far less than those of thirty separate arrays)."""
    buf = iter(np.empty((29, 6, n)))  # 9 vectors, 5 scalars

    def vec() -> Vec3:
        return (next(buf), next(buf), next(buf))

    return ChainMotion(
        arm=vec(),
        qd=next(buf),
        qdd=next(buf),
        rod_dot=vec(),
        point_accel=vec(),
        d=vec(),
        e1=vec(),
        e2=vec(),
        sin=next(buf),
        cos=next(buf),
        cot=next(buf),
        omega=vec(),
        alpha=vec(),
    )


def chain_motion(
    robot: Robot, R9: Array, Xv: Array, Xa: Array, jy: Array, jz: Array, nx: Array
) -> ChainMotion:
    """Rates of one block of B samples (see the module docstring), chain-major.

    Parameters
    ----------
    R9 : (9, B) platform rotations, rows of vec(R) (row-major)
    Xv, Xa : (12, B) the joint centres' motion maps (:func:`motion_maps`)
    jy, jz : (6, B) Jacobian columns 1 and 2, n_y / n_x and n_z / n_x
    nx : (6, B) rod x components n_x [m]

    Returns
    -------
    The rates of the block, :class:`ChainMotion` (fresh arrays).
    """
    b = nx.shape[1]
    c = _constants(robot, b)
    r = components((c.arm_map[:, :9] @ R9).reshape(3, 6, b))
    vA = components((c.arm_map @ Xv).reshape(3, 6, b))
    aA = components((c.arm_map @ Xa).reshape(3, 6, b))
    # n = n_x (1, j_y, j_z): q̇ = n·v_A / n_x, q̈ = (n·a_A + |ṅ|²) / n_x.
    qd = sum_of_products((jy, vA[1]), (jz, vA[2]), plus=vA[0])
    ndot = (vA[0] - qd, vA[1], vA[2])
    qdd = dot(ndot, ndot)
    qdd /= nx
    qdd += sum_of_products((jy, aA[1]), (jz, aA[2]), plus=aA[0])
    nddot = (aA[0] - qdd, aA[1], aA[2])

    # Rod frame: e1 = u2' = u1 × d / s, e2 = d × e1 = (u1 − c d) / s, e3 = d.
    dx = nx * c.inv_l
    d = (dx, dx * jy, dx * jz)
    p = _axis_cross(c.u1, d)
    sin = np.sqrt(dot(p, p))  # zero only at the joint's singularity
    inv_s = 1.0 / sin
    cos = _axis_dot(c.u1, d)
    e1 = (p[0] * inv_s, p[1] * inv_s, p[2] * inv_s)
    cd = (cos * d[0], cos * d[1], cos * d[2])

    def e2_(k: int) -> Array:
        u = c.u1[k]
        return (-cd[k] if u is None else u - cd[k]) * inv_s

    e2 = (e2_(0), e2_(1), e2_(2))
    cot = cos * inv_s

    # ω_r and α_r in the rod frame, with ḋ = ṅ / l and d̈ = n̈ / l.
    x1, x2 = dot(e1, ndot) * c.inv_l, dot(e2, ndot) * c.inv_l
    y1, y2 = dot(e1, nddot) * c.inv_l, dot(e2, nddot) * c.inv_l
    w1, w2 = -x2, x1
    w3 = cot * w2
    a1 = w3 * w2
    a1 -= y2
    a2 = y1 - w3 * w1
    a3 = cot * a2
    a3 -= (w2 * inv_s) * (w1 * inv_s)  # (c α2 − θ̇2 θ̇3)/s, θ̇2 = ω2/s, θ̇3 = ω1
    return ChainMotion(
        arm=r,
        qd=qd,
        qdd=qdd,
        rod_dot=ndot,
        point_accel=aA,
        d=d,
        e1=e1,
        e2=e2,
        sin=sin,
        cos=cos,
        cot=cot,
        omega=(w1, w2, w3),
        alpha=(a1, a2, a3),
    )


def checked_motion(ik: IKResult, twist: ArrayLike, accel: ArrayLike) -> tuple[Array, Array]:
    """The twist [v; ω] [m/s, rad/s] and acceleration [v̇; ω̇] [m/s², rad/s²] of the N
    samples of ``ik`` as (N, 6) arrays; :class:`InvalidRequestError` if any value is NaN
    or infinite (the kernels would carry it through to every output without a word)."""
    n = len(ik.sliders)
    tw = np.asarray(twist, dtype=float).reshape(n, 6)
    ac = np.asarray(accel, dtype=float).reshape(n, 6)
    if not (np.isfinite(tw).all() and np.isfinite(ac).all()):
        raise InvalidRequestError("twist/acceleration: expected finite numbers, got NaN or inf")
    return tw, ac


def _stack(x: Vec3) -> Array:
    """(N, 6, 3) from three chain-major (6, N) components."""
    out = np.empty((x[0].shape[1], 6, 3))
    for k in range(3):
        out[..., k] = x[k].T
    return out


@dataclass(frozen=True, eq=False)
class ChainRates:
    """Motion of every chain for N samples (base frame, SI).

    qd:                (N, 6)    slider speeds [m/s]
    qdd:               (N, 6)    slider accelerations [m/s²]
    rod_dir:           (N, 6, 3) unit rod directions d = n / l
    rod_dot:           (N, 6, 3) ṅ [m/s]
    rod_ddot:          (N, 6, 3) n̈ [m/s²]
    rod_omega:         (N, 6, 3) rod angular velocity [rad/s]
    rod_alpha:         (N, 6, 3) rod angular acceleration [rad/s²]
    u2:                (N, 6, 3) current second universal-joint axis u2'
    joint_rates:       (N, 6, 3) θ̇1 [m/s], θ̇2, θ̇3 [rad/s]
    joint_accels:      (N, 6, 3) θ̈1 [m/s²], θ̈2, θ̈3 [rad/s²]
    joint_point_accel: (N, 6, 3) a_A, acceleration of each spherical joint centre

    chains:            the same motion chain-major, (6, N) per component
                       (:class:`ChainMotion`, ω and α in the rod frame)

    The (N, 6, 3) arrays are built on first use from ``chains``, which
    :mod:`control.dynamics` reads directly.
    """

    qd: Array
    qdd: Array
    chains: ChainMotion

    @cached_property
    def rod_dir(self) -> Array:
        return _stack(self.chains.d)

    @cached_property
    def rod_dot(self) -> Array:
        return _stack(self.chains.rod_dot)

    @cached_property
    def rod_ddot(self) -> Array:
        aA = self.chains.point_accel
        return _stack((aA[0] - self.chains.qdd, aA[1], aA[2]))

    @cached_property
    def rod_omega(self) -> Array:
        return _stack(self._to_base(self.chains.omega))

    @cached_property
    def rod_alpha(self) -> Array:
        return _stack(self._to_base(self.chains.alpha))

    @cached_property
    def u2(self) -> Array:
        return _stack(self.chains.e1)

    @cached_property
    def joint_rates(self) -> Array:
        ch = self.chains
        w1, w2, _ = ch.omega
        return _stack((ch.qd, w2 / ch.sin, w1))

    @cached_property
    def joint_accels(self) -> Array:
        ch = self.chains
        a1, a2, a3 = ch.alpha
        return _stack((ch.qdd, ch.sin * a2 + ch.cos * a3, a1))

    @cached_property
    def joint_point_accel(self) -> Array:
        return _stack(self.chains.point_accel)

    def _to_base(self, x: Vec3) -> Vec3:
        """Base-frame components of rod-frame ``x``."""
        e1, e2, d = self.chains.e1, self.chains.e2, self.chains.d
        return (
            x[0] * e1[0] + x[1] * e2[0] + x[2] * d[0],
            x[0] * e1[1] + x[1] * e2[1] + x[2] * d[1],
            x[0] * e1[2] + x[1] * e2[2] + x[2] * d[2],
        )


def chain_rates(robot: Robot, ik: IKResult, twist: ArrayLike, accel: ArrayLike) -> ChainRates:
    """Slider, rod and universal-joint rates of N samples (see the module docstring).

    Parameters
    ----------
    ik : inverse kinematics of the N poses
    twist : (N, 6) platform twist [v; ω] [m/s, rad/s], base frame
    accel : (N, 6) its time derivative [v̇; ω̇] [m/s², rad/s²]
    """
    tw, ac = checked_motion(ik, twist, accel)
    n = len(tw)
    J = ik.jacobian
    out = _empty_motion(n)
    for s in blocks(n):
        R9 = rotation_rows(ik, s)
        Xv, Xa = motion_maps(R9, np.ascontiguousarray(tw[s].T), np.ascontiguousarray(ac[s].T))
        jy, jz = np.ascontiguousarray(J[s, :, 1].T), np.ascontiguousarray(J[s, :, 2].T)
        out.put(s, chain_motion(robot, R9, Xv, Xa, jy, jz, rod_x_rows(ik, s)))
    return ChainRates(
        qd=np.ascontiguousarray(out.qd.T), qdd=np.ascontiguousarray(out.qdd.T), chains=out
    )
