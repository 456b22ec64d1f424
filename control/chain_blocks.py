"""Chain-major blocks: the array layout and arithmetic the rate and dynamics kernels share.

The kernels of :mod:`control.rates` and :mod:`control.dynamics` evaluate the same few
per-chain formulas for N samples. Their interfaces take and give arrays with the batch
axis first ((N, 6), (N, 6, 3)); inside, they work *chain-major*: every per-chain quantity
is a (6, B) array, one row per chain with the B samples of a block along the contiguous
last axis, and a 3-vector is a triple of such arrays (:data:`Vec3`). Per-chain constants
are then rows tiled to the block's length (:func:`chain_tile`), numpy takes its fast path
for equal contiguous shapes, and a block's temporaries stay in cache.

This module holds what that layout needs and nothing of the formulas themselves: the
split of N samples into blocks (:func:`blocks`), the tiles, vector arithmetic on
component triples (:func:`dot`, :func:`cross`, :func:`sum_of_products`), and the inverse
kinematics read out as chain-major rows (:func:`rotation_rows`, :func:`jacobian_rows`,
:func:`rod_x_rows`). Units are whatever the operands carry (SI throughout the package).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from control.kinematics import IKResult

Array = NDArray[np.float64]
#: A 3-vector per chain and sample as its x, y, z components, each (6, B) (or (B,) for a
#: per-sample vector such as the platform's angular velocity).
Vec3 = tuple[Array, Array, Array]

#: Samples per block. The kernels are memory-bound (a few hundred elementwise passes over
#: (6, B) arrays): blocks keep the temporaries in cache, as in the inverse kinematics, and
#: must be long enough that numpy's ~1 µs per call stays small; 1000–2000 samples measured
#: fastest (10,000 samples run as five blocks of 2000).
BLOCK = 2048


def blocks(n: int) -> list[slice]:
    """Slices of ``range(n)`` into blocks of about :data:`BLOCK` samples (see
    :func:`blocks_of`)."""
    return blocks_of(n, BLOCK)


def blocks_of(n: int, block: int) -> list[slice]:
    """Slices of ``range(n)`` into blocks of at most ``block`` samples.

    All blocks have one length but the last (shorter by less than the number of blocks),
    so that the constants tiled to a block's length (:func:`chain_tile`) serve all of them.
    Returns no slice for n = 0.
    """
    if n == 0:
        return []
    size = -(-n // -(-n // block))
    return [slice(s, s + size) for s in range(0, n, size)]


def chain_tile(v: ArrayLike, b: int) -> Array:
    """Per-chain values (6,) as a contiguous (6, b) tile: row i is v_i, b times.

    A (6, 1) column would broadcast, and numpy's broadcasting ufunc path costs about as
    much per call (~1.5 µs) as the arithmetic of a (6, 1000) block; a tile of the block's
    own shape takes the fast path for equal, contiguous shapes.
    """
    return np.repeat(np.asarray(v, dtype=float).reshape(6, 1), b, axis=1)


# The arithmetic below accumulates in place: updating a temporary that was just computed
# (still in cache) is cheaper than an operation with a fresh (6, B) result (a three-term
# dot product ~30 % faster at B = 2000), and numpy elides temporaries itself only for
# arrays over 256 KiB.


def sum_of_products(*terms: tuple[Array, Array], plus: Array | None = None) -> Array:
    """Σ_k a_k b_k (+ ``plus``), elementwise, accumulated in place.

    Parameters
    ----------
    *terms : at least one pair (a_k, b_k) of arrays that broadcast to one shape, typically
        (6, B)
    plus : an array of that shape added last, or None

    Returns
    -------
    A new array of that shape (the first product, the rest added into it, in order).
    """
    (a, b), *rest = terms
    t = a * b
    for a, b in rest:
        t += a * b
    if plus is not None:
        t += plus
    return t


def cross(a: Vec3, b: Vec3) -> Vec3:
    """a × b = (a_y b_z − a_z b_y, a_z b_x − a_x b_z, a_x b_y − a_y b_x) per element.

    Cheaper than ``np.cross`` on (..., 3) arrays: three components, each two products.
    """
    ax, ay, az = a
    bx, by, bz = b
    x = ay * bz
    x -= az * by
    y = az * bx
    y -= ax * bz
    z = ax * by
    z -= ay * bx
    return (x, y, z)


def dot(a: Vec3, b: Vec3) -> Array:
    """a · b = a_x b_x + a_y b_y + a_z b_z per element."""
    t = a[0] * b[0]
    t += a[1] * b[1]
    t += a[2] * b[2]
    return t


def components(x: Array) -> Vec3:
    """The three rows x[0], x[1], x[2] of a (3, ...) array, as a :data:`Vec3` (views)."""
    return (x[0], x[1], x[2])


def rotation_rows(ik: IKResult, s: slice) -> Array:
    """The platform rotations R of samples ``s`` as (9, B) rows of vec(R) (row-major):
    row 3 j + k is R_jk."""
    return np.ascontiguousarray(ik.rotation[s].reshape(-1, 9).T)


def jacobian_rows(ik: IKResult, s: slice) -> Array:
    """The Jacobian J (B, 6, 6) of samples ``s`` as (6, 6, B) rows of Jᵀ: [k, i] = J_ik.

    Row i of J is [n'_iᵀ, (r_i × n'_i)ᵀ] with n'_i = n_i / n_ix (paper eq. 13), so row [0]
    of the result is all ones and [1], [2] are the chains' n_y / n_x and n_z / n_x.
    """
    return np.ascontiguousarray(ik.jacobian[s].transpose(2, 1, 0))


def rod_x_rows(ik: IKResult, s: slice) -> Array:
    """The rod vectors' x components n_x [m] of samples ``s`` as (6, B) rows.

    With :func:`jacobian_rows` they give the whole rod vector n = n_x (1, J_i1, J_i2)
    without building the (N, 6, 3) :attr:`~control.kinematics.IKResult.rods`.
    """
    return np.ascontiguousarray(ik.rod_x[s].T)
