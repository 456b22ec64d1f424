"""``prrs sim``: the MuJoCo plant behind six simulated drives, as a zenoh node.

It subscribes to ``{ns}/cmd``, queues the setpoints by their timestamps (the service
clock, CLOCK_MONOTONIC of this host), plays them through the drive model in real time and
publishes ``{ns}/feedback`` every control period. Like a real drive it brakes by itself
when no setpoint covers the present for longer than its watchdog timeout, and stays braked
until a setpoint arrives that holds still where the sliders are (re-enable).

A real drive runs in hard real time; this one runs on a shared machine that stands still
for 10-260 ms now and then (service/stalls.py). So that a stall of the *simulation* does
not show up as a tracking error of the robot, the physics advances only over time its
setpoints cover, and waits for late ones up to the watchdog timeout, not counting the
time its own loop stood still (while the whole machine stands, no setpoint can come: a
real drive's watchdog would not have seen that time pass). Plant time may then lag the
wall clock briefly and catches up. Lateness is not hidden: every setpoint that arrives
after its timestamp is counted and published with the feedback (``late_samples``), and
so are those of them that a host stall explains (``late_in_host_stalls``, with the
stalls a witness process saw: :mod:`service.drives.stalls`). Both are counted 0.1 s after the
setpoint arrived, once the witness has reported the stalls up to then.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
import zenoh

from control.errors import PrrsError
from control.plant import MujocoPlant, PlantConfig
from control.pose import Pose
from control.robot import Robot
from service.drives.setpoints import REENABLE_TOLERANCE, parse_setpoints
from service.drives.stalls import StallWitness, late_by_stall
from service.protocol import encode, keys
from service.realtime import realtime_thread

log = logging.getLogger("prrs.sim")


@dataclass(frozen=True)
class SimConfig:
    period: float = 1e-3  # feedback period [s]
    watchdog_timeout: float = 0.15  # [s] without a covering setpoint: brake
    start: Pose | None = None  # where the robot is when the node starts (default home)
    # How late setpoints are told late by host stalls: see service.drives.stalls.late_by_stall.
    stall_window: float = 0.020
    stall_recovery: float = 0.030
    stall_grace: float = 0.010


class SimulatedDrives:
    """The plant and its zenoh plumbing (see the module docstring)."""

    def __init__(
        self,
        robot: Robot,
        session: zenoh.Session,
        robot_id: str,
        config: SimConfig | None = None,
        plant_config: PlantConfig | None = None,
    ) -> None:
        self.robot, self.cfg = robot, config or SimConfig()
        base = plant_config or PlantConfig()
        pc = PlantConfig(**{**base.__dict__, "watchdog_timeout": self.cfg.watchdog_timeout})
        self.plant = MujocoPlant(robot, pc)
        # The drives' clock on the setpoints' 1 ms grid, as a drive synchronizes to its
        # master's distributed clock: a plant stepping at another phase plays each setpoint
        # up to half a period early or late (measured: ~100 µm of following error at
        # 0.5 m/s, against ~1 µm on the grid).
        t0 = math.ceil(time.monotonic() / self.cfg.period) * self.cfg.period
        self.plant.reset(self.cfg.start or robot.home, t0=t0)
        self.keys = keys(robot_id)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.rejected = 0
        self.late_samples = 0  # setpoints that arrived after their own timestamp
        self.late_in_host_stalls = 0  # of them, those a host stall explains
        self._late: list[tuple[float, float]] = []  # (due, arrived), not yet classified
        self.witness = StallWitness()
        self._gaps: deque[tuple[float, float]] = deque(maxlen=1000)  # (from, to) of _run's
        self._pub = session.declare_publisher(self.keys["feedback"])
        self._sub = session.declare_subscriber(self.keys["cmd"], self._on_cmd)
        self._thread = threading.Thread(target=self._run, name="prrs-sim", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._sub.undeclare()
        self.witness.close()

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        arrived = time.monotonic()
        try:
            batch, brake = parse_setpoints(sample.payload.to_bytes())
        except (KeyError, TypeError, ValueError) as exc:
            self.rejected += 1
            log.warning("malformed setpoints ignored: %s", exc)
            return
        with self._lock:
            self._late.extend((float(t), arrived) for t in batch.t[batch.t < arrived])
            if brake:  # the service's fault stop has ended: stand on the brakes
                if not self.plant.braked:
                    self.plant.brake("commanded by the service after its fault stop")
                    log.info("drives on their brakes at t = %.3f, as commanded", self.plant.now)
                return
            if self.plant.braked:
                meas = self.plant.measure()
                still = np.abs(batch.qd).max() == 0.0
                if not still or np.abs(batch.q[0] - meas.q).max() > REENABLE_TOLERANCE:
                    return  # a braked drive ignores motion until told to hold where it is
                pose = self.plant.pose()
                self.plant.reset((pose[0], pose[1]), t0=self.plant.now)
                log.info("drives re-enabled at t = %.3f", self.plant.now)
            try:
                self.plant.command(batch)
            except PrrsError as exc:
                self.rejected += 1
                log.warning("setpoints refused: %s", exc)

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

    def _stood_still(self, since: float) -> float:
        """How long this loop did not run since ``since`` [s] (its own gaps)."""
        return sum(b - max(a, since) for a, b in self._gaps if b > since)

    def _run(self) -> None:
        realtime_thread()
        next_t = last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now - last > self.cfg.period + 0.005:  # this loop was held up: note how long
                self._gaps.append((last + self.cfg.period, now))
            last = now
            with self._lock:
                target = next_t
                covered = self.plant.covered_until
                # The watchdog counts only time this loop ran: a real drive never stands
                # still, and while the whole machine does, no setpoint can come.
                patience = self.cfg.watchdog_timeout + self._stood_still(covered)
                if not self.plant.braked and covered < target < covered + patience:
                    target = max(self.plant.now, covered)  # wait for the late setpoints
                was_braked = self.plant.braked
                self.plant.advance(target)
                if self.plant.braked and not was_braked:
                    log.warning(
                        "drives braked at t = %.3f: %s", self.plant.now, self.plant.brake_reason
                    )
                self.plant.clear_history()
                self._classify_late(next_t)
                m = self.plant.measure()
                braked = self.plant.braked
                p, R = self.plant.pose()
            # Beyond the protocol's t, q, qd: the simulation's ground truth, for tests and
            # diagnostics (a real drive cannot know the platform pose).
            msg = {
                "t": m.t,
                "q": m.q.tolist(),
                "qd": m.qd.tolist(),
                "braked": braked,
                "late_samples": self.late_samples,
                "late_in_host_stalls": self.late_in_host_stalls,
                "host_stalls": self.witness.count,
                "host_stall_longest": self.witness.longest,
                "true_position": p.tolist(),
                "true_rotation": R.ravel().tolist(),
            }
            self._pub.put(encode(msg))
            next_t += self.cfg.period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.05:  # far behind (a stall): resynchronize instead of racing
                next_t = time.monotonic()
