"""Planning in a child process, so that the service's streaming thread never waits for it.

A plan is CPU-bound Python and C-extension work (ruckig, toppra, OSQP, the batch IK and
dynamics of every sample) that holds the interpreter lock for most of its run. Planned on
a thread of the service, 50 clients' checks kept the setpoint stream from the lock long
enough for the drives to brake (measured: setpoints up to 180 ms late, with a 20 ms
lookahead). Here each :class:`PlannerProcess` is one worker process, started with
``spawn`` (the service's zenoh threads must not be forked), at a lower priority than the
service; the service sends it a validated request and a start state and gets back the
trajectory, or the planner's typed error (both pickle).
"""

from __future__ import annotations

import dataclasses
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import numpy as np

from control.errors import PlanningFailedError
from control.robot import Robot
from planner.plan import plan
from planner.request import MotionRequest, parse_request
from planner.trajectory import PlatformState, Trajectory
from service.realtime import die_with_parent, freeze_heap, set_nice

_worker: tuple[Robot, float, str] | None = None  # (robot, dt, model) of this worker


def _initialize(robot: Robot, dt: float, model: str, nice: int) -> None:
    global _worker
    die_with_parent()
    set_nice(nice)  # below the service and its streaming thread, which run at -15
    _worker = (robot, dt, model)
    # The first plan of a process pays for imports and caches (toppra, OSQP and scipy load
    # with the first path: seconds): pay it before serving.
    home = PlatformState.at_rest(robot.home)
    near = {"position": list(np.add(robot.home.position, [0.0, 1e-3, 0.0]))}
    _plan(parse_request({"kind": "ptp", "target": near}), home)
    path = [{"position": list(robot.home.position)}, near]
    _plan(parse_request({"kind": "path", "waypoints": path}), home)
    freeze_heap()


def _plan(request: MotionRequest, start: PlatformState) -> Trajectory:
    assert _worker is not None, "not a planner worker"
    robot, dt, model = _worker
    traj = plan(robot, request, start, dt=dt, model=model)
    # The per-sample joint solution is most of a trajectory's bytes, and the service only
    # streams the slider commands: it stays here.
    return dataclasses.replace(traj, ik=None)


def _summary(request: MotionRequest, start: PlatformState) -> dict[str, object]:
    return _plan(request, start).summary()


def _ready() -> bool:
    return True


class PlannerProcess:
    """One planning worker process (see the module docstring); :meth:`plan` blocks the
    calling thread only, with the interpreter lock released while it waits."""

    def __init__(self, robot: Robot, *, dt: float, model: str, nice: int = 0) -> None:
        self._args = (robot, dt, model, nice)
        self._pool = self._start()

    def _start(self) -> ProcessPoolExecutor:
        pool = ProcessPoolExecutor(
            max_workers=1,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_initialize,
            initargs=self._args,
        )
        pool.submit(_ready).result()  # started and warmed up before the first request
        return pool

    def plan(self, request: MotionRequest, start: PlatformState) -> Trajectory:
        """The trajectory of ``request`` from ``start``; raises what the planner raises
        (:class:`~control.errors.PrrsError` subclasses), or
        :class:`~control.errors.PlanningFailedError` if the worker died (it restarts)."""
        result: Trajectory = self._call(_plan, request, start)
        return result

    def summary(self, request: MotionRequest, start: PlatformState) -> dict[str, object]:
        """Only :meth:`Trajectory.summary` of the plan (a check): a few hundred bytes back
        instead of the whole trajectory (about 0.6 kB per sample)."""
        result: dict[str, object] = self._call(_summary, request, start)
        return result

    def _call(self, fn: Any, *args: Any) -> Any:
        try:
            return self._pool.submit(fn, *args).result()
        except BrokenProcessPool:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._start()
            raise PlanningFailedError(
                "the planning process died while planning this request; it was restarted "
                "and nothing was scheduled"
            ) from None

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
