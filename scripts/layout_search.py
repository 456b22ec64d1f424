"""Search platform-joint layouts for the default robot (how `control/robots/hit6.toml` was chosen).

Rails, rod length and rail heights are the paper's (195 mm spacing, 320 mm rods, 26 mm
height step); everything else is free. A layout is scored by the worst condition number of
the scaled Jacobian [J_v, J_ω / L] (L = platform radius) over the poses the robot must
serve: the paper's Y sweep (±150 mm) at home height, a 200 mm Z lift through home, and a
±30 mm / ±5° working volume around home. Layouts whose rods come closer than 0.38 in
|n_x|/l (near the rail-perpendicular singularity) or closer than `--min-gap` to each other
are rejected. Run: `python scripts/layout_search.py` (about a minute per sign pattern).
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np
from scipy.optimize import differential_evolution

from control.pose import matrix_from_rpy

RAIL_Y = (np.arange(6) - 2.5) * 0.195
RAIL_Z = np.array([0.0, 0.026, 0.0, 0.026, 0.0, 0.026])
ROD = 0.320


def pose_set(home_z: float) -> tuple[np.ndarray, np.ndarray]:
    pos, rpy = [], []
    for y in np.linspace(-0.15, 0.15, 13):
        pos.append([0.0, y, home_z])
        rpy.append([0, 0, 0])
    for z in np.linspace(-0.1, 0.1, 9):
        pos.append([0.0, 0.0, home_z + z])
        rpy.append([0, 0, 0])
    d, a = 0.03, np.deg2rad(5)
    for c in itertools.product([-1, 0, 1], repeat=6):
        if sum(map(abs, c)) in (1, 2, 6):
            pos.append([c[0] * d, c[1] * d, home_z + c[2] * d])
            rpy.append([c[3] * a, c[4] * a, c[5] * a])
    return np.array(pos), np.array(rpy)


def evaluate(joints: np.ndarray, sign: np.ndarray, home_z: float, min_gap: float):
    pos, rpy = pose_set(home_z)
    R = matrix_from_rpy(rpy)
    Rj = np.einsum("nij,kj->nki", R, joints)  # (N,6,3) platform-centre → joint
    A = pos[:, None, :] + Rj
    dy, dz = A[..., 1] - RAIL_Y, A[..., 2] - RAIL_Z
    disc = ROD**2 - dy**2 - dz**2
    nx = sign * np.sqrt(np.clip(disc, 0, None))
    worst_nx = np.min(np.abs(nx)) / ROD if np.all(disc > 0) else 0.0
    n = np.stack([nx, dy, dz], -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        npr = n / nx[..., None]
    L = np.max(np.linalg.norm(joints[:, :2], axis=1))
    J = np.concatenate([npr, np.cross(Rj, npr) / L], -1)
    if not np.all(np.isfinite(J)):
        return np.inf, worst_nx, 0.0, L
    s = np.linalg.svd(J, compute_uv=False)
    cond = np.max(s[:, 0] / s[:, -1])
    B = np.stack(
        [A[..., 0] - nx, np.broadcast_to(RAIL_Y, nx.shape), np.broadcast_to(RAIL_Z, nx.shape)], -1
    )
    gap = min_rod_gap(B, A)
    return cond, worst_nx, gap, L


def min_rod_gap(B: np.ndarray, A: np.ndarray) -> float:
    """Smallest distance between any two rod segments over all poses (sampled segments)."""
    t = np.linspace(0, 1, 9)
    pts = B[..., None, :] + t[:, None] * (A - B)[..., None, :]  # (N,6,9,3)
    best = np.inf
    for i, j in itertools.combinations(range(6), 2):
        d = np.linalg.norm(pts[:, i, :, None, :] - pts[:, j, None, :, :], axis=-1)
        best = min(best, d.min())
    return best


def unpack(x: np.ndarray, symmetry: str) -> tuple[np.ndarray, float]:
    half = x[:9].reshape(3, 3)
    flip = [1, -1, 1] if symmetry == "mirror" else [-1, -1, 1]
    joints = np.vstack([half, half[::-1] * flip])
    return joints, x[9]


def objective(x, sign, min_gap, symmetry):
    joints, hz = unpack(x, symmetry)
    cond, worst_nx, gap, _ = evaluate(joints, sign, hz, min_gap)
    pen = 0.0
    pen += 200 * max(0.0, 0.40 - worst_nx)
    pen += 200 * max(0.0, min_gap - gap)
    return min(cond, 1e3) + pen


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--min-gap", type=float, default=0.12)
    ap.add_argument("--planar", action="store_true", help="all platform joints at z = 0")
    ap.add_argument("--maxiter", type=int, default=150)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument(
        "--symmetry",
        choices=["mirror", "rotate"],
        default="mirror",
        help="chain 5-i is chain i mirrored in y (same assembly mode) "
        "or turned 180° about z (opposite mode)",
    )
    args = ap.parse_args()
    zb = (0.0, 0.0) if args.planar else (-0.08, 0.08)
    bounds = [(-0.35, 0.35), (-0.50, 0.0), zb] * 3 + [(-0.30, -0.12)]
    results = []
    for half in itertools.product([1, -1], repeat=3):
        other = half[::-1] if args.symmetry == "mirror" else tuple(-h for h in half[::-1])
        sign = np.array([*half, *other], float)
        if half[0] < 0:  # mirror in X gives the same score
            continue
        r = differential_evolution(
            objective,
            bounds,
            args=(sign, args.min_gap, args.symmetry),
            seed=args.seed,
            maxiter=args.maxiter,
            tol=1e-7,
            polish=True,
            workers=1,
        )
        joints, hz = unpack(r.x, args.symmetry)
        cond, nx, gap, L = evaluate(joints, sign, hz, args.min_gap)
        results.append((r.fun, sign, joints, hz, cond, nx, gap, L))
        print(
            f"signs {sign.astype(int)} score {r.fun:.3f} cond {cond:.3f} |nx|/l {nx:.3f} "
            f"gap {gap:.3f} L {L:.3f} home_z {hz:.4f}",
            flush=True,
        )
    best = min(results, key=lambda r: r[0])
    print("best:", best[1].astype(int), "home_z", round(best[3], 4))
    print(np.round(best[2], 4))


if __name__ == "__main__":
    main()
