"""Six simulated CiA 402 drives on one python-can ``virtual`` bus, driving the MuJoCo
plant as the simulated drives of ``prrs sim`` do.

One receive thread takes every frame in bus order, so the devices see exactly what a
bus would carry, in order. At each SYNC every live drive answers (TPDOs sampled at the
SYNC instant, EMCY, heartbeat when due), then the plant steps one cycle with each
drive's 1 ms CSP demand, and the lockstep link says the cycle is done. The plant has
one brake for all six sliders: while any drive is not operation enabled the plant
stands on its brakes, and it re-enables where it stands once all six are again.

Faults are injected at a simulated time (:meth:`DeviceRack.inject`): a node that dies
(silent from then on), a drive fault with its code, lost TPDOs, a heartbeat that stops
(the node still answers SYNC: its heartbeat producer failed). Every frame is logged
candump-style (:meth:`DeviceRack.log_lines`).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass

import can
import numpy as np

from control.plant import DriveSamples, MujocoPlant, PlantConfig
from control.pose import Pose
from control.robot import Robot
from service.drives.canopen.deadline import CYCLE_PRIORITY
from service.drives.canopen.device import Frame, SimulatedDrive
from service.drives.canopen.lockstep_link import LockstepLink
from service.drives.canopen.sdo_server import answer
from service.drives.cia402 import objects as ob
from service.realtime import realtime_thread

log = logging.getLogger("prrs.canopen.sim")

#: Kinds of injected faults.
INJECTIONS = ("die", "fault", "lose_tpdos", "lose_heartbeat")


@dataclass(frozen=True)
class Injection:
    at: float  # [s] at the first SYNC at or after it: simulated time, or on the wall
    # clock the host's CLOCK_MONOTONIC (the feedback's time, give or take the lag)
    kind: str  # one of INJECTIONS
    node_id: int
    code: int = 0  # "fault": the error code (0: 0x1000, generic); "lose_tpdos": how many (0: 1)
    # "lose_heartbeat": the heartbeats left out (0: all from then on)


@dataclass(frozen=True)
class LoggedFrame:
    t: float  # [s] simulated time
    can_id: int
    data: bytes

    def candump(self, channel: str) -> str:
        return f"({self.t:012.6f}) {channel} {self.can_id:03X}#{self.data.hex().upper()}"


class DeviceRack:
    def __init__(
        self,
        robot: Robot,
        drives: list[SimulatedDrive],
        channel: str,
        *,
        plant_config: PlantConfig | None = None,
        start: Pose | None = None,
        link: LockstepLink | None = None,
        clock: Callable[[], float] | None = None,
        log_frames: bool = True,
    ) -> None:
        self.drives = {d.node_id: d for d in drives}
        self.order = [d.node_id for d in drives]  # slider i is drives[i]
        self.channel = channel
        self.link = link or LockstepLink()
        # Heartbeats run on this clock: simulated time by default, the host's on the wall
        # clock (where a host that stands still skips SYNCs, and so plant time).
        self._clock = clock
        base = plant_config or PlantConfig()
        # Time never passes here without setpoints, so the plant's own watchdog cannot
        # trip on a gap; it stays for the overload protection only.
        self.plant = MujocoPlant(robot, PlantConfig(**{**base.__dict__, "watchdog_timeout": 1e9}))
        self.plant.reset(start or robot.home, t0=0.0)
        self.plant.brake("the drives are not enabled")
        self._sense()
        self.sync_pose = self.plant.pose()  # the true pose at the latest SYNC
        # Every frame, for tests and --candump; off for long wall-clock runs, where the
        # list grew by 1750 objects a second and the garbage collector's passes over it
        # held the cycle thread up.
        self.log_frames = log_frames
        self.frames: list[LoggedFrame] = []
        self.sent = 0
        self.syncs = 0
        self.master_node_id: int | None = None
        self._injections: list[Injection] = []
        self._lock = threading.Lock()
        self._bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="prrs-canopen-devices", daemon=True)

    # ---- lifecycle ---------------------------------------------------------------------

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        """Stop, after taking every frame already sent (a master's last words, such as
        NMT pre-operational at Ctrl-C, are on the bus before it closes ours)."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        while (msg := self._bus.recv(timeout=0.0)) is not None:
            if not (msg.is_error_frame or msg.is_remote_frame):
                with self._lock:
                    self._frame(msg.arbitration_id, bytes(msg.data))
        self._bus.shutdown()

    def inject(self, injection: Injection) -> None:
        if injection.kind not in INJECTIONS:
            raise ValueError(f"injection kind {injection.kind!r}: expected one of {INJECTIONS}")
        if injection.node_id not in self.drives:
            raise ValueError(f"injection node {injection.node_id}: no such simulated drive")
        with self._lock:
            self._injections.append(injection)

    def new_world(self, start: Pose, t0: float, sync: int) -> None:
        """A new world (``{ns}/sim/reset``): the plant at ``start`` at rest at time ``t0``,
        every drive powered off and on again (the master brings them up anew), nothing
        injected; the next SYNC is number ``sync``."""
        with self._lock:
            self._injections = []
            self.plant.reset(start, t0=t0)
            self.plant.brake("the drives are not enabled")
            for d in self.drives.values():
                d.dead, d.lose_tpdos, d.persistent_fault = False, 0, None
                d.lose_heartbeats = 0
                d.reset()
            self._sense()
            self.sync_pose = self.plant.pose()
            self.syncs = sync

    def log_lines(self, channel: str = "vcan0") -> list[str]:
        with self._lock:
            return [f.candump(channel) for f in self.frames]

    # ---- the bus -------------------------------------------------------------------------

    def _run(self) -> None:
        if self._clock is not None:
            # The wall clock: these stand for the drives' own hardware, which a busy host
            # does not hold up; at a normal priority they answered SYNC behind every
            # other process and the master counted their TPDOs lost.
            realtime_thread(CYCLE_PRIORITY)
        while not self._stop.is_set():
            msg = self._bus.recv(timeout=0.1)
            if msg is None or msg.is_error_frame or msg.is_remote_frame:
                continue
            try:
                with self._lock:
                    self._frame(msg.arbitration_id, bytes(msg.data))
            except Exception:  # a bug in a device: say it, keep the bus running
                log.exception("simulated device failed on frame %03X", msg.arbitration_id)

    def _send(self, frames: list[Frame]) -> None:
        for can_id, data in frames:
            if self.log_frames:
                self.frames.append(LoggedFrame(self.plant.now, can_id, data))
            self._bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
            self.sent += 1

    def now(self) -> float:
        return self.plant.now if self._clock is None else self._clock()

    def _frame(self, can_id: int, data: bytes) -> None:
        if self.log_frames:
            self.frames.append(LoggedFrame(self.plant.now, can_id, data))
        t = self.now()
        if can_id == 0x000 and len(data) == 2:
            for nid in self.order:
                if data[1] in (0, nid) and not self.drives[nid].dead:
                    self._send(self.drives[nid].nmt_command(data[0]))
        elif can_id == 0x080:
            self._sync()
            return  # the link was told by the SYNC
        elif 0x601 <= can_id <= 0x67F:
            d = self.drives.get(can_id - 0x600)
            if d is not None and not d.dead:
                self._send([(0x580 + d.node_id, answer(d, data))])
        elif 0x701 <= can_id <= 0x77F and len(data) == 1:
            for d in self.drives.values():
                d.master_heartbeat(can_id - 0x700, t)
        else:
            for d in self.drives.values():
                n = d.rpdo_number(can_id)
                if n is not None and not d.dead:
                    d.receive_rpdo(n, data)
        self.link.update_sent(self.sent)

    # ---- SYNC: the devices answer, the plant steps one cycle ---------------------------

    def _due(self, t: float) -> None:
        due = [i for i in self._injections if i.at <= t + 1e-9]
        self._injections = [i for i in self._injections if i.at > t + 1e-9]
        for inj in due:
            d = self.drives[inj.node_id]
            log.warning("injected at t = %.3f: %s on node %d", t, inj.kind, inj.node_id)
            if inj.kind == "die":
                d.dead = True
            elif inj.kind == "fault":
                d.inject_fault(inj.code or ob.ERR_GENERIC)
            elif inj.kind == "lose_heartbeat":
                d.lose_heartbeats = inj.code or -1
            else:
                d.lose_tpdos += inj.code or 1

    def _sync(self) -> None:
        plant = self.plant
        t = plant.now
        self._due(self.now())
        beat = self.now()
        m = plant.measure()
        self.sync_pose = plant.pose()
        out: list[Frame] = []
        for i, nid in enumerate(self.order):
            d = self.drives[nid]
            if d.dead:
                continue
            d.check_master(beat)
            out += d.on_sync(t, float(m.q[i]), float(m.qd[i]))
            out += d.emcy_pending
            d.emcy_pending = []
            out += d.heartbeat_due(beat)
        self._send(out)
        self._step(m.q)
        self.link.done(self.syncs, self.sent)
        self.syncs += 1

    def _step(self, q: np.ndarray) -> None:
        """One cycle of the plant (0x1006 of the first drive), with the CSP demands."""
        first = self.drives[self.order[0]]
        period = first.value(ob.SYNC_PERIOD) * 1e-6
        steps = round(period / self.plant.config.timestep)
        if steps < 1:
            return
        plant = self.plant
        live = [self.drives[n] for n in self.order]
        if all(d.operating and not d.dead for d in live):
            if plant.braked:
                pose = plant.pose()
                plant.reset((pose[0], pose[1]), t0=plant.now)
            demands = [d.demand(float(q[i]), steps) for i, d in enumerate(live)]
            dt = plant.config.timestep
            qs = np.array([dm[0] for dm in demands]).T  # (steps, 6)
            qd = np.tile([dm[1] for dm in demands], (steps, 1))
            tau = np.tile([dm[2] for dm in demands], (steps, 1))
            t = plant.now + dt * np.arange(steps, dtype=np.float64)
            plant.command(DriveSamples(t=t, q=qs, qd=qd, qdd=np.zeros_like(qs), tau_ff=tau))
        elif not plant.braked:
            off = [n for n in self.order if not self.drives[n].operating or self.drives[n].dead]
            plant.brake(f"drives {off} not operation enabled")
        plant.advance(plant.now + steps * plant.config.timestep, loop_errors=False)
        plant.clear_history()
        self._sense()

    def _sense(self) -> None:
        m = self.plant.measure()
        for i, nid in enumerate(self.order):
            self.drives[nid].sense(float(m.q[i]), float(m.qd[i]))
