"""The speed profile s(t) along a fixed path: toppra, then a jerk-limited SQP with OSQP.

1. **toppra** (:mod:`planner.toppra_profile`): the time-optimal s(t) without jerk limits;
   its profile, smoothed, is the first reference of step 2.
2. **Piecewise-jerk SQP** (Baidu Apollo's piecewise-jerk speed optimizer, after Zhang et
   al., *Optimal Trajectory Generation for Autonomous Vehicles Under Centripetal
   Acceleration Constraints for In-lane Driving Scenarios*, ITSC 2019, convexified
   sequentially as in Lee, Bylard, Sun, Sentis, arXiv 2404.07889). In normalized time
   τ = t/T on τ_k = k/K the variables are s_k, σ_k = ds/dτ, α_k = d²s/dτ², with d³s/dτ³
   constant on each interval, and the duration T: the integration is exactly linear and
   independent of T, and ṡ = σ/T, s̈ = α/T², s⃛ = α'/T³. Every limited quantity y obeys
   ÿ = y' s̈ + y'' ṡ² and y⃛ = y' s⃛ + 3 y'' ṡ s̈ + y''' ṡ³ (see :mod:`planner.path`). Each
   constraint, written in physical units, is linearized at the reference in (s, σ, α, T),
   its path coefficients and their path derivatives taken at the reference's s (the
   profile's points move along the path from one QP to the next, and the coefficients
   with them) and a norm |w| ≤ B as ŵ_ref · w ∈ [−B, B]; all of it is exact at the
   reference, so a fixed point meets the true constraints at its points. Speeds are
   exactly linear: σ ≤ cap·T. The objective
   minimizes T plus a proximal term on the shape; a trust region accepts or rejects the
   steps (:func:`_sqp`). The proximal weight on T caps a QP's step down in T; after a good
   step as far as that cap it halves (to ``_W_PROX_T``/8), so a duration far from where the
   constraints hold it comes down in a few QPs, and any other step restores it. Only the
   point rows near their bound are in the QP (above ``_KEEP`` of it at some reference:
   they stay in once in, and the candidate is checked at every point), so ADMM works on
   the rows where limits bind; a new sparsity carries the duals of the rows it keeps.
   Every iterate also gives a feasible profile at once: its own
   shape, slowed by the time scaling that makes its true constraints hold at the points
   (:func:`_fitted`). The SQP stops on the optimality gap: toppra's time-optimal
   duration T* without jerk limits is a lower bound, so a fitted duration T_f within
   ``_CLOSE`` of it leaves nothing worth a QP, and otherwise the SQP goes on while its
   steps take at least ``_KAPPA`` of the gap T_f − T* off T_f (each step costs a QP: an
   easy path stops after a few, a hard one works for as long as it gains), with more
   patience while T_f is over the planner's target ``_TARGET`` past T*. It stops before
   a QP whose own model promises less than that (what slowing the iterate to fit costs,
   plus its last step in T), and after ``_STALL_QPS`` times the patience of QPs, rejected
   ones too, that gained too little. It also stops at its fixed point, whichever comes
   first. The
   constraints hold at the nodes, the interval midpoints and where the profile crosses a
   knot of the spline (x''' jumps there); the jerk, one-sided at a node, at both ends of
   every interval as well, and from both sides of a knot. A crossing's rows are
   linearized at the knot, whose time moves with the profile (δτ = −δs/σ); a node carried
   across a knot meets the other side's x''', which the linearization cannot see, so a
   step rejected for it is retried with every crossing held in its interval.
3. The duration is rounded up to a multiple of the sampling period (a slowing
   time-scaling keeps every limit; :meth:`SpeedProfile.slowed` is the same scaling for
   an overshoot the samples find between the QP's points), and the jerk sequence is
   integrated exactly from
   rest, corrected by the minimum-norm change that lands exactly at rest at s = S (a 3×3
   solve), so the boundary conditions hold to rounding whatever OSQP's tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray

from control.errors import PlanningFailedError
from planner import fused
from planner.toppra_profile import PathDerivatives, TermsAt, ToppraProfile, speed_cap

Array = NDArray[np.float64]
Index = NDArray[np.intp]
Mask = NDArray[np.bool_]

_KEEP = 0.6  # a slider channel (everywhere) or a point row below this share of its bound: out
_MARGIN = 2e-3  # every bound is planned this much inside, for OSQP and between the points
_PER_RAMP = 3  # QP intervals per ramp time (the platform's acceleration over its jerk)
_NODES = (24, 400)  # fewest and most QP intervals
_EPS_QP = 6e-4  # OSQP's tolerance (the rows are in units of their bound)
_CROSS_GAP = 2.0  # a knot crossing keeps this many OSQP tolerances from its interval's ends
_MAX_ADMM = 1000  # per warm solve; four times that for a cold one
_RHO = 0.1  # OSQP's first step size (adaptive after); fewer ADMM iterations here than 1.0
_INEXACT = ("maximum iterations reached", "solved inaccurate")
_W_SPEED = 0.1  # weight of σ against α in the proximal term
_W_PROX = 10.0  # proximal weight on the shape (α, σ), against 1 on T
_W_PROX_T = 100.0  # proximal weight on T: small steps in T keep ADMM's work small
_T_TRUST = 0.05  # largest relative decrease of T in one SQP step
_MAX_SQP = 30
_TOL_SQP = 2e-3  # the shape has settled when no node moves more than 10 × this (of S, Σ)
_TOL_T = 2e-4  # the duration has settled when it moves less than this (relative)
_STALL = 1.01  # a settled SQP is accepted up to this ratio (the sampled check decides)
_REJECT = 0.02  # a step whose worst constraint grows by more is rejected
_MIN_TRUST = 1e-3
_PIN_TRUST = 1.0  # the trust region's scaling on a first rejection (the crossings pinned)
_STRETCH = 1.1  # slowing of a reference the QP finds no feasible neighbour of
_MAX_STRETCH = 10
_NEAR = 5e-3  # an iterate this close to fitting (relative) may end the SQP
_CLOSE = 0.03  # a fitted duration this close to toppra's (relative) ends it at once
_KAPPA = 0.05  # else each step must take this share of the gap to toppra's off it ...
_PATIENCE = (1, 3)  # ... over this many steps, within the target and over it
_STALL_QPS = 3  # ... or over this many times as many QPs, rejected ones too
_TARGET = 0.2  # the durations the planner is held to: at most this over toppra's


def planning_factors(b: dict[str, float]) -> dict[str, float]:
    """The share of each limit the QP plans to: _MARGIN inside for OSQP's tolerance and the
    samples between its points, 1.5 times that for the jerks, which overshoot most and cost
    least (a duration scales as J^(-1/3), A^(-1/2), V^(-1))."""
    return {k: 1.0 - (1.5 if k.endswith("jerk") else 1) * _MARGIN for k in b}


def tighten(f: dict[str, float], overshoot: dict[str, float]) -> None:
    """Plan each named limit inside by its measured overshoot ratio (and the margin)."""
    for name, ratio in overshoot.items():
        f[name] *= (1.0 - _MARGIN) / ratio


#: How each kind of limit scales with a time scaling s(λt): speeds as λ, accelerations as
#: λ², jerks as λ³ (forces have a static part that does not: they have no entry).
_ORDER = {"velocity": 1, "acceleration": 2, "jerk": 3}


def slowing(overshoot: dict[str, float]) -> float | None:
    """The time-scaling factor λ < 1 that brings every named limit its measured overshoot
    ratio (and the margin) back inside, or None where one is a force."""
    lam = 1.0
    for name, ratio in overshoot.items():
        order = _ORDER.get(name.rsplit("_", 1)[-1])
        if order is None:
            return None
        lam = min(lam, ((1.0 - _MARGIN) / ratio) ** (1.0 / order))
    return lam


# ---- 2. the jerk-limited profile -----------------------------------------------------


@dataclass(frozen=True, eq=False)
class SpeedProfile:
    """s(t) with piecewise-constant jerk on t_k = k h, k = 0..K, from rest to rest at S."""

    h: float
    jerk: Array  # (K,)
    s: Array  # (K + 1,) nodes
    sd: Array
    sdd: Array

    @property
    def duration(self) -> float:
        return self.h * len(self.jerk)

    @classmethod
    def from_jerk(cls, h: float, jerk: Array, length: float) -> SpeedProfile:
        """Integrate ``jerk`` from rest, corrected by the minimum-norm change of the jerks
        that ends exactly at rest at ``length`` (x_K = Σ Φ^(K−1−k) Γ j_k is linear in j)."""
        K = len(jerk)
        n = (K - 1 - np.arange(K)) * h
        M = np.stack([h**3 / 6 + n * h**2 / 2 + n**2 * h / 2, h**2 / 2 + n * h, np.full(K, h)])
        r = np.array([length, 0.0, 0.0]) - M @ jerk
        j = jerk + M.T @ np.linalg.solve(M @ M.T, r)
        sdd = np.concatenate([[0.0], np.cumsum(h * j)])
        sd = np.concatenate([[0.0], np.cumsum(h * sdd[:-1] + h**2 / 2 * j)])
        s = np.concatenate([[0.0], np.cumsum(h * sd[:-1] + h**2 / 2 * sdd[:-1] + h**3 / 6 * j)])
        return cls(h, j, s, sd, sdd)

    def slowed(self, lam: float, dt: float) -> SpeedProfile:
        """The time scaling s(λ' t), λ' ≤ ``lam`` the nearest that keeps the duration a
        multiple of ``dt``: the same nodes, ṡ × λ', s̈ × λ'², s⃛ × λ'³, exactly from rest
        to rest (every speed, acceleration and jerk along the path scales alike)."""
        T = float(np.ceil(self.duration / lam / dt - 1e-9)) * dt
        k = self.duration / T
        return SpeedProfile(
            T / len(self.jerk), self.jerk * k**3, self.s, self.sd * k, self.sdd * k**2
        )

    def times_at(self, targets: Array) -> Array:
        """Times at which s(t) reaches each of the path positions ``targets`` (exactly 0 and
        the duration at the ends)."""
        t = _crossings((self.s, self.sd, self.sdd), self.h, np.asarray(targets, dtype=float))
        t[targets <= 0.0] = 0.0
        t[targets >= self.s[-1]] = self.duration
        return t

    def nodes_at(self, t: Array) -> tuple[Array, Array, Array]:
        """s, ṡ, s̈ at times t (a reference for another grid)."""
        s, sd, sdd, _ = self.sample(np.clip(t, 0.0, self.duration))
        return s, sd, sdd

    def sample(self, t: Array) -> tuple[Array, Array, Array, Array]:
        """s, ṡ, s̈, s⃛ at times t ∈ [0, duration], exactly (piecewise cubic)."""
        k = np.clip((t / self.h).astype(int), 0, len(self.jerk) - 1)
        tau = t - k * self.h
        j = self.jerk[k]
        s = self.s[k] + tau * (self.sd[k] + tau * (self.sdd[k] / 2 + tau * j / 6))
        sd = self.sd[k] + tau * (self.sdd[k] + tau * j / 2)
        sdd = self.sdd[k] + tau * j
        return s, sd, sdd, np.where(t >= self.duration, 0.0, j)


def _unit(v: Array, *fallbacks: Array) -> Array:
    """Unit vectors of v (M, 3); where v vanishes, of the first fallback that does not."""
    out = v.copy()
    for f in fallbacks:
        small = np.linalg.norm(out, axis=1) < 1e-12 * (1 + np.linalg.norm(f, axis=1))
        out[small] = f[small]
    n = np.linalg.norm(out, axis=1, keepdims=True)
    res: Array = np.where(n > 0, out / np.where(n > 0, n, 1.0), 0.0)
    return res


def _projections(
    y1: Array, y2: Array, y3: Array, y4: Array, c1: Array, c2: Array, c3: Array
) -> tuple[Array, Array, Array, Array]:
    """e · y1, e · y2, e · y3, e · y4 (M, 1) with e the unit vector of w = c1 y1 + c2 y2 +
    c3 y3 (y (M, 3), c (M,)): a norm bound |w| ≤ B linearized at the reference as
    e · w ≤ B; y4 is the path derivative of y3 (so e · y2, e · y3, e · y4 are those of the
    projections, e held)."""
    if fused.available():  # the same, compiled
        return fused.projected(y1, y2, y3, y4, c1, c2, c3)
    e = _unit(c1[:, None] * y1 + c2[:, None] * y2 + c3[:, None] * y3, y1, y2)
    return _dot(e, y1), _dot(e, y2), _dot(e, y3), _dot(e, y4)


def _dot(e: Array, y: Array) -> Array:
    out: Array = np.sum(e * y, axis=1, keepdims=True)
    return out


@dataclass(frozen=True, eq=False)
class _Points:
    """Where constraints are evaluated: inside interval k at offset τ ∈ [0, h]. There
    ṡ = ṡ_k + α s̈_k + β s̈_k+1, s̈ = (1 − τ/h) s̈_k + (τ/h) s̈_k+1 and s⃛ = (s̈_k+1 − s̈_k)/h
    (α = τ − τ²/2h, β = τ²/2h): linear in three variables, whatever τ."""

    k: Index
    tau: Array
    v: Array  # the reference's ṡ, s̈, s⃛ and s at the points
    a: Array
    j: Array
    s: Array

    @classmethod
    def of(cls, k: Index, tau: Array, nodes: tuple[Array, Array, Array], h: float) -> _Points:
        s, v, a = nodes
        j = np.diff(a)[k] / h
        return cls(
            k, tau,
            v[k] + a[k] * tau + j * tau**2 / 2,
            a[k] + j * tau,
            j,
            s[k] + tau * (v[k] + tau * (a[k] / 2 + tau * j / 6)),
        )  # fmt: skip


@dataclass(frozen=True, eq=False)
class _Linearized:
    """Every constraint at the reference, linearized (module docstring): speed caps on ṡ,
    acceleration-type rows y1 s̈ + y2 ṡ² + y0 and jerk-type rows y1 s⃛ + 3 y2 ṡ s̈ + y3 ṡ³,
    each at its points, in units of its bound."""

    cap_pts: _Points
    cap: Array  # (P,)
    acc_pts: _Points
    acc: tuple[Array, Array, Array]  # (P, 14) each, already divided by the bound
    jerk_pts: _Points
    jerk: tuple[Array, Array, Array]  # (Q, 8)
    dacc: tuple[Array, Array, Array]  # d/ds of acc; zero at the knots, whose s is fixed
    djerk: tuple[Array, Array, Array]  # d/ds of jerk, likewise
    crossed: Index  # (W − 2,) the interval in which the reference crosses each inner knot
    knots: Array  # (W − 2,) the inner knots

    def ratios(self, T: float) -> tuple[float, Array, Array]:
        """Speed, acceleration-channel and jerk-channel ratios of the reference itself, its
        points' states being per unit of normalized time τ = t/T (see :class:`TimeQP`)."""
        pa, pj = self.acc_pts, self.jerk_pts
        y1, y2, y0 = self.acc
        value = np.abs((y1 * pa.a[:, None] + y2 * (pa.v**2)[:, None]) / T**2 + y0)
        ra = (value / np.maximum(1.0, np.abs(y0))).max(axis=0)  # as in the QP's rows
        z1, z2, z3 = self.jerk
        v, a = pj.v[:, None], pj.a[:, None]
        rj = (np.abs(z1 * pj.j[:, None] + 3 * z2 * v * a + z3 * v**3) / T**3).max(axis=0)
        return float(np.max(self.cap_pts.v / (self.cap * T))), ra, rj


def _linearize(
    terms_at: TermsAt,
    nodes: tuple[Array, Array, Array],
    h: float,
    knots: Array,
    b: dict[str, float],
    f: dict[str, float],
) -> _Linearized:
    """The constraints at the reference ``nodes``: speeds and accelerations at the nodes and
    the interval midpoints, jerks at both ends and the middle of every interval (it is
    one-sided at a node), and all of them where the reference crosses a knot, from both
    sides for the jerk, since x''' of the spline jumps there."""
    K = len(nodes[0]) - 1
    k = np.arange(K)
    kn = np.concatenate([k, [K - 1]])
    tn = np.concatenate([np.zeros(K), [h]])
    tc = _crossings(nodes, h, knots[1:-1])
    kc = np.minimum((tc / h).astype(np.int64), K - 1)
    oc = tc - kc * h
    eps = 1e-9 * knots[-1]

    def pts(kk: Index, tt: Array) -> _Points:
        return _Points.of(kk, tt, nodes, h)

    cap_pts = pts(np.concatenate([kn, k, kc]), np.concatenate([tn, np.full(K, h / 2), oc]))
    acc_pts = pts(np.concatenate([kn, k, kc]), np.concatenate([tn, np.full(K, h / 2), oc]))
    jerk_pts = pts(
        np.concatenate([k, k, k, kc, kc]),
        np.concatenate([np.zeros(K), np.full(K, h / 2), np.full(K, h), oc, oc]),
    )
    nc, nj = len(kc), 3 * K
    # Path derivatives of the jerk points: at the knots, just before and just after.
    s_jerk = jerk_pts.s.copy()
    s_jerk[nj : nj + nc] = knots[1:-1] - eps
    s_jerk[nj + nc :] = knots[1:-1] + eps
    s_acc = acc_pts.s.copy()
    s_acc[2 * K + 1 :] = knots[1:-1]
    d_all = terms_at(np.concatenate([cap_pts.s, s_acc, s_jerk]))
    n1, n2 = len(cap_pts.s), len(cap_pts.s) + len(s_acc)

    def part(lo: int, hi: int) -> PathDerivatives:
        return PathDerivatives(*(getattr(d_all, fld)[lo:hi] for fld in _FIELDS))

    dc, da, dj = part(0, n1), part(n1, n2), part(n2, len(d_all.q1))
    caps = {
        k_: b[k_] * f[k_]
        for k_ in ("slider_velocity", "platform_velocity", "platform_angular_velocity")
    }
    cap = speed_cap(dc, caps)

    v, a = acc_pts.v, acc_pts.a
    none = np.zeros_like(v)
    ep1, ep2, ep3, _ = _projections(da.p1, da.p2, da.p3, da.p3, a, v**2, none)
    ew1, ew2, ew3, _ = _projections(da.w1, da.w2, da.w3, da.w3, a, v**2, none)
    ab = np.array(
        [b["slider_acceleration"] * f["slider_acceleration"]] * 6
        + [b["slider_force"] * f["slider_force"]] * 6
        + [b["platform_acceleration"] * f["platform_acceleration"],
           b["platform_angular_acceleration"] * f["platform_angular_acceleration"]]
    )  # fmt: skip
    zero2 = np.zeros((len(v), 2))
    acc = (
        np.concatenate([da.q1, da.fu, ep1, ew1], axis=1) / ab,
        np.concatenate([da.q2, da.fx, ep2, ew2], axis=1) / ab,
        np.concatenate([np.zeros_like(da.q1), da.f0, zero2], axis=1) / ab,
    )
    # Their path derivatives: q1' = q2, q2' = q3, p1' = p2, …, and the table's slopes.
    assert da.dfu is not None and da.dfx is not None and da.df0 is not None
    assert dj.q4 is not None and dj.w4 is not None
    moves = (np.arange(len(v)) < 2 * K + 1)[:, None]  # not the knots
    dacc = (
        moves * np.concatenate([da.q2, da.dfu, ep2, ew2], axis=1) / ab,
        moves * np.concatenate([da.q3, da.dfx, ep3, ew3], axis=1) / ab,
        moves * np.concatenate([np.zeros_like(da.q1), da.df0, zero2], axis=1) / ab,
    )
    v, a, j = jerk_pts.v, jerk_pts.a, jerk_pts.j
    gp1, gp2, gp3, _ = _projections(dj.p1, dj.p2, dj.p3, dj.p3, j, 3 * v * a, v**3)
    gw1, gw2, gw3, gw4 = _projections(dj.w1, dj.w2, dj.w3, dj.w4, j, 3 * v * a, v**3)
    jb = np.array(
        [b["slider_jerk"] * f["slider_jerk"]] * 6
        + [b["platform_jerk"] * f["platform_jerk"],
           b["platform_angular_jerk"] * f["platform_angular_jerk"]]
    )  # fmt: skip
    jerk = (
        np.concatenate([dj.q1, gp1, gw1], axis=1) / jb,
        np.concatenate([dj.q2, gp2, gw2], axis=1) / jb,
        np.concatenate([dj.q3, gp3, gw3], axis=1) / jb,
    )
    moves = (np.arange(len(v)) < nj)[:, None]
    djerk = (
        moves * np.concatenate([dj.q2, gp2, gw2], axis=1) / jb,
        moves * np.concatenate([dj.q3, gp3, gw3], axis=1) / jb,
        # The position's fourth path derivative vanishes on the cubic spline.
        moves * np.concatenate([dj.q4, np.zeros_like(gp3), gw4], axis=1) / jb,
    )
    return _Linearized(cap_pts, cap, acc_pts, acc, jerk_pts, jerk, dacc, djerk, kc, knots[1:-1])


_FIELDS = (
    "q1", "q2", "q3", "fu", "fx", "f0", "p1", "p2", "p3", "w1", "w2", "w3",
    "q4", "dfu", "dfx", "df0", "w4",
)  # fmt: skip


def _crossings(nodes: tuple[Array, Array, Array], h: float, targets: Array) -> Array:
    """Times at which the piecewise-cubic s(t) of ``nodes`` reaches each target (bisection
    on the monotone cubic of its interval, then Newton)."""
    s, v, a = nodes
    K = len(s) - 1
    if targets.size == 0:
        return np.zeros(0)
    if fused.available():  # the same, compiled
        return fused.crossings(nodes, h, targets)
    k = np.clip(np.searchsorted(s, targets, side="left") - 1, 0, K - 1)
    j = np.diff(a)[k] / h

    def at(tau: Array) -> tuple[Array, Array]:
        return (
            s[k] + tau * (v[k] + tau * (a[k] / 2 + tau * j / 6)),
            v[k] + tau * (a[k] + tau * j / 2),
        )

    lo, hi = np.zeros_like(targets), np.full_like(targets, h)
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        below = at(mid)[0] < targets
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    tau = 0.5 * (lo + hi)
    for _ in range(2):
        sv, vv = at(tau)
        tau = np.clip(
            np.where(vv > 0, tau - (sv - targets) / np.where(vv > 0, vv, 1.0), tau), 0.0, h
        )
    out: Array = k * h + tau
    return out


def _lexcsc(rows: Index, cols: Index, shape: tuple[int, int]) -> tuple[Index, sp.csc_matrix]:
    """CSC pattern of unique (row, col) entries and the permutation from entry order to it,
    so that the numeric values can be refreshed in place (OSQP ``update(Ax=...)``)."""
    perm = np.lexsort((rows, cols))
    indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=shape[1]))])
    A = sp.csc_matrix((np.zeros(len(rows)), rows[perm], indptr), shape=shape)
    return perm, A


class TimeQP:
    """The piecewise-jerk QP in normalized time τ = t/T ∈ [0, 1], with the duration T a
    variable (module docstring, step 2).

    Variables s_k, σ_k = ds/dτ, α_k = d²s/dτ² at τ_k = k/K (scaled by S, Σ, A) and T:
    the integration is linear and independent of T, and ṡ = σ/T, s̈ = α/T², s⃛ = α'/T³, so
    every row, written in physical units, is linearized in (σ, α, T) at the reference. The
    objective is w_T T plus the distance to the reference in α (and a little σ, T): a
    time-scaling costs nothing in it, and ADMM converges on such a proximal problem in tens
    to hundreds of iterations, where weights on s or an objective in time alone (an LP)
    take it thousands. The six boundary values (rest at s = 0 and s = S) are constants,
    not variables, which removes degenerate rows. The OSQP workspace is reused with
    ``update`` (warm in x and y) while the rows' sparsity stays.
    """

    def __init__(self, K: int, length: float, sscale: float, ascale: float, tscale: float) -> None:
        self.K, self.S, self.V, self.Acc, self.Tsc = K, length, sscale, ascale, tscale
        K1 = K + 1
        self.n = 3 * K1 + 1
        self.fixed = np.zeros(self.n, dtype=bool)
        self.fixed[[0, K, K1, 2 * K1 - 1, 2 * K1, 3 * K1 - 1]] = True
        self.x_fixed = np.zeros(self.n)
        self.x_fixed[K] = 1.0  # s = S at the end (scaled)
        self.colmap = np.cumsum(~self.fixed) - 1
        self.active_a = np.zeros(14, dtype=bool)
        self.active_j = np.zeros(8, dtype=bool)
        # The point rows in the QP, per channel: a row below _KEEP of its bound at the
        # reference is left out until it reaches that (the candidate is checked at every
        # point, and the sampled check has the last word); once in, it stays in.
        self.rows_cap: Mask | None = None
        self.rows_acc: Mask | None = None
        self.rows_jerk: Mask | None = None
        self.pinned = False  # whether the knot crossings keep their intervals
        # The proximal weight on T: the largest step down in T one QP takes is Tsc / w_T.
        self.w_T = _W_PROX_T
        self._w_T_set = _W_PROX_T  # the weight the workspace has
        self._key: bytes | None = None
        self._solver: osqp.OSQP | None = None
        self._kept: Index = np.zeros(0, dtype=np.intp)
        self._row_ids: Index = np.zeros(0, dtype=np.intp)
        self._y: Array | None = None
        self._rho = _RHO
        self.iterations = self.setups = self.solves = 0

    def _point_rows(
        self, p: _Points, c_s: Array, c_v: Array, c_a: Array, c_j: Array, c_t: Array
    ) -> tuple[Index, Array]:
        """Columns and values of rows c_s s(p) + c_v σ(p) + c_a α(p) + c_j α'(p) + c_t T, c
        per row (``len(c) = n × len(p.k)``: n channels at every point); s(p) = s_k + τ σ_k
        + (τ²/2 − τ³/6Δ) α_k + (τ³/6Δ) α_k+1."""
        K1, d = self.K + 1, 1.0 / self.K
        tau = p.tau
        al, be, w = tau - tau**2 / (2 * d), tau**2 / (2 * d), tau / d
        ga, gb = tau**2 / 2 - tau**3 / (6 * d), tau**3 / (6 * d)
        n = len(c_v) // len(p.k)
        tau, al, be, w, ga, gb = (np.tile(x, n) for x in (tau, al, be, w, ga, gb))
        kk = np.tile(p.k, n)
        cols: Index = np.stack(
            [kk, K1 + kk, 2 * K1 + kk, 2 * K1 + kk + 1, np.full_like(kk, 3 * K1)], 1
        )
        vals = np.stack([
            c_s * self.S,
            (c_v + c_s * tau) * self.V,
            (c_v * al + c_a * (1 - w) - c_j / d + c_s * ga) * self.Acc,
            (c_v * be + c_a * w + c_j / d + c_s * gb) * self.Acc,
            c_t * self.Tsc,
        ], 1)  # fmt: skip
        return cols.ravel(), vals.ravel()

    def solve(
        self,
        lin: _Linearized,
        ref: tuple[Array, Array, Array],
        T_r: float,
        trust: tuple[float, float, float, float],
    ) -> tuple[str, tuple[Array, Array, Array], float]:
        """One QP linearized as ``lin`` at ``ref`` = (s, σ, α) nodes and duration ``T_r``,
        within ``trust`` = (Δs/S, Δσ/Σ, ΔT down, ΔT up relative); returns the status, the
        nodes and the duration."""
        K, S, V, Acc, Tsc = self.K, self.S, self.V, self.Acc, self.Tsc
        K1, d = K + 1, 1.0 / K
        s_r, v_r, a_r = ref
        k = np.arange(K)
        one = np.ones(K)
        ma, mj = np.flatnonzero(self.active_a), np.flatnonzero(self.active_j)
        cols: list[Index] = []
        vals: list[Array] = []
        lo: list[Array] = []
        hi: list[Array] = []
        per: list[tuple[int, int]] = []  # (rows, entries per row) of each block
        # Every row's number among all rows the QP could have (increasing): the duals of
        # the rows a new sparsity keeps carry over to it.
        ids: list[Index] = []
        top = [0]

        def block(
            c: Index, v: Array, lo_: Array, hi_: Array, width: int, at: Index | None = None,
            span: int = 0,
        ) -> None:  # fmt: skip
            cols.append(c)
            vals.append(v)
            lo.append(lo_)
            hi.append(hi_)
            per.append((len(lo_), width))
            ids.append(top[0] + (np.arange(len(lo_)) if at is None else at))
            top[0] += len(lo_) if at is None else span

        def rows_in(on: Mask, ratio: Array, first: int) -> Mask:
            # The rows kept: near their bound now or before, and every crossing's.
            on |= ratio > _KEEP
            on[..., first:] = True
            return on

        def point_block(
            c: Index, v: Array, lo_: Array, hi_: Array, on: Mask, chans: Index, n_ch: int
        ) -> None:
            keep = on.ravel()
            c2, v2 = c.reshape(-1, 5)[keep], v.reshape(-1, 5)[keep]
            P = on.shape[-1]
            at = (chans[:, None] * P + np.arange(P)).ravel()[keep]
            block(c2.ravel(), v2.ravel(), lo_[keep], hi_[keep], 5, at, n_ch * P)

        # Integration: s_k+1 − s_k − Δ σ_k − Δ²/3 α_k − Δ²/6 α_k+1 = 0, and σ likewise.
        block(
            np.stack([k + 1, k, K1 + k, 2 * K1 + k, 2 * K1 + k + 1], 1).ravel(),
            np.stack([one, -one, -d * V / S * one, -(d**2) * Acc / (3 * S) * one,
                      -(d**2) * Acc / (6 * S) * one], 1).ravel(),
            np.zeros(K), np.zeros(K), 5,
        )  # fmt: skip
        block(
            np.stack([K1 + k + 1, K1 + k, 2 * K1 + k, 2 * K1 + k + 1], 1).ravel(),
            np.stack([one, -one, -d * Acc / (2 * V) * one, -d * Acc / (2 * V) * one], 1).ravel(),
            np.zeros(K), np.zeros(K), 4,
        )  # fmt: skip
        # Variable bounds: on the path, σ ≥ 0, the trust region.
        ds, dv, dT_dn, dT_up = trust
        block(
            np.arange(self.n), np.ones(self.n),
            np.concatenate([np.maximum(0.0, s_r / S - ds), np.maximum(0.0, v_r / V - dv),
                            np.full(K1, -np.inf), [T_r * (1 - dT_dn) / Tsc]]),
            np.concatenate([np.minimum(1.0, s_r / S + ds), np.maximum(v_r / V + dv, dv),
                            np.full(K1, np.inf), [T_r * (1 + dT_up) / Tsc]]),
            1,
        )  # fmt: skip
        # With ``pinned``, each knot stays in the interval the reference crosses it in:
        # x''' jumps at a knot, so a node or an interval end carried across it meets the
        # other side's coefficients, which no linearization at the reference sees. The
        # nodes keep a little more than OSQP's tolerance from the knot (as far as the trust
        # region lets them move), else the solver could still tip one across. Unpinned,
        # the rows are void (the same sparsity either way) and the crossings move freely.
        kc, sk = lin.crossed, lin.knots / S
        gap = _CROSS_GAP * _EPS_QP
        free_ = np.full(len(kc), np.inf)
        below = np.maximum(sk - gap, s_r[kc] / S - ds)  # as far as the trust region lets
        above = np.minimum(sk + gap, s_r[kc + 1] / S + ds)
        block(kc, np.ones(len(kc)), -free_, below if self.pinned else free_, 1)
        block(kc + 1, np.ones(len(kc)), above if self.pinned else -free_, free_, 1)
        # Speeds: σ(p) ≤ cap T, exactly linear; σ ≥ 0 inside the intervals too.
        # Where no speed moves (a cusp of the path) the cap is unbounded: that row is void.
        cp = lin.cap_pts
        zero = np.zeros(len(cp.k))
        bounded = lin.cap < 100.0 * V / T_r
        cap = np.where(bounded, lin.cap, 0.0)
        c, v = self._point_rows(cp, zero, np.ones(len(cp.k)), zero, zero, -cap)
        if self.rows_cap is None:
            self.rows_cap = np.zeros(len(cp.k), dtype=bool)
        near = np.where(bounded, cp.v / np.maximum(cap * T_r, 1e-300), 0.0)
        on_c = rows_in(self.rows_cap, near, 2 * K + 1)
        point_block(
            c, v, np.full(len(cp.k), -np.inf), np.where(bounded, 0.0, np.inf), on_c[None],
            np.zeros(1, dtype=np.intp), 1,
        )  # fmt: skip
        mid = _Points.of(k, np.full(K, d / 2), ref, d)
        c, v = self._point_rows(mid, 0 * one, one, 0 * one, 0 * one, 0 * one)
        block(c, v, np.zeros(K), np.full(K, np.inf), 5)
        # Accelerations g = (y1 α + y2 σ²)/T² + y0 ∈ [−lim, lim], linearized at the reference
        # in (s, σ, α, T).
        pa = lin.acc_pts
        y1, y2, y0 = (x[:, ma].T.ravel() for x in lin.acc)
        e1, e2, e0 = (x[:, ma].T.ravel() for x in lin.dacc)
        sv, sa, ss = (np.tile(x, len(ma)) for x in (pa.v, pa.a, pa.s))
        g_dyn = (y1 * sa + y2 * sv**2) / T_r**2
        c_a, c_v, c_t = y1 / T_r**2, 2 * y2 * sv / T_r**2, -2 * g_dyn / T_r
        c_s = (e1 * sa + e2 * sv**2) / T_r**2 + e0
        # Where the profile crosses a knot the point stays at the knot and its time moves:
        # a change δs of the profile at the reference's time reaches the knot δτ = −δs/σ
        # earlier, and the row moves with ∂g/∂τ (σ' = α, α' constant on the interval).
        at_knot = np.tile(np.arange(len(pa.k)) >= 2 * K + 1, len(ma))
        sj = np.tile(pa.j, len(ma))
        dg = (y1 * sj + 2 * y2 * sv * sa) / T_r**2
        c_s = np.where(at_knot, -dg / np.maximum(sv, 1e-12), c_s)
        c, v = self._point_rows(pa, c_s, c_v, c_a, 0 * c_a, c_t)
        base = c_s * ss + c_a * sa + c_v * sv + c_t * T_r - g_dyn - y0
        lim = np.maximum(1.0, np.abs(y0))  # gravity alone may sit at the bound
        if self.rows_acc is None:
            self.rows_acc = np.zeros((14, len(pa.k)), dtype=bool)
        on_a = self.rows_acc[ma]
        on_a = rows_in(on_a, (np.abs(g_dyn + y0) / lim).reshape(len(ma), -1), 2 * K + 1)
        self.rows_acc[ma] = on_a
        point_block(c, v, base - lim, base + lim, on_a, ma, 14)
        # Jerks g = (y1 α' + 3 y2 σ α + y3 σ³)/T³ ∈ [−1, 1], linearized likewise.
        pj = lin.jerk_pts
        z1, z2, z3 = (x[:, mj].T.ravel() for x in lin.jerk)
        e1, e2, e3 = (x[:, mj].T.ravel() for x in lin.djerk)
        sv, sa, sj, ss = (np.tile(x, len(mj)) for x in (pj.v, pj.a, pj.j, pj.s))
        g = (z1 * sj + 3 * z2 * sv * sa + z3 * sv**3) / T_r**3
        c_j, c_a = z1 / T_r**3, 3 * z2 * sv / T_r**3
        c_v, c_t = (3 * z2 * sa + 3 * z3 * sv**2) / T_r**3, -3 * g / T_r
        c_s = (e1 * sj + 3 * e2 * sv * sa + e3 * sv**3) / T_r**3
        at_knot = np.tile(np.arange(len(pj.k)) >= 3 * K, len(mj))
        dg = (3 * z2 * (sa**2 + sv * sj) + 3 * z3 * sv**2 * sa) / T_r**3
        c_s = np.where(at_knot, -dg / np.maximum(sv, 1e-12), c_s)
        c, v = self._point_rows(pj, c_s, c_v, c_a, c_j, c_t)
        base = c_s * ss + c_j * sj + c_a * sa + c_v * sv + c_t * T_r - g
        if self.rows_jerk is None:
            self.rows_jerk = np.zeros((8, len(pj.k)), dtype=bool)
        on_j = rows_in(self.rows_jerk[mj], np.abs(g).reshape(len(mj), -1), 3 * K)
        self.rows_jerk[mj] = on_j
        point_block(c, v, base - 1.0, base + 1.0, on_j, mj, 8)

        starts = np.concatenate([[0], np.cumsum([r for r, _ in per])])
        rows = np.concatenate(
            [b0 + np.repeat(np.arange(r), w) for b0, (r, w) in zip(starts, per, strict=False)]
        )
        cols_a, vals_a = np.concatenate(cols), np.concatenate(vals)
        l_all, u_all = np.concatenate(lo), np.concatenate(hi)
        free = ~self.fixed[cols_a]
        # The positions are solved for as steps from the reference's, s_k − s_ref,k: the
        # rows' parts in s are large constants that would otherwise loosen OSQP's relative
        # tolerance on every row; σ, α and T stay absolute (warm starts carry over).
        z_full = np.concatenate([s_r / S, v_r / V, a_r / Acc, [T_r / Tsc]])
        z_s = np.where(np.arange(self.n) < K1, z_full, 0.0)
        const = np.bincount(rows, vals_a * z_s[cols_a], minlength=len(l_all))
        const += np.bincount(
            rows[~free],
            vals_a[~free] * (self.x_fixed - z_s)[cols_a[~free]],
            minlength=len(l_all),
        )
        key = b"".join(
            x.tobytes() for x in (self.active_a, self.active_j, cp.k, pa.k, pj.k, on_c, on_a, on_j)
        )
        new = key != self._key or self._solver is None
        if new:
            kept = np.unique(rows[free])
            rowmap = np.full(len(l_all), -1)
            rowmap[kept] = np.arange(len(kept))
            self._kept = kept
            self._perm, A = _lexcsc(
                rowmap[rows[free]], self.colmap[cols_a[free]], (len(kept), int((~self.fixed).sum()))
            )
        l_ = (l_all - const)[self._kept]
        u_ = (u_all - const)[self._kept]
        Ax = vals_a[free][self._perm]
        z_ref = (z_full - z_s)[~self.fixed]
        w = self._weights
        q = -w * z_ref
        q[-1] += 1.0  # minimize T
        solver = self._solver
        # A new sparsity (a knot crossing moved into the next interval, rows came near
        # their bounds) keeps the rows it had, in the same order: their last duals and the
        # step size still fit them, and the new workspace starts warm (a new row at 0).
        row_ids = np.concatenate(ids)[self._kept]
        carried = new and self._y is not None
        cold = new and not carried
        y0 = None
        if carried and self._y is not None:
            old = self._row_ids
            pos = np.minimum(np.searchsorted(old, row_ids), len(old) - 1)
            same = old[pos] == row_ids
            y0 = np.where(same, self._y[pos], 0.0)
        if new or solver is None:
            A.data = Ax
            solver = self._solver = osqp.OSQP(algebra="builtin")  # no search for others
            solver.setup(
                sp.diags(w, format="csc"), q, A, l_, u_, verbose=False, eps_abs=_EPS_QP,
                eps_rel=_EPS_QP, polishing=False, max_iter=_MAX_ADMM,
                rho=self._rho if carried else _RHO, adaptive_rho_interval=25,
                check_termination=5,
            )  # fmt: skip
            if y0 is not None:
                solver.warm_start(x=z_ref, y=y0)
            else:
                solver.warm_start(x=z_ref)
            self._key, self._row_ids = key, row_ids
            self.setups += 1
        else:
            if self.w_T != self._w_T_set:
                solver.update(q=q, l=l_, u=u_, Ax=Ax, Px=w)
            else:
                solver.update(q=q, l=l_, u=u_, Ax=Ax)
            solver.warm_start(x=z_ref)  # the positions' steps start from 0 (duals kept)
        self._w_T_set = self.w_T
        # A cold start (new rows) gets more ADMM iterations than a warm one.
        solver.update_settings(max_iter=_MAX_ADMM * (4 if cold else 1))
        res = solver.solve(raise_error=False)
        self._y, self._rho = np.asarray(res.y, dtype=float), float(res.info.rho_estimate)
        self.iterations += int(res.info.iter)
        self.solves += 1
        x = self.x_fixed.copy()
        x[~self.fixed] = np.asarray(res.x, dtype=float) + z_s[~self.fixed]
        nodes = (x[:K1] * S, x[K1 : 2 * K1] * V, x[2 * K1 : 3 * K1] * Acc)
        return str(res.info.status), nodes, float(x[-1] * Tsc)

    @property
    def _weights(self) -> Array:
        K1 = self.K + 1
        w = np.concatenate([
            np.full(K1, 1e-9), np.full(K1, _W_PROX * _W_SPEED / K1), np.full(K1, _W_PROX / K1),
            [self.w_T],
        ])  # fmt: skip
        out: Array = w[~self.fixed]
        return out


@dataclass
class QPStats:
    """What the SQP cost: OSQP iterations, QP solves and setups, SQP iterations."""

    osqp_iterations: int = 0
    solves: int = 0
    setups: int = 0
    sqp_iterations: int = 0
    statuses: list[str] = field(default_factory=list)

    def add(self, qp: TimeQP) -> None:
        self.osqp_iterations += qp.iterations
        self.solves += qp.solves
        self.setups += qp.setups


def jerk_limited(
    terms_at: TermsAt,
    top: ToppraProfile,
    knots: Array,
    b: dict[str, float],
    f: dict[str, float],
    ramp: float,
    dt: float,
    stats: QPStats,
    start: SpeedProfile | None = None,
) -> SpeedProfile:
    """The shortest jerk-limited profile (module docstring, steps 2 and 3).

    The first reference is toppra's profile with its acceleration averaged over the last
    ``ramp`` seconds (a moving-average FIR filter, Biagiotti & Melchiorri, *FIR filters for
    online trajectory planning with time- and frequency-domain specifications*, Control
    Engineering Practice 20(12), 2012: each acceleration step becomes a ramp of jerk
    step/ramp, and the motion ``ramp`` longer), or ``start``. The SQP then moves the
    shape and the duration together until it stops moving and every constraint holds at
    its points; the duration is finally rounded up to a multiple of ``dt``, a slowing
    time-scaling that keeps every limit (speeds scale by λ, accelerations and dynamic
    forces by λ², jerks by λ³, λ ≤ 1; the force stays between its static and its dynamic
    value).
    """
    length = float(knots[-1])
    T0 = top.duration + ramp if start is None else start.duration
    # The profile's features last a ramp time or longer (an acceleration can change no
    # faster): a few QP intervals per ramp resolve them, however long the motion. A
    # tightening round keeps its start's grid: resampled onto another, the start's knot
    # crossings and jerk steps would move off the balance the SQP found for them.
    K = (
        int(np.clip(np.ceil(_PER_RAMP * T0 / ramp), _NODES[0], _NODES[1]))
        if start is None
        else len(start.jerk)
    )
    tau = np.arange(K + 1) / K
    s, v, a = top.fir(tau * T0, ramp) if start is None else start.nodes_at(tau * T0)
    nodes = (s, v * T0, a * T0**2)  # per unit of τ
    qp = TimeQP(
        K, length, max(float(nodes[1].max()), 1e-9), max(float(np.abs(nodes[2]).max()), 1e-9), T0
    )
    # After a tightening the profile is nearly right: a small trust region keeps it there.
    trust: Trust = (0.2, 0.3, _T_TRUST) if start is None else (0.02, 0.03, 0.1 * _T_TRUST)
    try:
        T, nodes = _sqp(qp, terms_at, knots, b, f, nodes, T0, trust, stats, top.duration)
    finally:
        stats.add(qp)
    T_out = max(dt, float(np.ceil(T / dt - 1e-9)) * dt)
    h = T_out / K
    return SpeedProfile.from_jerk(h, np.diff(nodes[2]) / T_out**2 / h, length)


Trust = tuple[float, float, float]


def _resized(trust: Trust, k: float, largest: Trust) -> Trust:
    """The trust region scaled by k, within [_MIN_TRUST, its first size]."""
    ds, dv, dT = (min(max(k * x, _MIN_TRUST), x0) for x, x0 in zip(trust, largest, strict=True))
    return ds, dv, dT


def _worst(lin: _Linearized, T: float) -> tuple[float, Array, Array]:
    rv, ra, rj = lin.ratios(T)
    return max(rv, float(ra.max()), float(rj.max())), ra, rj


def _fitted(lin: _Linearized, T: float) -> float:
    """The shortest duration T' ≥ T at which the reference of ``lin`` keeps every
    constraint at its points when slowed to it (a time scaling of the same shape: speeds
    scale as 1/T, accelerations' dynamic part as 1/T², jerks as 1/T³; gravity stays), or
    inf where a few such steps do not get there."""
    k = 1.0
    for _ in range(6):
        rv, ra, rj = lin.ratios(T * k)
        step = max(rv, float(ra.max()) ** 0.5, float(rj.max()) ** (1.0 / 3.0))
        if step <= 1.0:
            return T * k
        k *= step * (1.0 + 1e-9)
    return float("inf")


def _sqp(
    qp: TimeQP,
    terms_at: TermsAt,
    knots: Array,
    b: dict[str, float],
    f: dict[str, float],
    nodes: tuple[Array, Array, Array],
    T: float,
    trust0: Trust,
    stats: QPStats,
    T_lb: float,
) -> tuple[float, tuple[Array, Array, Array]]:
    """Sequential QPs with a trust region (Nocedal & Wright, *Numerical Optimization*,
    §18.5): a step whose true constraints come out clearly worse than where it started is
    rejected and the region shrunk; an accepted one that overshoots shrinks it too, a good
    one lets it grow back. ``T_lb`` is toppra's duration, the lower bound the stop rule
    measures the gap to (module docstring). Returns the duration and the normalized
    nodes."""
    d = 1.0 / qp.K
    length = qp.S
    slack = 1.0 + 0.5 * _MARGIN
    lin = _linearize(terms_at, nodes, d, knots, b, f)
    worst, ra, rj = _worst(lin, T)
    trust = trust0
    best: tuple[tuple[float, float], float, tuple[Array, Array, Array]] | None = None
    settled = strikes = stretches = 0
    # The shortest iterate once slowed until it fits (_fitted), and how that went down.
    fit = (_fitted(lin, T), nodes)
    fits = [fit[0]]
    tried = [fit[0]]  # the same after every QP, rejected ones too

    def stalled() -> bool:
        # Every QP costs alike, a rejected one too: however far the SQP's own iterate is
        # from fitting, it stops once _STALL_QPS times the patience of QPs in a row took
        # less than _KAPPA of the gap off the fitted duration (that iterate is returned).
        gap = fit[0] - T_lb
        n = _STALL_QPS * (_PATIENCE[0] if fit[0] <= (1.0 + _TARGET) * T_lb else _PATIENCE[1])
        return len(tried) > n and tried[-1 - n] - tried[-1] < _KAPPA * gap

    def done() -> tuple[float, tuple[Array, Array, Array]]:
        if best is not None and best[0][0] == 0.0 and best[1] <= fit[0]:
            return best[1], best[2]
        return fit

    def keep() -> None:
        # The best iterate so far: the shortest within the limits at its points, else the
        # least violating one a hair over (the sampled check has the last word on it).
        nonlocal best
        score = (0.0 if worst <= slack else worst, T)
        if worst <= _STALL and (best is None or score < best[0]):
            best = (score, T, nodes)

    for _ in range(_MAX_SQP):
        keep()
        # A slider channel far from its bound stays out of the QP (the sampled check has
        # the last word); once in, it stays in, so the sparsity settles and OSQP is reused.
        qp.active_a |= (ra > _KEEP) | (np.arange(len(ra)) >= 12)
        qp.active_j |= (rj > _KEEP) | (np.arange(len(rj)) >= 6)
        # Room to slow down at least as much as a time-scaling needs to mend the worst
        # violation (accelerations scale as T⁻², jerks as T⁻³): the QP is never infeasible
        # for want of it, whatever the trust region has shrunk to.
        up = max(0.25 * _T_TRUST, 2.0 * (worst - 1.0) + 1e-3)
        status, cand, T_c = qp.solve(lin, nodes, T, (*trust, up))
        stats.statuses.append(status)
        stats.sqp_iterations += 1
        if status == "solved":
            strikes = 0
        elif status in _INEXACT and strikes < 2:
            strikes += 1  # ADMM ran out of iterations: its iterate may still be a better one
        elif ("infeasible" in status or status in _INEXACT) and stretches < _MAX_STRETCH:
            # No profile near the reference keeps the limits: slow the reference down (a
            # long enough one is feasible: everything but gravity shrinks with time).
            stretches += 1
            strikes = settled = 0
            T *= _STRETCH
            worst, ra, rj = _worst(lin, T)  # the nodes are per unit of τ: same shape
            trust = trust0
            continue
        else:
            raise PlanningFailedError(
                f"OSQP could not solve the jerk-limited speed QP: {status}", status=status
            )
        lin_c = _linearize(terms_at, cand, d, knots, b, f)
        worst_c, ra_c, rj_c = _worst(lin_c, T_c)
        change = max(
            float(np.abs(cand[0] - nodes[0]).max()) / length,
            float(np.abs(cand[1] - nodes[1]).max()) / qp.V,
            abs(T_c - T) / T,
        )
        if worst_c > max(worst, slack) + _REJECT and trust[0] > _MIN_TRUST:
            # Rejected: the linear model was too far off that far out. Most often a knot
            # crossing moved into the next interval (x''' jumps there, module docstring):
            # the retry keeps every crossing where it is, in a smaller region.
            trust = _resized(trust, 0.3 if qp.pinned else _PIN_TRUST, trust0)
            qp.pinned = True
            tried.append(fit[0])
            if stalled():
                keep()
                return done()
            continue
        qp.pinned = False
        dT = abs(T_c - T) / T
        # A good step down in T as far as the proximal weight lets it: the duration is
        # still far from where the constraints hold it, so the next may go twice as far
        # (a step that went worse, or not so far, restores it).
        capped = T - T_c >= 0.9 * qp.Tsc / qp.w_T
        # How much of the violation the QP promised to remove did go (it promised all).
        good = worst_c <= slack or (worst > slack and (worst - worst_c) > 0.5 * (worst - 1.0))
        bad = worst_c > 1.0 + _REJECT and not (
            worst > slack and worst - worst_c > 0.1 * (worst - 1.0)
        )
        T_prev = T
        nodes, T, lin, worst, ra, rj = cand, T_c, lin_c, worst_c, ra_c, rj_c
        T_fit = _fitted(lin, T)
        if T_fit < fit[0]:
            fit = (T_fit, nodes)
        fits.append(fit[0])
        tried.append(fit[0])
        # The optimality gap: once the SQP's own iterate nearly fits (slowing it costs less
        # than _NEAR), stop if the fitted duration is close to toppra's lower bound, or if
        # the last steps took too little of what is left to gain off it; the fitted one
        # keeps every constraint at its points.
        near = T_fit <= T * (1.0 + _NEAR)
        gap = fit[0] - T_lb
        within = fit[0] <= (1.0 + _TARGET) * T_lb
        patience = _PATIENCE[0] if within else _PATIENCE[1]
        # What the next QP could still take off, as this one's model sees it: what slowing
        # the iterate to fit costs, and the step it just took in T (at a fixed point both
        # vanish); too little of the gap is not worth that QP within the target (over it,
        # the patience rule decides).
        promise = T_fit - T + max(T_prev - T, 0.0)
        if stalled() or (
            near
            and (
                gap <= _CLOSE * T_lb
                or (within and promise < _KAPPA * gap)
                or (len(fits) > patience and fits[-1 - patience] - fits[-1] < _KAPPA * gap)
            )
        ):
            keep()
            return done()
        if bad:
            trust = _resized(trust, 0.5, trust0)
        elif good:
            trust = _resized(trust, 1.5, trust0)
        qp.w_T = max(qp.w_T / 2, _W_PROX_T / 8) if (good and capped) else _W_PROX_T
        settled = settled + 1 if dT <= _TOL_T and change < 10 * _TOL_SQP else 0
        # Converged: the duration has settled and every constraint holds at its points, or
        # is a hair over where the profile's shape keeps moving within ADMM's tolerance (the
        # sampled check decides then, and tightens that bound if need be).
        if settled >= 2 and (worst <= slack or (settled >= 3 and worst <= _STALL)):
            return T, nodes
    keep()
    if np.isfinite(fit[0]) or best is not None:  # not settled: the best iterate
        return done()
    raise PlanningFailedError(
        f"the jerk-limited speed SQP did not converge in {_MAX_SQP} iterations (worst "
        f"constraint at {worst:.4f} of its bound)",
        status=stats.statuses[-1] if stats.statuses else "none",
    )
