"""``python -m planner.warm_up``: compile and cache the planner's numba kernels now.

The first process on a machine that plans compiles them (about 12 s, twice that when the
service's two planner processes do it at once on two cores); the install step runs this
once, so that the first service, demo or test does not pay for it while it starts.
"""

from __future__ import annotations

import time

import numpy as np

from control.robot import load_robot
from planner.plan import plan
from planner.request import parse_request


def main() -> None:
    began = time.perf_counter()
    robot = load_robot()
    home = np.asarray(robot.home.position)
    plan(
        robot,
        parse_request({"kind": "ptp", "target": {"position": (home + [0, 0.02, 0]).tolist()}}),
    )
    waypoints = [{"position": (home + [0.0, 0.01 * k, 0.002 * k]).tolist()} for k in range(3)]
    plan(robot, parse_request({"kind": "path", "waypoints": waypoints}))
    print(f"planner kernels ready ({time.perf_counter() - began:.1f} s)")


if __name__ == "__main__":
    main()
