"""The 6-PRRS robot model: description, kinematics, Jacobian, dynamics, feedforward, laws.

The robot's description (:mod:`control.robot`) and poses (:mod:`control.pose`); inverse
and forward kinematics and the Jacobian (:mod:`control.kinematics`, on the screw-theory
kernels of :mod:`control.screws`) and workspace queries (:mod:`control.workspace`); the
chains' rates (:mod:`control.rates`) and the complete and the paper's inverse dynamics
(:mod:`control.dynamics`); slider commands with computed-torque feedforward
(:mod:`control.feedforward`) and the control laws (:mod:`control.laws`). The simulator,
MuJoCo physics behind simulated drives, lives apart in :mod:`control.sim`
(``control.plant`` is its stable import path). The model knows nothing of the motion
service's transport or recording: nothing here imports zenoh or rerun.

Import name ``control`` is this project's own package; it is unrelated to PyPI's
``control`` (python-control) and must never be installed beside it.
"""

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from control.errors import (
        ForwardKinematicsError,
        InvalidRequestError,
        LimitViolationError,
        PlanningFailedError,
        PrrsError,
        RobotDescriptionError,
        SingularError,
        UnreachableError,
    )
    from control.kinematics import (
        ChainStatus,
        FKResult,
        IKResult,
        forward_kinematics,
        inverse_kinematics,
        inverse_kinematics_rpy,
        jacobian_condition,
    )
    from control.pose import Pose, matrix_from_rpy, rpy_from_matrix
    from control.robot import Robot, load_robot

__all__ = [
    "ChainStatus",
    "FKResult",
    "ForwardKinematicsError",
    "IKResult",
    "InvalidRequestError",
    "LimitViolationError",
    "PlanningFailedError",
    "Pose",
    "PrrsError",
    "Robot",
    "RobotDescriptionError",
    "SingularError",
    "UnreachableError",
    "forward_kinematics",
    "inverse_kinematics",
    "inverse_kinematics_rpy",
    "jacobian_condition",
    "load_robot",
    "matrix_from_rpy",
    "rpy_from_matrix",
]


# The names are imported when first used (PEP 562): ``from control.errors import PrrsError``
# (the command line, the stack's launcher) then costs no numpy and no pydantic, which the
# robot model needs and a process that only starts others does not.
_SUBMODULE = {
    **dict.fromkeys(
        ("ForwardKinematicsError", "InvalidRequestError", "LimitViolationError",
         "PlanningFailedError", "PrrsError", "RobotDescriptionError", "SingularError",
         "UnreachableError"),
        "control.errors",
    ),
    **dict.fromkeys(
        ("ChainStatus", "FKResult", "IKResult", "forward_kinematics", "inverse_kinematics",
         "inverse_kinematics_rpy", "jacobian_condition"),
        "control.kinematics",
    ),
    **dict.fromkeys(("Pose", "matrix_from_rpy", "rpy_from_matrix"), "control.pose"),
    **dict.fromkeys(("Robot", "load_robot"), "control.robot"),
}  # fmt: skip


def __getattr__(name: str) -> object:
    module = _SUBMODULE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # once: the next lookup finds it without this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
