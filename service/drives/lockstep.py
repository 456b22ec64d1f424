"""``prrs sim --clock sim``: the simulated drives in lockstep, owning simulated time.

The drives advance the physics only over time their setpoints cover, and only up to the
time budget a runner gave them ("run until T", as ROS 2's ``SimulateSteps`` or FMI's
``doStep``): otherwise time stands still, so there is nothing to brake for when nobody
commands and no host is too slow (docs/clocks.md tells the background). Time starts at 0 on
the 1 ms grid; every step's measurement is folded into a SHA-256 of the feedback stream
(t, q, q̇ as float64): the same setpoints give bit-identical physics, whatever the host.

The measurements go out in frames, as the wall-clock drives send theirs: one
``{ns}/feedback`` message per ``frame`` of simulated time (20 ms), its samples in
``frame`` (``t``, ``q``, ``qd`` and the plant's true pose) and the last of them in ``t``,
``q``, ``qd``. Frames end on the simulated clock's grid of ``frame`` or at the time budget,
and a frame is stepped only once the setpoints cover all of it: so where frames end never
depends on when messages arrived, and neither does what the service decides at their
ends. The service keeps its setpoints two frames ahead (``sim_lookahead``), so the drives
step one frame while the service takes the one before: the two processes run side by side
instead of taking turns. (The contract lets a frame end before the grid: where a message
queued for a later time falls due, say.)

``{ns}/sim/reset`` starts a new world without a new process (a stack that serves many
tests): the plant at its start pose at rest, unbraked, its noise reseeded, its setpoints
dropped, at the next whole second of simulated time; the hash restarts there. Its first
feedback says ``"world_reset": true``, and the service starts over from it.

While time stands still the drives re-publish their last feedback (``"repeat": true``)
every 0.5 s of wall time: it tells a service that starts later where the sliders are,
and that the drives are alive. A dead service is found by the wall clock: with no
setpoint and no sign of life from the service for ``sim_timeout`` seconds while waiting
for setpoints, the drives brake and log it.
"""

from __future__ import annotations

import hashlib
import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from control.plant import PlantConfig
from control.pose import Pose
from control.robot import Robot
from service.drives.plant_drives import PlantDrives, parse_setpoints
from service.drives.sim_bodies import parse_reset
from service.drives.sim_budget import SimBudget
from service.protocol import (
    alive_who,
    answer,
    encode,
    encode_measured,
)

log = logging.getLogger("prrs.sim")

#: Wall-clock period of the liveness messages while time stands still [s].
ALIVE_PERIOD = 0.5
#: The same before the service was first heard: the feedback published at t = 0 went out
#: before anyone listened, and a service that connects waits for the next repeat to know
#: where the robot stands (its readiness); a 50 Hz repeat while a stack starts costs little.
UNHEARD_PERIOD = 0.02


@dataclass(frozen=True)
class LockstepConfig:
    period: float = 1e-3  # physics and feedback period [s]
    sim_timeout: float = 5.0  # [s] of wall time without a sign of the service: brake
    until: float | None = None  # initial time budget [s]; None runs freely
    pace: float = 0.0  # simulated seconds per wall second at most; 0: as fast as possible
    frame: float = 0.020  # feedback goes out once per frame of simulated time [s]
    start: Pose | None = None


class LockstepDrives(PlantDrives, SimBudget):
    """The plant behind six drives on the simulated clock (see the module docstring)."""

    log = log  # the logger of SimBudget's replies

    def __init__(
        self,
        robot: Robot,
        session: zenoh.Session,
        robot_id: str,
        config: LockstepConfig | None = None,
        plant_config: PlantConfig | None = None,
    ) -> None:
        self.cfg = config or LockstepConfig()
        # The drives never step past their setpoints here, so the plant's own watchdog
        # cannot trip on a gap; it stays for the overload protection only.
        super().__init__(robot, robot_id, plant_config, watchdog_timeout=1e9,
                         start=self.cfg.start, t0=0.0)  # fmt: skip
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._until = math.inf if self.cfg.until is None else float(self.cfg.until)
        self._covered = -math.inf  # end of the time the setpoints received cover [s]
        self._heard_service: float | None = None  # wall time; None: no service yet
        self._hash = hashlib.sha256()
        self.steps = 0
        self._origin = 0.0  # where this world's time began [s] (a reset moves it on)
        self._start = self.cfg.start or robot.home
        self._last_msg: dict[str, Any] = {}
        block = zenoh.CongestionControl.BLOCK  # lockstep: a lost message would stop time
        self._pub = session.declare_publisher(self.keys["feedback"], congestion_control=block)
        self._pub_alive = session.declare_publisher(self.keys["alive"])
        self._entities: list[Any] = [
            session.declare_subscriber(self.keys["cmd"], self._on_cmd),
            session.declare_subscriber(self.keys["alive"], self._on_alive),
            session.declare_queryable(self.keys["sim_run"], self._on_run),
            session.declare_queryable(self.keys["sim_reset"], self._on_reset),
        ]
        self._thread = threading.Thread(target=self._run, name="prrs-sim", daemon=True)

    # ---- lifecycle -------------------------------------------------------------------

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        self._thread.join(timeout=2.0)
        for e in self._entities:
            e.undeclare()

    @property
    def now(self) -> float:
        return self.plant.now

    def digest(self) -> str:
        with self._cond:
            return self._hash.hexdigest()

    # ---- inputs ----------------------------------------------------------------------

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        try:
            batch, brake = parse_setpoints(sample.payload.to_bytes())
        except (KeyError, TypeError, ValueError) as exc:
            self.malformed(exc)
            return
        with self._cond:
            self._heard_service = time.monotonic()
            if len(batch.t) and batch.t[-1] < self._origin:
                return  # sent for the world before a reset, and come late: not for this one
            if len(batch.t):
                self._covered = max(self._covered, float(batch.t[-1]) + self.cfg.period)
            if self.accepts(batch, brake):
                self.play(batch)
            self._cond.notify_all()

    def _on_alive(self, sample: zenoh.Sample) -> None:
        if alive_who(sample.payload.to_bytes()) == "service":
            with self._cond:
                self._heard_service = time.monotonic()

    def _on_reset(self, query: zenoh.Query) -> None:
        answer(query, self.keys["sim_reset"], self._reset_world, log)

    def _reset_world(self, raw: bytes) -> dict[str, Any]:
        """``{}``: a new world at the next whole second (see the module docstring); the
        reply is the report of the new world."""
        parse_reset(raw)
        with self._cond:
            return self.new_world()

    def new_world(self) -> dict[str, Any]:
        """Start the world over (under the lock; the module docstring says how) and
        publish its first feedback; returns the report. Time goes on: the budget a runner
        gave stays, so nothing moves until it raises it past the new origin."""
        plant = self.plant
        self._origin = math.floor(plant.now + 1e-9) + 1.0
        plant.reset(self._start, t0=self._origin)
        self._covered = -math.inf
        self._hash = hashlib.sha256()
        self.steps = 0
        m = plant.measure()
        p, R = plant.pose()
        self._publish(np.array([m.t]), m.q[None], m.qd[None], p[None], R[None],
                      world_reset=True)  # fmt: skip
        log.info("a new world at t = %.3f", plant.now)
        self._cond.notify_all()
        return self._report()

    def _short_of_budget(self) -> bool:
        return self.plant.now < self._until - 1e-9

    def _report(self) -> dict[str, Any]:
        p, R = self.plant.pose()
        return {
            "ok": True,
            "clock": "sim",
            "t": self.plant.now,
            "origin": self._origin,
            "until": None if math.isinf(self._until) else self._until,
            "steps": self.steps,
            "feedback_sha256": self._hash.hexdigest(),
            "braked": self.plant.braked,
            "brake_reason": self.plant.brake_reason,
            "true_position": p.tolist(),
            "true_rotation": R.ravel().tolist(),
        }

    # ---- time ------------------------------------------------------------------------

    def _frame_end(self) -> float:
        """Where the next frame ends (under the lock): the next point of the frame grid or
        the budget, whichever comes first."""
        dt, now = self.cfg.period, self.plant.now
        per_frame = max(1, round(self.cfg.frame / dt))
        k = round(now / dt)  # the step now is, on the 1 ms grid from 0
        return min((k // per_frame + 1) * per_frame * dt, self._until)

    def _frame_steps(self) -> int:
        """The steps of the next frame when all of it may run now, else 0 (under the lock):
        only once the setpoints cover all of it (a braked drive holds on its brake: time
        is the budget's alone)."""
        dt, now = self.cfg.period, self.plant.now
        end = self._frame_end()
        n = math.floor((end - now) / dt + 1e-6) if end > now else 0
        if n == 0 or (not self.plant.braked and self._waiting_for_setpoints()):
            return 0
        return n

    def _waiting_for_setpoints(self) -> bool:
        """Whether the budget would let the next frame run but the setpoints do not yet
        cover it (under the lock; also before any setpoint came)."""
        end = self._frame_end()
        return end > self.plant.now + 0.5 * self.cfg.period and self._covered < end - 1e-9

    def _publish(self, t: np.ndarray, q: np.ndarray, qd: np.ndarray, p: np.ndarray,
                 R: np.ndarray, *, world_reset: bool = False) -> None:  # fmt: skip
        """One frame: the samples t (n,), q, q̇ (n, 6) and the true pose p (n, 3), R (n, 3,
        3), oldest first; each folded into the hash. ``world_reset``: the first feedback
        of a new world (said once: its repeats do not say it)."""
        self._hash.update(np.column_stack([t, q, qd]).astype(np.float64).tobytes())
        last = {
            "t": float(t[-1]),
            "q": q[-1].tolist(),
            "qd": qd[-1].tolist(),
            "braked": self.plant.braked,
            "clock": "sim",
            "true_position": p[-1].tolist(),
            "true_rotation": R[-1].ravel().tolist(),
        }
        frame = {
            "t": t.tolist(),
            "q": q.tolist(),
            "qd": qd.tolist(),
            "true_position": p.tolist(),
            "true_rotation": R.reshape(-1, 9).tolist(),
        }
        self._last_msg = last
        marks = {"world_reset": True} if world_reset else {}
        self._pub.put(encode_measured({**last, **marks, "frame": frame}, q, qd))

    def _run(self) -> None:
        plant, dt = self.plant, self.cfg.period
        with self._cond:
            m = plant.measure()
            p, R = plant.pose()
            self._publish(np.array([m.t]), m.q[None], m.qd[None], p[None], R[None])  # t = 0
        wall0, sim0 = time.monotonic(), plant.now
        last_alive = time.monotonic()
        while not self._stop.is_set():
            with self._cond:
                n = self._frame_steps()
                if n == 0:
                    period = UNHEARD_PERIOD if self._heard_service is None else ALIVE_PERIOD
                    waited = self._cond.wait(period)
                    if not waited or time.monotonic() - last_alive >= period:
                        last_alive = time.monotonic()
                        self._alive()
                    wall0, sim0 = time.monotonic(), plant.now  # pace from here on
                    continue
                was_braked = plant.braked
                trace = plant.advance(plant.now + n * dt, loop_errors=False)
                plant.clear_history()
                self.steps += n
                # Row j of the trace is the state at the start of step j; row 0 went out
                # already, as the state the previous frame ended in: this frame is rows
                # 1..n−1 and the measurement now.
                m = plant.measure()
                p, R = plant.pose()
                self._publish(
                    np.append(trace.t[1:n], m.t),
                    np.vstack([trace.q[1:n], m.q[None]]),
                    np.vstack([trace.qd[1:n], m.qd[None]]),
                    np.vstack([trace.position[1:n], p[None]]),
                    np.concatenate([trace.rotation[1:n], R[None]]),
                )
                self._cond.notify_all()  # for a runner waiting for its budget
                if plant.braked and not was_braked:
                    log.warning("drives braked at t = %.3f: %s", plant.now, plant.brake_reason)
            if self.cfg.pace > 0:
                ahead = (plant.now - sim0) / self.cfg.pace - (time.monotonic() - wall0)
                if ahead > 0:
                    time.sleep(ahead)

    def _alive(self) -> None:
        """While time stands still (under the lock): repeat the last feedback, say we are
        alive, and brake if the service has been silent too long while we wait for it
        (one that never was has not died: the service may still be starting)."""
        if self._heard_service is None:  # no service yet: nothing has died
            return self._repeat()
        waiting_for_service = self._waiting_for_setpoints()
        silent = time.monotonic() - self._heard_service
        if waiting_for_service and silent > self.cfg.sim_timeout and not self.plant.braked:
            self.plant.brake(f"no setpoint and no sign of the service for {silent:.1f} s")
            log.warning("drives braked at t = %.3f: %s", self.plant.now, self.plant.brake_reason)
            self._last_msg = {**self._last_msg, "braked": True}
        self._repeat()

    def _repeat(self) -> None:
        if self._last_msg:
            self._pub.put(encode({**self._last_msg, "repeat": True}))
        self._pub_alive.put(encode({"who": "drives", "t": self.plant.now}))
