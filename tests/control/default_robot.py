"""The robot the control tests run on: the packaged default, loaded once, its home pose in
the forms the tests use, and its description as a dict to derive variants from.

One copy instead of one per test file, so that every test means the same robot and home.
"""

from __future__ import annotations

import sys
from importlib import resources
from typing import Any

import numpy as np

from control.robot import DEFAULT_ROBOT, load_robot

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _read_only(x: object) -> np.ndarray:
    # Shared by every test module: a test that changed one in place would change the others'.
    a = np.array(x, dtype=float)
    a.setflags(write=False)
    return a


ROBOT = load_robot()
#: Home as a pose vector [x, y, z, roll, pitch, yaw] [m, rad], base frame: the form of
#: ``inverse_kinematics_rpy`` and ``Pose.from_array``.
HOME = _read_only([*ROBOT.home.position, *ROBOT.home.rpy])
HOME_P = _read_only(ROBOT.home.position)  # (3,) [m]
HOME_R = _read_only(ROBOT.home.rotation)  # (3, 3)


def default_description() -> dict[str, Any]:
    """The default robot's TOML description, the very file :func:`load_robot` reads, as a
    new dict on every call: change fields, then build the variant with ``robot_from_dict``."""
    return tomllib.loads((resources.files("control") / "robots" / DEFAULT_ROBOT).read_text())
