"""Planning in a child process, so that the service's streaming thread never waits for it.

A plan is CPU-bound Python and C-extension work (ruckig, toppra, OSQP, the batch IK and
dynamics of every sample) that holds the interpreter lock for most of its run. Planned on
a thread of the service, 50 clients' checks kept the setpoint stream from the lock long
enough for the drives to brake (measured: setpoints up to 180 ms late, with a 20 ms
lookahead). Here each :class:`PlannerProcess` is one worker process at a lower priority
than the service; the service sends it a validated request and a start state and gets
back the trajectory, or the planner's typed error (both pickle).

How a worker starts is most of the service's start-up. ``prrs serve`` warms itself up
(:func:`warm_up`: the first plan of a process pays for imports and caches) and then forks
both workers (:func:`start_planners`), before it opens its zenoh session: a fork copies
the warm process in milliseconds, where ``spawn`` started a fresh interpreter that
imported and warmed up for seconds, one worker after the other. A process with zenoh's
threads must not fork (a thread's lock held at the fork stays held in the child): a
restart after a worker died, and a service made on an open session, spawn their workers.
Which kernels a worker plans with is the service's choice, by its clock
(:func:`compiled_for`). Paths (toppra, OSQP and scipy: about 1.5 s to import) are warmed
up before serving on the wall clock, where a slow first plan would delay a motion; on the
simulated clock time waits for the plan, and they load with the first path.

Checks (:meth:`PlannerProcess.summary`) come from any number of clients at once and must
not wait behind a queue of seconds. Three things keep their replies quick:

- identical checks share one plan: a check of a request (its tag aside) from a start
  state that is being planned waits for that plan, and a finished one is answered from a
  small LRU cache of outcomes, summaries and the planner's typed errors alike (a plan is
  a pure function of the request and the start state);
- the queue is bounded by its expected wait: a check whose reply would come later than
  ``max_wait`` (0.12 s; the checks queued and itself, times the recent time a check holds
  the planner as this process sees it) is refused at once with
  :class:`~control.errors.PlanningFailedError`, status ``"busy"``, and nothing is planned;
- motions (:meth:`PlannerProcess.plan`) are never cached nor refused.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import multiprocessing
import pickle
import signal
import threading
import time
from collections import OrderedDict
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import numpy as np

from control.errors import PlanningFailedError, PrrsError
from control.robot import Robot
from planner import fused
from planner.plan import plan
from planner.ptp import plan_stop
from planner.request import MotionRequest, parse_request
from planner.trajectory import PlatformState, Trajectory
from service.node.config import ServiceConfig
from service.realtime import (
    children_ignore_sigint,
    die_with_parent,
    freeze_heap,
    lowest_priority_thread,
    set_nice,
)

log = logging.getLogger("prrs.service")

_worker: tuple[Robot, float, str] | None = None  # (robot, dt, model) of this worker


def compiled_for(clock: str) -> bool:
    """Whether a service on ``clock`` plans with the compiled kernels (planner.fused): on
    the wall clock, where a plan's milliseconds delay a motion, wherever numba is
    installed; never on the simulated clock, where time waits for the plan anyway, and
    where a run must come out the same to the bit on a host with numba or without."""
    return clock == "wall" and fused.numba_installed()


def warm_up(robot: Robot, *, dt: float, model: str, paths: bool) -> None:
    """Plan a ptp, a stop from its middle and (with ``paths``) a path once: the first plan
    of a process pays for imports and caches."""
    home = PlatformState.at_rest(robot.home)
    near = {"position": list(np.add(robot.home.position, [0.0, 1e-3, 0.0]))}
    move = plan(robot, parse_request({"kind": "ptp", "target": near}), home, dt=dt, model=model)
    plan_stop(robot, move.state(len(move.t) // 2))
    if paths:
        warm_up_paths(robot, dt=dt, model=model)


def warm_up_paths(robot: Robot, *, dt: float, model: str) -> None:
    """Plan a path once: toppra, OSQP and scipy load with the first (about 1.5 s)."""
    home = PlatformState.at_rest(robot.home)
    near = {"position": list(np.add(robot.home.position, [0.0, 1e-3, 0.0]))}
    path = [{"position": list(robot.home.position)}, near]
    plan(robot, parse_request({"kind": "path", "waypoints": path}), home, dt=dt, model=model)


def _warm_up_paths_meanwhile(robot: Robot, dt: float, model: str) -> None:
    """Warm the paths up on a thread at the lowest priority while the worker waits for
    work: a run's first path does not pay for the imports, and the start-up of the stack,
    which needs the cores meanwhile, does not either. A path asked for before it is done
    waits for the imports (the import lock), as it would have without this."""

    def warm() -> None:
        lowest_priority_thread()
        try:
            warm_up_paths(robot, dt=dt, model=model)
        except Exception:  # nothing is lost: the first path then pays, or raises itself
            log.exception("warming up the path planner failed")

    threading.Thread(target=warm, name="prrs-warm-paths", daemon=True).start()


def _initialize(
    robot: Robot, dt: float, model: str, nice: int, compiled: bool, paths: bool, warm: bool
) -> None:
    global _worker
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the service's to handle (a restart from
    # a thread other than the main one starts the worker without children_ignore_sigint)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a forked worker has the service's handler
    die_with_parent()
    set_nice(nice)  # below the service and its streaming thread, which run at -15
    fused.use_compiled(compiled)
    _worker = (robot, dt, model)
    if warm:  # spawned: a fresh interpreter (a forked worker is as warm as the service)
        warm_up(robot, dt=dt, model=model, paths=compiled)
    freeze_heap()
    if paths and not compiled:  # the simulated clock's workers start without the path planner
        _warm_up_paths_meanwhile(robot, dt, model)


def _plan(request: MotionRequest, start: PlatformState) -> Trajectory:
    assert _worker is not None, "not a planner worker"
    robot, dt, model = _worker
    traj = plan(robot, request, start, dt=dt, model=model)
    # The per-sample joint solution is most of a trajectory's bytes, and the service only
    # streams the slider commands: it stays here.
    return dataclasses.replace(traj, ik=None)


def _summary(request: MotionRequest, start: PlatformState) -> tuple[dict[str, object], float]:
    """The plan's summary and how long planning took [s] (the queue's wait estimate)."""
    t0 = time.perf_counter()
    out = _plan(request, start).summary()
    return out, time.perf_counter() - t0


def check_key(request: MotionRequest, start: PlatformState) -> bytes:
    """What a check's outcome depends on: the request without its tag (echoed by the
    caller, not planned) and the exact start state."""
    body = request.to_dict()
    body.pop("tag", None)
    state = (start.position, start.rotation, start.twist, start.accel)
    return json.dumps(body, sort_keys=True).encode() + b"".join(
        np.ascontiguousarray(x, dtype=float).tobytes() for x in state
    )


def admit(queued: int, estimate: float, max_wait: float) -> bool:
    """Whether a new check may queue behind ``queued`` others, each expected to take
    ``estimate`` seconds, and still be answered within ``max_wait`` of now (an empty
    queue always admits)."""
    return queued == 0 or (queued + 1) * estimate <= max_wait


def _ready() -> bool:
    return True


class PlannerProcess:
    """One planning worker process (see the module docstring); :meth:`plan` blocks the
    calling thread only, with the interpreter lock released while it waits."""

    def __init__(
        self,
        robot: Robot,
        *,
        dt: float,
        model: str,
        nice: int = 0,
        compiled: bool | None = None,
        paths: bool = False,
        fork: bool = False,
        wait: bool = True,
        max_wait: float = 0.12,
        cache_size: int = 256,
    ) -> None:
        """``compiled``: the worker's kernels (default: this process's, planner.fused).
        ``paths``: a worker without the path planner warmed up (the numpy kernels') warms
        it up while it waits for work; else the first path pays for it.
        ``fork``: fork the worker from this process, which must be warmed up
        (:func:`warm_up`) and have no thread but the main one; else spawn it, and it warms
        up itself. ``wait``: return once the worker is ready, else at once (any request
        queues behind its start-up; :meth:`wait_ready` waits)."""
        compiled = fused.available() if compiled is None else compiled
        self._args = (robot, dt, model, nice, compiled, paths)
        self._pool, self._ready = self._start(fork)
        if wait:
            self.wait_ready()
        self.max_wait = max_wait  # [s] longest expected queueing of a check
        self._cache_size = cache_size
        self._lock = threading.RLock()  # a restart may happen with it held
        self._cache: OrderedDict[bytes, tuple[bool, Any]] = OrderedDict()
        self._inflight: dict[bytes, Future[Any]] = {}
        # [s] recent time a check holds the planner as the caller sees it (moving average):
        # from its submission, or the previous completion if later, to its own completion,
        # so the process pool's and the result's overheads count too.
        self._estimate = 0.02
        self._last_done = 0.0
        self._submitted: dict[bytes, float] = {}
        self.hits = self.shared = self.planned = self.refused = 0

    def _start(self, fork: bool) -> tuple[ProcessPoolExecutor, Future[bool]]:
        pool = ProcessPoolExecutor(
            max_workers=1,
            mp_context=multiprocessing.get_context("fork" if fork else "spawn"),
            initializer=_initialize,
            initargs=(*self._args, not fork),
        )
        with children_ignore_sigint():  # a Ctrl-C is the service's: it shuts the pool down
            ready = pool.submit(_ready)  # starts the worker process
        return pool, ready

    def wait_ready(self) -> None:
        """Wait until the worker has started and warmed up (raises what its start raised)."""
        self._ready.result()

    def plan(self, request: MotionRequest, start: PlatformState) -> Trajectory:
        """The trajectory of ``request`` from ``start``; raises what the planner raises
        (:class:`~control.errors.PrrsError` subclasses), or
        :class:`~control.errors.PlanningFailedError` if the worker died (it restarts)."""
        result: Trajectory = self._call(_plan, request, start)
        return result

    def summary(self, request: MotionRequest, start: PlatformState) -> dict[str, object]:
        """Only :meth:`Trajectory.summary` of the plan (a check): a few hundred bytes back
        instead of the whole trajectory (about 0.6 kB per sample). Identical checks share
        one plan and its cached outcome; a check that would queue for longer than
        ``max_wait`` is refused (module docstring)."""
        key = check_key(request, start)
        with self._lock:
            hit = self._cache.get(key)
            if hit is not None:
                self._cache.move_to_end(key)
                self.hits += 1
                return _replay(hit)
            fut = self._inflight.get(key)
            if fut is not None:
                self.shared += 1
            else:
                queued = len(self._inflight)
                if not admit(queued, self._estimate, self.max_wait):
                    self.refused += 1
                    raise PlanningFailedError(
                        f"the check planner is busy: {queued} checks queued, about "
                        f"{1e3 * queued * self._estimate:.0f} ms of planning; nothing was "
                        "planned, retry later",
                        status="busy",
                        queued=queued,
                    )
                self._submitted[key] = time.perf_counter()
                fut = self._submit(_summary, request, start)
                self._inflight[key] = fut
                self.planned += 1
                fut.add_done_callback(self._settler(key))
        summary, _ = self._result(fut)
        return dict(summary)

    def _settler(self, key: bytes) -> Any:
        def settle(fut: Future[Any]) -> None:
            self._settle(key, fut)

        return settle

    def _settle(self, key: bytes, fut: Future[Any]) -> None:
        """A check's plan is done: out of the queue, into the cache (unless the worker
        died: that is no outcome of the request)."""
        with self._lock:
            self._inflight.pop(key, None)
            now = time.perf_counter()
            held = now - max(self._submitted.pop(key, now), self._last_done)
            self._last_done = now
            exc = fut.exception()
            if exc is None:
                summary, _ = fut.result()
                self._cache[key] = (True, summary)
            elif isinstance(exc, PrrsError):
                self._cache[key] = (False, pickle.dumps(exc))
            else:
                return
            self._estimate += 0.3 * (held - self._estimate)
            while len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)

    def _submit(self, fn: Any, *args: Any) -> Future[Any]:
        try:
            return self._pool.submit(fn, *args)
        except BrokenProcessPool:
            self._restart(self._pool)
            return self._pool.submit(fn, *args)

    def _result(self, fut: Future[Any]) -> Any:
        pool = self._pool
        try:
            return fut.result()
        except BrokenProcessPool:
            self._restart(pool)
            raise PlanningFailedError(
                "the planning process died while planning this request; it was restarted "
                "and nothing was scheduled"
            ) from None

    def _restart(self, broken: ProcessPoolExecutor) -> None:
        with self._lock:
            if self._pool is broken:  # once, whichever waiting thread gets here first
                broken.shutdown(wait=False, cancel_futures=True)
                self._pool, self._ready = self._start(fork=False)  # zenoh's threads run
                self._ready.result()

    def _call(self, fn: Any, *args: Any) -> Any:
        return self._result(self._submit(fn, *args))

    def close(self) -> None:
        """Stop the worker: what is queued is cancelled; a plan under way is not waited for
        (the worker exits once it is done, or with the service: die_with_parent)."""
        self._pool.shutdown(wait=False, cancel_futures=True)


def start_planners(
    robot: Robot, *, dt: float, model: str, compiled: bool, fork: bool
) -> tuple[PlannerProcess, PlannerProcess]:
    """The service's two workers, for motions and (at a lower priority) for checks, both
    started and warmed up; ``fork`` as for :class:`PlannerProcess`."""
    # Spawned, both start at once; forked, the second once the first pool's threads are
    # idle, holding no lock.
    # Only the motions' worker warms the path planner up meanwhile: two at once took twice
    # the spare cores (3 s of CPU) from the first seconds of a run, for checks that may
    # never come.
    motions = PlannerProcess(
        robot, dt=dt, model=model, compiled=compiled, paths=True, fork=fork, wait=fork
    )
    checks = PlannerProcess(
        robot, dt=dt, model=model, nice=5, compiled=compiled, fork=fork, wait=False
    )
    motions.wait_ready()
    checks.wait_ready()
    return motions, checks


def _replay(hit: tuple[bool, Any]) -> dict[str, object]:
    """A cached outcome: a copy of the summary, or a fresh copy of the error raised."""
    ok, value = hit
    if ok:
        return dict(value)
    raise pickle.loads(value)


def prepare(
    robot: Robot, cfg: ServiceConfig, *, fork: bool
) -> tuple[PlannerProcess, PlannerProcess]:
    """What a service needs before it serves: this process's kernels chosen by the clock
    (:func:`compiled_for`), warmed up (stops are planned here, never
    behind a motion in a worker), and its two planner workers started. ``fork``: fork them
    from this process, which must have no thread but the main one yet (``prrs serve`` calls
    this before it opens its zenoh session); else spawn them."""
    compiled = compiled_for(cfg.clock)
    fused.use_compiled(compiled)
    warm_up(robot, dt=cfg.dt, model=cfg.model, paths=compiled and fork)
    if fork:  # the workers inherit the warm heap; nothing built so far is garbage
        freeze_heap()
    return start_planners(robot, dt=cfg.dt, model=cfg.model, compiled=compiled, fork=fork)
