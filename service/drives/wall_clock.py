"""``prrs sim``: the MuJoCo plant behind six simulated drives, as a zenoh node.

Like a buffered PVT (interpolated-position) drive: it subscribes to ``{ns}/cmd`` and keeps
the setpoints in a buffer by their timestamps (the service clock, CLOCK_MONOTONIC of this
host); a batch supersedes what the buffer holds from the batch's first timestamp on, so
a stop or a retarget takes effect as soon as it arrives, however far ahead the buffer
reaches. It plays the buffer in real time and brakes by itself when the buffer has run
empty (underrun) for longer than its watchdog timeout, and stays braked until a setpoint
arrives that holds still where the sliders are (re-enable). Gaps between messages do not
matter while the buffer covers the present: the service keeps it a lookahead ahead,
longer than a host freeze (``ServiceConfig.lookahead``).

Like a drive's cyclic frame, it wakes every ``frame`` seconds, steps the physics in 1 ms
steps up to the present (catching up after the process stood still) and publishes
``{ns}/feedback`` once per frame: the latest measurement in ``t``, ``q``, ``qd`` and every
step's measurement since the previous message in ``frame`` (``{"t": [n], "q": [n][6],
"qd": [n][6]}``, oldest first, the last being ``t``, ``q``, ``qd``). While its setpoints
hold still (or it is braked) it publishes every ``rest_frame`` (60 ms) instead, each
message carrying every step since the last: at rest nothing needs 50 Hz, and taking in
the messages was a third of the service's idle CPU.

Lateness is not hidden: every setpoint that arrives after its timestamp is counted and
published with the feedback (``late_samples``), and so are those of them that a host stall
explains (``late_in_host_stalls``, with the stalls a witness process saw:
:mod:`service.drives.stalls`). Both are counted 0.1 s after the setpoint arrived, once the
witness has reported the stalls up to then. ``brakes`` counts the times the drives braked
by themselves (underrun, overload), and ``superseded`` is ``[first t, arrival time]`` of
the latest batch that replaced buffered setpoints (how long a stop took to reach them).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import NoReturn

import numpy as np
import zenoh

from control.errors import InvalidRequestError
from control.plant import Measurement, PlantConfig
from control.pose import Pose
from control.robot import Robot
from service.drives.plant_drives import PlantDrives, parse_setpoints
from service.drives.stalls import StallWitness, late_by_stall
from service.protocol import answer, encode_measured
from service.realtime import realtime_thread

log = logging.getLogger("prrs.sim")


@dataclass(frozen=True)
class SimConfig:
    period: float = 1e-3  # physics and control period [s]
    frame: float = 0.020  # feedback is published once per frame [s] ...
    rest_frame: float = 0.060  # ... and this often while commanded to hold still [s]
    watchdog_timeout: float = 0.02  # [s] with the setpoint buffer empty: brake
    start: Pose | None = None  # where the robot is when the node starts (default home)
    # How late setpoints are told late by host stalls: see service.drives.stalls.late_by_stall.
    stall_window: float = 0.020
    stall_recovery: float = 0.030
    stall_grace: float = 0.010


def refuse_reset(raw: bytes) -> NoReturn:
    """A world reset is for the simulated clock's drives: here it is refused, not ignored."""
    raise InvalidRequestError(
        "sim/reset: only drives on the simulated clock start the world over; these run "
        "on the wall clock",
        field="clock",
    )


class SimulatedDrives(PlantDrives):
    """The plant and its zenoh plumbing (see the module docstring)."""

    def __init__(
        self,
        robot: Robot,
        session: zenoh.Session,
        robot_id: str,
        config: SimConfig | None = None,
        plant_config: PlantConfig | None = None,
    ) -> None:
        self.cfg = config or SimConfig()
        # The drives' clock on the setpoints' 1 ms grid, as a drive synchronizes to its
        # master's distributed clock: a plant stepping at another phase plays each setpoint
        # up to half a period early or late (measured: ~100 µm of following error at
        # 0.5 m/s, against ~1 µm on the grid).
        t0 = math.ceil(time.monotonic() / self.cfg.period) * self.cfg.period
        super().__init__(robot, robot_id, plant_config,
                         watchdog_timeout=self.cfg.watchdog_timeout, start=self.cfg.start,
                         t0=t0)  # fmt: skip
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.late_samples = 0  # setpoints that arrived after their own timestamp
        self.late_in_host_stalls = 0  # of them, those a host stall explains
        self._late: list[tuple[float, float]] = []  # (due, arrived), not yet classified
        self.witness = StallWitness()
        self.brakes = 0
        self._arrivals: deque[tuple[float, float, float]] = deque(maxlen=3)  # first, last, at
        self.superseded: tuple[float, float] | None = None  # (first t, arrived)
        self._pub = session.declare_publisher(self.keys["feedback"])
        self._sub = session.declare_subscriber(self.keys["cmd"], self._on_cmd)
        # A world reset is for the simulated clock's drives: here it is refused, not ignored.
        self._reset = session.declare_queryable(self.keys["sim_reset"], self._on_reset)
        self._thread = threading.Thread(target=self._run, name="prrs-sim", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._sub.undeclare()
        self._reset.undeclare()
        self.witness.close()

    def _on_reset(self, query: zenoh.Query) -> None:
        answer(query, self.keys["sim_reset"], refuse_reset, log)

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        arrived = time.monotonic()
        try:
            batch, brake = parse_setpoints(sample.payload.to_bytes())
        except (KeyError, TypeError, ValueError) as exc:
            self.malformed(exc)
            return
        with self._lock:
            if len(batch.t):
                self._arrivals.append((float(batch.t[0]), float(batch.t[-1]), arrived))
            self._late.extend((float(t), arrived) for t in batch.t[batch.t < arrived])
            if not self.accepts(batch, brake):
                return
            # Replacing buffered setpoints, not continuing after them (half a period of
            # slack: a continuation starts exactly one period after the buffer's end).
            if len(batch.t) and batch.t[0] < self.plant.covered_until - 0.5 * self.cfg.period:
                self.superseded = (float(batch.t[0]), arrived)
            self.play(batch)

    def _classify_late(self, now: float) -> None:
        """Count the late setpoints that arrived over 0.1 s ago (see the module docstring)."""
        n = 0  # the late setpoints are appended in order of arrival: count the old prefix
        while n < len(self._late) and self._late[n][1] < now - 0.1:
            n += 1
        if n == 0:
            return
        ready, self._late = self._late[:n], self._late[n:]
        due, arrived = np.asarray(ready).T
        stalled = late_by_stall(
            due, arrived, self.witness.stalls(),
            window=self.cfg.stall_window, recovery=self.cfg.stall_recovery,
            grace=self.cfg.stall_grace,
        )  # fmt: skip
        self.late_samples += len(ready)
        self.late_in_host_stalls += int(stalled.sum())

    def _run(self) -> None:
        realtime_thread()
        cfg = self.cfg
        next_wake = time.monotonic()
        unsent: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # frames held back
        published, was_braked_told = -math.inf, False
        while not self._stop.is_set():
            now = time.monotonic()
            with self._lock:
                was_braked = self.plant.braked
                # Up to the present on the 1 ms grid: after the process stood still, the
                # physics catches up on the setpoints the buffer holds.
                stepped = self.plant.advance(math.floor(now / cfg.period) * cfg.period,
                                             loop_errors=False)  # fmt: skip
                steps = stepped if len(stepped.t) else None  # woke early: nothing new
                if self.plant.braked and not was_braked:
                    self.brakes += 1
                    log.warning(
                        "drives braked at t = %.3f: %s (the last batches: %s)",
                        self.plant.now, self.plant.brake_reason,
                        ", ".join(f"{a:.3f}-{b:.3f} came at {c:.3f}" for a, b, c in self._arrivals),
                    )  # fmt: skip
                self.plant.clear_history()
                self._classify_late(now)
                m = self.plant.measure()
                braked = self.plant.braked
                p, R = self.plant.pose()
                superseded = self.superseded
            if steps is not None:
                # This frame's samples: the steps after the one at the last measurement
                # (row 0), then the newest measurement.
                unsent.append((
                    np.append(steps.t[1:], m.t),
                    np.vstack([steps.q[1:], m.q]),
                    np.vstack([steps.qd[1:], m.qd]),
                ))  # fmt: skip
                # Commanded to hold still (or braked), a frame goes out every rest_frame
                # only, with the samples of the frames held back: at one per 20 ms the
                # service spent a third of its idle CPU taking them in.
                still = braked or bool((steps.q_ref == steps.q_ref[0]).all())
                due = now - published >= cfg.rest_frame - 1e-3
                if not still or braked != was_braked_told or due:
                    t, q, qd = (np.concatenate([f[k] for f in unsent]) for k in range(3))
                    self._publish(t, q, qd, m, braked, p, R, superseded)
                    unsent.clear()
                    published, was_braked_told = now, braked
            next_wake += cfg.frame
            delay = next_wake - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.05:  # far behind (a stall): resynchronize instead of racing
                next_wake = time.monotonic()

    def _publish(
        self,
        t: np.ndarray,
        q: np.ndarray,
        qd: np.ndarray,
        m: Measurement,
        braked: bool,
        p: np.ndarray,
        R: np.ndarray,
        superseded: tuple[float, float] | None,
    ) -> None:
        """One feedback message: the samples (t, q, q̇) since the last one, the last being
        the measurement ``m`` (see the module docstring)."""
        frame = {"t": t.tolist(), "q": q.tolist(), "qd": qd.tolist()}
        # Beyond the protocol's t, q, qd: the simulation's ground truth, for tests and
        # diagnostics (a real drive cannot know the platform pose).
        msg = {
            "t": m.t,
            "q": m.q.tolist(),
            "qd": m.qd.tolist(),
            "frame": frame,
            "braked": braked,
            "brakes": self.brakes,
            "superseded": None if superseded is None else list(superseded),
            "late_samples": self.late_samples,
            "late_in_host_stalls": self.late_in_host_stalls,
            "host_stalls": self.witness.count,
            "host_stall_longest": self.witness.longest,
            "true_position": p.tolist(),
            "true_rotation": R.ravel().tolist(),
        }
        self._pub.put(encode_measured(msg, q, qd))
