"""The robot description: an immutable model of one 6-PRRS robot, loaded from TOML.

Frames and conventions (SI units throughout):

- Base frame: X along the rails, Z up. Rail i is the line {(x, y_i, z_i)} along which the
  centre B_i of chain i's universal joint travels; the slider coordinate q_i is that x.
- Platform frame: the moving platform; its pose is given as position + fixed-axis rpy
  (see :mod:`control.pose`). Spherical joint centres A_i are fixed in it.
- Chain i, joints θ1…θ6 (the paper's eq. 1–3): θ1 the slider displacement from home [m]
  (q_i − q_home,i), θ2, θ3 the universal joint (first axis fixed to the slider, second
  perpendicular to it and to the rod), θ4, θ5, θ6 the spherical joint as three revolute
  axes through A_i. All angles are zero at the home pose, which is the reference
  configuration g_st(0) of the product of exponentials.
- The assembly mode of chain i is the sign of the rod's X component from B_i to A_i.

The model holds constants only (Pinocchio's Model); per-call results live in the
dataclasses of :mod:`control.kinematics`.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from control.errors import RobotDescriptionError, describe_validation
from control.pose import Pose
from control.screws import prismatic_twist, revolute_twist

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

Array = NDArray[np.float64]

DEFAULT_ROBOT = "hit6.toml"

# ---- file schema (pydantic: every field checked, unknown fields refused) --------------

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Mat3 = Annotated[list[Vec3], Field(min_length=3, max_length=3)]


class _Schema(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class _Rail(_Schema):
    y: Finite
    z: Finite


class _Rod(_Schema):
    mass: Positive
    com_fraction: Annotated[float, Field(ge=0, le=1)]
    inertia: Mat3


class _Slider(_Schema):
    mass: Positive


class _Chain(_Schema):
    rail: _Rail
    stroke: Annotated[list[Finite], Field(min_length=2, max_length=2)]
    rod_length: Positive
    platform_joint: Vec3
    assembly: Literal[1, -1]
    universal_axis: Vec3
    rod: _Rod
    slider: _Slider


class _Platform(_Schema):
    mass: Positive
    com: Vec3
    inertia: Mat3


class _PoseSchema(_Schema):
    position: Vec3
    rpy: Vec3


class _SliderLimits(_Schema):
    velocity: Positive
    acceleration: Positive
    jerk: Positive
    force: Positive


class _PlatformLimits(_Schema):
    velocity: Positive
    angular_velocity: Positive
    acceleration: Positive
    angular_acceleration: Positive
    jerk: Positive
    angular_jerk: Positive


class _JointLimits(_Schema):
    universal: Annotated[float, Field(gt=0, lt=np.pi / 2)]
    spherical_cone: Annotated[float, Field(gt=0, lt=np.pi / 2)]
    min_rod_rail_cosine: Annotated[float, Field(gt=0, lt=1)]
    max_condition: Annotated[float, Field(gt=1, allow_inf_nan=False)]


class _Limits(_Schema):
    slider: _SliderLimits
    platform: _PlatformLimits
    joints: _JointLimits


class _RobotFile(_Schema):
    name: str
    description: str = ""
    gravity: Vec3
    home: _PoseSchema
    platform: _Platform
    limits: _Limits
    chain: Annotated[list[_Chain], Field(min_length=6, max_length=6)]


# ---- the model ------------------------------------------------------------------------


@dataclass(frozen=True)
class SliderLimits:
    velocity: float  # [m/s]
    acceleration: float  # [m/s²]
    jerk: float  # [m/s³]
    force: float  # [N], |τ_i|


@dataclass(frozen=True)
class PlatformLimits:
    velocity: float  # [m/s], |v|
    angular_velocity: float  # [rad/s], |ω|
    acceleration: float  # [m/s²]
    angular_acceleration: float  # [rad/s²]
    jerk: float  # [m/s³]
    angular_jerk: float  # [rad/s³]


@dataclass(frozen=True)
class JointLimits:
    universal: float  # [rad], |θ2|, |θ3| from home
    spherical_cone: float  # [rad], angle between the rod and the socket axis
    min_rod_rail_cosine: float  # |n_x| / l below this counts as ill-conditioned
    max_condition: float  # of the scaled Jacobian [J_v, J_ω / L]


@dataclass(frozen=True)
class Limits:
    slider: SliderLimits
    platform: PlatformLimits
    joints: JointLimits


def _frozen(a: Any) -> Array:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Robot:
    """An immutable 6-PRRS robot (arrays are read-only). Build it with :func:`load_robot`.

    Shapes: per-chain arrays have the chain axis first, ``(6, ...)``.
    """

    name: str
    description: str
    gravity: Array  # (3,) [m/s²]
    rail_y: Array  # (6,) [m]
    rail_z: Array  # (6,) [m]
    stroke: Array  # (6, 2) [m], slider coordinate q_i
    rod_length: Array  # (6,) [m]
    platform_joints: Array  # (6, 3) [m], A_i in the platform frame
    assembly: Array  # (6,) ±1, sign of the rod's X component B→A
    home: Pose
    home_sliders: Array  # (6,) [m]
    universal_axes: Array  # (6, 2, 3): first (slider-fixed), second, both at home, base frame
    spherical_axes: Array  # (6, 3, 3): ξ4, ξ5, ξ6 directions at home, base frame
    socket_axes: Array  # (6, 3): spherical cone axis in the platform frame
    joint_centres_home: Array  # (6, 2, 3): B_i and A_i at home, base frame
    twists: Array  # (6, 6, 6): twist [v; ω] of joint j of chain i at home
    g_st0: Array  # (4, 4): platform frame at home (the PoE reference configuration)
    characteristic_length: float  # [m], platform radius L, scales the Jacobian's ω columns
    platform_mass: float  # [kg]
    platform_com: Array  # (3,) [m], platform frame
    platform_inertia: Array  # (3, 3) [kg m²], about the COM, platform axes
    rod_mass: Array  # (6,) [kg]
    rod_com_fraction: Array  # (6,), COM position along the rod from the slider end
    rod_inertia: Array  # (6, 3, 3) [kg m²], about the COM, rod frame (z along the rod)
    slider_mass: Array  # (6,) [kg]
    limits: Limits
    source: str = field(default="")

    def to_dict(self) -> dict[str, Any]:
        """The description as plain JSON values (what ``prrs robot --json`` prints)."""
        lim = self.limits
        return {
            "name": self.name,
            "description": self.description,
            "gravity": self.gravity.tolist(),
            "rails": [
                {"y": float(y), "z": float(z), "stroke": s.tolist()}
                for y, z, s in zip(self.rail_y, self.rail_z, self.stroke, strict=True)
            ],
            "rod_length": self.rod_length.tolist(),
            "platform_joints": self.platform_joints.tolist(),
            "assembly": [int(a) for a in self.assembly],
            "universal_axes": self.universal_axes.tolist(),
            "spherical_axes": self.spherical_axes.tolist(),
            "home": self.home.to_dict(),
            "home_sliders": self.home_sliders.tolist(),
            "characteristic_length": self.characteristic_length,
            "platform": {
                "mass": self.platform_mass,
                "com": self.platform_com.tolist(),
                "inertia": self.platform_inertia.tolist(),
            },
            "rods": [
                {"mass": float(m), "com_fraction": float(c), "inertia": i.tolist()}
                for m, c, i in zip(
                    self.rod_mass, self.rod_com_fraction, self.rod_inertia, strict=True
                )
            ],
            "sliders": [{"mass": float(m)} for m in self.slider_mass],
            "limits": {
                "slider": vars(lim.slider).copy(),
                "platform": vars(lim.platform).copy(),
                "joints": vars(lim.joints).copy(),
            },
            "source": self.source,
        }


def load_robot(path: str | Path | None = None) -> Robot:
    """Load a robot description (TOML); ``None`` loads the shipped default robot.

    Raises :class:`~control.errors.RobotDescriptionError` naming the field, the value and
    what was expected; a bad file never yields a partial robot.
    """
    if path is None:
        text = (resources.files("control") / "robots" / DEFAULT_ROBOT).read_text()
        source = f"control/robots/{DEFAULT_ROBOT}"
    else:
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise RobotDescriptionError(
                f"robot file {path}: {exc.strerror}", file=str(path)
            ) from None
        source = str(path)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RobotDescriptionError(f"{source}: not valid TOML: {exc}", file=source) from None
    return robot_from_dict(raw, source=source)


def robot_from_dict(raw: dict[str, Any], source: str = "<dict>") -> Robot:
    """Validate a parsed description and build the model (see :func:`load_robot`)."""
    try:
        spec = _RobotFile.model_validate(raw)
    except ValidationError as exc:
        raise RobotDescriptionError(describe_validation(exc, source), file=source) from None
    return _build(spec, source)


def _unit(v: Array, where: str) -> Array:
    n = float(np.linalg.norm(v))
    if abs(n - 1.0) > 1e-6:
        raise RobotDescriptionError(
            f"{where}: got {v.tolist()} (length {n:.6g}); expected a unit vector", field=where
        )
    return v / n


def _inertia(m: list[list[float]], where: str) -> Array:
    I = np.array(m, dtype=float)
    eig = np.linalg.eigvalsh(0.5 * (I + I.T)) if np.allclose(I, I.T, atol=1e-12) else None
    if eig is None or eig.min() <= 0 or eig.max() > eig.sum() - eig.max() + 1e-12:
        raise RobotDescriptionError(
            f"{where}: got {m}; expected a symmetric positive definite inertia tensor "
            "whose principal moments satisfy the triangle inequality",
            field=where,
        )
    return I


def _build(spec: _RobotFile, source: str) -> Robot:
    from control.pose import matrix_from_rpy

    chains = spec.chain
    home = Pose(tuple(spec.home.position), tuple(spec.home.rpy))  # type: ignore[arg-type]
    R0 = matrix_from_rpy(np.array(spec.home.rpy))
    p0 = np.array(spec.home.position)
    joints = np.array([c.platform_joint for c in chains])
    A = p0 + joints @ R0.T
    rail_y = np.array([c.rail.y for c in chains])
    rail_z = np.array([c.rail.z for c in chains])
    rod = np.array([c.rod_length for c in chains])
    sign = np.array([c.assembly for c in chains], dtype=float)
    jl = spec.limits.joints

    # The home pose is the PoE reference configuration, so it must be a valid pose.
    disc = rod**2 - (A[:, 1] - rail_y) ** 2 - (A[:, 2] - rail_z) ** 2
    for i in range(6):
        if disc[i] <= (jl.min_rod_rail_cosine * rod[i]) ** 2:
            raise RobotDescriptionError(
                f"chain[{i}]: rod of {rod[i]} m cannot reach the home position of its "
                f"platform joint with |n_x|/l ≥ {jl.min_rod_rail_cosine}; expected a longer rod, "
                "or a rail or platform joint closer to it",
                field=f"chain[{i}].rod_length",
            )
    nx = sign * np.sqrt(disc)
    q_home = A[:, 0] - nx
    B = np.stack([q_home, rail_y, rail_z], axis=1)
    stroke = np.array([c.stroke for c in chains])
    for i in range(6):
        if not stroke[i, 0] < q_home[i] < stroke[i, 1]:
            raise RobotDescriptionError(
                f"chain[{i}].stroke: got {stroke[i].tolist()}; expected min < home slider "
                f"position {q_home[i]:.6g} m < max",
                field=f"chain[{i}].stroke",
            )

    u_axes = np.empty((6, 2, 3))
    s_axes = np.empty((6, 3, 3))
    twists = np.empty((6, 6, 6))
    for i, c in enumerate(chains):
        u1 = _unit(np.array(c.universal_axis), f"chain[{i}].universal_axis")
        d0 = (A[i] - B[i]) / rod[i]
        cross = np.cross(u1, d0)
        if np.linalg.norm(cross) < np.sin(np.pi / 2 - jl.universal):
            raise RobotDescriptionError(
                f"chain[{i}].universal_axis: got {u1.tolist()}, within "
                f"{np.degrees(np.arcsin(np.linalg.norm(cross))):.1f}° of the home rod; expected "
                "an axis far from the rod (the universal joint is singular along it)",
                field=f"chain[{i}].universal_axis",
            )
        u2 = cross / np.linalg.norm(cross)
        u3 = np.cross(u1, u2)
        u_axes[i] = (u1, u2)
        s_axes[i] = (u1, u2, u3)
        twists[i, 0] = prismatic_twist(np.array([1.0, 0.0, 0.0]))
        twists[i, 1] = revolute_twist(u1, B[i])
        twists[i, 2] = revolute_twist(u2, B[i])
        for j in range(3):
            twists[i, 3 + j] = revolute_twist(s_axes[i, j], A[i])
    socket = ((A - B) / rod[:, None]) @ R0  # rod direction at home, platform frame

    g0 = np.eye(4)
    g0[:3, :3] = R0
    g0[:3, 3] = p0
    radius = float(np.max(np.linalg.norm(joints, axis=1)))
    lim = spec.limits
    return Robot(
        name=spec.name,
        description=spec.description,
        gravity=_frozen(spec.gravity),
        rail_y=_frozen(rail_y),
        rail_z=_frozen(rail_z),
        stroke=_frozen(stroke),
        rod_length=_frozen(rod),
        platform_joints=_frozen(joints),
        assembly=_frozen(sign),
        home=home,
        home_sliders=_frozen(q_home),
        universal_axes=_frozen(u_axes),
        spherical_axes=_frozen(s_axes),
        socket_axes=_frozen(socket),
        joint_centres_home=_frozen(np.stack([B, A], axis=1)),
        twists=_frozen(twists),
        g_st0=_frozen(g0),
        characteristic_length=radius,
        platform_mass=spec.platform.mass,
        platform_com=_frozen(spec.platform.com),
        platform_inertia=_frozen(_inertia(spec.platform.inertia, "platform.inertia")),
        rod_mass=_frozen([c.rod.mass for c in chains]),
        rod_com_fraction=_frozen([c.rod.com_fraction for c in chains]),
        rod_inertia=_frozen(
            [_inertia(c.rod.inertia, f"chain[{i}].rod.inertia") for i, c in enumerate(chains)]
        ),
        slider_mass=_frozen([c.slider.mass for c in chains]),
        limits=Limits(
            slider=SliderLimits(**lim.slider.model_dump()),
            platform=PlatformLimits(**lim.platform.model_dump()),
            joints=JointLimits(**lim.joints.model_dump()),
        ),
        source=source,
    )
