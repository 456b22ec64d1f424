"""The tests' own geometry, for the planner's and the service's alike: elementary rotations
and 4×4 homogeneous transforms in plain numpy, independent of ``planner.frames`` and
``control.pose``, and the forward kinematics of commanded sliders as 4×4 transforms."""

from __future__ import annotations

import numpy as np

from control import forward_kinematics, load_robot
from control.pose import Pose

ROBOT = load_robot()


def rot(rpy: np.ndarray | tuple[float, ...]) -> np.ndarray:
    """Rz(yaw) Ry(pitch) Rx(roll) from the elementary rotations."""
    r, p, y = rpy
    cx, sx, cy, sy, cz, sz = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def rpy_of(R: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw of R = Rz Ry Rx (|pitch| < π/2)."""
    return np.array(
        [np.arctan2(R[2, 1], R[2, 2]), np.arcsin(-R[2, 0]), np.arctan2(R[1, 0], R[0, 0])]
    )


def exp_rotvec(w: np.ndarray) -> np.ndarray:
    """Rodrigues: the rotation by |w| about w / |w|."""
    th = float(np.linalg.norm(w))
    if th < 1e-15:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def rotvec_of(R: np.ndarray) -> np.ndarray:
    """Rotation vector of R (angle < π)."""
    th = np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2
    return w if th < 1e-12 else w * th / np.sin(th)


def angle_between(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """The angle of Raᵀ Rb, atan2(|skew part|, (tr − 1)/2): accurate near 0, unlike arccos."""
    R = Ra.T @ Rb
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2
    return float(np.arctan2(np.linalg.norm(w), (np.trace(R) - 1) / 2))


def hom(position: np.ndarray | tuple[float, ...], R: np.ndarray) -> np.ndarray:
    g = np.eye(4)
    g[:3, :3], g[:3, 3] = R, position
    return g


def hom_of(pose: Pose) -> np.ndarray:
    return hom(pose.position, rot(pose.rpy))


def platform_of_tool(tool: Pose, work: Pose, g_wt: np.ndarray) -> np.ndarray:
    """g_bp = g_bw g_wt g_pt⁻¹."""
    return hom_of(work) @ g_wt @ np.linalg.inv(hom_of(tool))


def tool_of_platform(tool: Pose, work: Pose, g_bp: np.ndarray) -> np.ndarray:
    """g_wt = g_bw⁻¹ g_bp g_pt."""
    return np.linalg.inv(hom_of(work)) @ g_bp @ hom_of(tool)


def pose_of(g: np.ndarray) -> Pose:
    return Pose.from_array([*g[:3, 3], *rpy_of(g[:3, :3])])


def fk_hom(q: np.ndarray) -> np.ndarray:
    """g_bp from FK of one slider vector (Newton from home)."""
    fk = forward_kinematics(ROBOT, q)
    return hom(fk.position, fk.rotation)
