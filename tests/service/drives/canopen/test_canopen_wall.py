"""The master's cycle on the wall clock (service/drives/canopen/wall_cycle.py): its own
thread at absolute instants, with the simulated devices on their virtual bus. These run
in real time, so they assert what the master does (its fault kinds, the controlwords the
devices saw, the recovery), never how well it kept time: that is bench_canopen's."""

from __future__ import annotations

import itertools
import os
import struct
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
import pytest

from control import load_robot
from control.plant import DriveSamples
from control.robot import Robot
from service.drives.canopen.bringup import BringUp
from service.drives.canopen.config import DrivesConfig, load_drives_config
from service.drives.canopen.device import SimulatedDrive
from service.drives.canopen.master import Cia402Master, CycleFeedback
from service.drives.canopen.master_bus import MasterBus
from service.drives.canopen.rack import DeviceRack, Injection
from service.drives.canopen.setpoint_inbox import SetpointInbox
from service.drives.canopen.wall_cycle import CycleTimes, WallCycle
from service.drives.cia402.statemachine import QUICK_STOP, State, state_of

_channels = itertools.count()
#: Wall time a test waits for what it expects [s]: long, for a slow shared machine.
PATIENCE = 20.0


@dataclass
class WallBench:
    robot: Robot
    cfg: DrivesConfig
    rack: DeviceRack
    bus: MasterBus
    master: Cia402Master
    inbox: SetpointInbox
    lock: threading.Condition
    cycle: WallCycle
    q0: np.ndarray
    heard: list[float | None] = field(default_factory=lambda: [None])
    feedback: list[CycleFeedback] = field(default_factory=list)
    _seen: int = 0  # feedback already looked at by wait_for

    def emit(self, fb: CycleFeedback, times: CycleTimes) -> None:
        with self.lock:
            self.feedback.append(fb)
            self.lock.notify_all()

    def latest(self) -> CycleFeedback:
        with self.lock:
            return self.feedback[-1]

    def wait_for(self, what: Callable[[CycleFeedback], bool], why: str) -> CycleFeedback:
        """The first feedback from now on for which ``what`` holds."""
        deadline = time.monotonic() + PATIENCE
        with self.lock:
            while time.monotonic() < deadline:
                new, self._seen = self.feedback[self._seen :], len(self.feedback)
                hit = next((f for f in new if what(f)), None)
                if hit is not None:
                    return hit
                self.lock.wait(0.1)
        raise AssertionError(f"no feedback in {PATIENCE} s: {why}")

    def now_t(self) -> float:
        """The cycle's time now (the feedback's t of the SYNC being prepared)."""
        return self.master.timing.sync_time(self.master.k)

    def put(self, q: Callable[[np.ndarray], np.ndarray], seconds: float, start: float) -> None:
        """The service's setpoints ``q(t)`` from ``start`` for ``seconds``, at once."""
        t = start + 1e-3 * np.arange(round(seconds / 1e-3))
        qs = q(t)
        qd = np.gradient(qs, 1e-3, axis=0) if len(t) > 1 else np.zeros_like(qs)
        if np.abs(qs - qs[0]).max() == 0.0:
            qd = np.zeros_like(qs)  # a hold at rest (what releases the brake)
        z = np.zeros_like(qs)
        for i in range(0, len(t), 100):  # in the service's 100 ms batches, as it sends them
            part = slice(i, i + 100)
            batch = DriveSamples(t=t[part], q=qs[part], qd=qd[part], qdd=z[part], tau_ff=z[part])
            with self.lock:
                self.inbox.put(batch, brake=False)
        self.heard[0] = time.monotonic()

    def hold(self, where: np.ndarray, seconds: float) -> None:
        """Hold still at ``where`` from a little before now (covering the SYNC being
        prepared, as the service's buffer always does)."""
        self.put(lambda t: np.tile(where, (len(t), 1)), seconds, self.now_t() - 0.02)

    def controlwords(self, node: int) -> list[int]:
        """Every controlword the devices saw for ``node`` (RPDO1's first two bytes)."""
        out = []
        for line in self.rack.log_lines():
            can_id, data = line.split()[-1].split("#")
            if int(can_id, 16) == 0x200 + node:
                out.append(struct.unpack_from("<H", bytes.fromhex(data))[0])
        return out


@pytest.fixture
def wall(request: pytest.FixtureRequest) -> Iterator[WallBench]:
    """The bench; parametrized indirectly, the late SYNCs' limit. The limits are otherwise
    far above what a loaded test machine makes by itself (a test of one kind of fault
    must not meet another first)."""
    late = getattr(request, "param", 50)
    robot = load_robot()
    cfg = load_drives_config().with_channel("virtual", f"prrs-wall-{os.getpid()}-{next(_channels)}")
    cfg = DrivesConfig(**{**cfg.__dict__, "lost_frames_limit": 50, "late_syncs_limit": late})
    devices = [SimulatedDrive(e.node_id, e.scaling, serial=1 + e.node_id) for e in cfg.drives]
    rack = DeviceRack(robot, devices, cfg.channel, clock=time.monotonic)
    rack.start()
    bus = MasterBus(cfg)
    reports = BringUp(bus, cfg, robot).run()
    master = Cia402Master(bus, cfg, [r.position for r in reports])
    master.enable()
    q0 = np.array([e.scaling.metres(r.position) for e, r in zip(cfg.drives, reports, strict=True)])
    inbox, lock = SetpointInbox(cfg.timing), threading.Condition()
    bench: WallBench

    def switches(k: int, here: np.ndarray) -> None:
        change = inbox.switch(k, here)
        if change is True:
            master.disable()
        elif change is False:
            master.enable()

    cycle = WallCycle(master, inbox, lock, q0, watchdog=0.02, max_lag=cfg.max_lag,
                      switches=switches, heard_service=lambda: bench.heard[0],
                      emit=lambda fb, times: bench.emit(fb, times))  # fmt: skip
    bench = WallBench(robot, cfg, rack, bus, master, inbox, lock, cycle, q0)
    cycle.start()
    bench.wait_for(lambda f: f.enabled, "all six enabled")
    try:
        yield bench
    finally:
        cycle.stop()
        bus.close()
        rack.close()


def test_an_underrun_is_a_quick_stop_and_a_hold_where_they_stand_recovers(
    wall: WallBench,
) -> None:
    wall.hold(wall.q0, 0.3)
    fb = wall.wait_for(lambda f: f.fault is not None, "the underrun")
    assert fb.fault is not None and fb.fault.kind == "underrun" and fb.fault.node is None
    assert "underrun" in fb.fault.describe()
    assert wall.master.faults["underrun"] == 1
    stopped = wall.wait_for(lambda f: f.t > fb.t and not f.enabled, "the drives stopped")
    assert wall.inbox.braked  # the brake stays on until a hold where they stand
    assert QUICK_STOP in wall.controlwords(1)  # the controlword's quick-stop command
    wall.wait_for(
        lambda f: (
            f.t > stopped.t and all(state_of(w) is State.SWITCH_ON_DISABLED for w in f.statuswords)
        ),
        "0x605A = 2: the quick stop ends in switch on disabled",
    )
    # the service's reset: a hold where they stand
    here = wall.latest().q
    wall.hold(here, 10.0)
    again = wall.wait_for(lambda f: f.t > stopped.t and f.enabled, "re-enabled")
    assert np.abs(again.q - here).max() < 5e-4  # nothing jumped (the PD loops sag a little)
    wall.wait_for(lambda f: f.t > again.t, "one more cycle")
    assert wall.master.fault is None and not wall.inbox.braked


@pytest.mark.parametrize("wall", [3], indirect=True)  # late SYNCs in a row: a fault
def test_late_syncs_are_counted_three_in_a_row_are_a_fault_and_a_reset_recovers(
    wall: WallBench,
) -> None:
    wall.hold(wall.q0, 10.0)
    k = wall.master.k + 25
    t_late = wall.master.timing.sync_time(k)
    before = wall.latest().counters["late_syncs"]  # a loaded host makes some late too
    wall.cycle.late_from(k, 3)  # sent past the window, for real
    fb = wall.wait_for(lambda f: f.t >= t_late + 0.012, "the late SYNCs' answers")
    assert fb.counters["late_syncs"] >= before + 3
    assert wall.master.fault is not None and wall.master.fault.kind == "sync_late"
    assert wall.master.faults["sync_late"] == 1
    # the service's stop and brake, then its reset
    wall.master.disable()
    off = wall.wait_for(lambda f: f.t > fb.t and not f.enabled, "disabled")
    wall.master.enable()
    on = wall.wait_for(lambda f: f.t > off.t and f.enabled, "re-enabled")
    wall.wait_for(lambda f: f.t > on.t, "one more cycle")
    assert wall.master.fault is None
    assert np.abs(on.q - wall.q0).max() < 1e-3


def test_a_lost_heartbeat_is_a_fault_of_its_own_kind_and_a_reset_recovers(
    wall: WallBench,
) -> None:
    wall.hold(wall.q0, 10.0)
    # node 4's heartbeat producer skips 5 beats (0.5 s); its TPDOs still come
    wall.rack.inject(Injection(time.monotonic() + 0.1, "lose_heartbeat", 4, 5))
    fb = wall.wait_for(lambda f: f.fault is not None, "the lost heartbeat")
    assert fb.fault is not None
    assert (fb.fault.kind, fb.fault.slider, fb.fault.node) == ("heartbeat_lost", 3, 4)
    assert fb.counters["heartbeat_lost"] == 1
    wall.master.disable()
    off = wall.wait_for(lambda f: f.t > fb.t + 0.6 and not f.enabled, "disabled, beats back")
    wall.master.enable()
    on = wall.wait_for(lambda f: f.t > off.t and f.enabled, "re-enabled")
    wall.wait_for(lambda f: f.t > on.t, "one more cycle")
    assert wall.master.fault is None and wall.master.faults["heartbeat_lost"] == 1


def test_a_host_stall_mid_move_makes_a_lag_and_nothing_jumps(wall: WallBench) -> None:
    # 40 mm in 0.4 s: 60 ms of it played at once would be 9 mm, past the drives' 6 mm
    # following-error window (a drive fault)
    target = wall.q0 + 0.04 * np.array([1, -1, 1, -1, 1, -1])
    start = wall.now_t() + 0.05

    def move(t: np.ndarray) -> np.ndarray:
        s = np.clip((t - start) / 0.4, 0.0, 1.0)[:, None]
        return wall.q0 + (target - wall.q0) * (3 * s**2 - 2 * s**3)

    wall.put(move, 3.0, wall.now_t() - 0.02)
    k = wall.master.k + round(0.25 / wall.master.timing.period)  # mid-move
    wall.cycle.stalls_at[k] = 0.06  # the cycle thread stands still 60 ms
    period = wall.master.timing.period  # what is left of a lag is the grid's phase
    end = wall.wait_for(lambda f: f.t > start + 1.0 and wall.cycle.counters.lag < period,
                        "the move's end, the lag dropped at rest")  # fmt: skip
    c = wall.cycle.counters
    assert c.host_stalls >= 1 and c.host_stall_longest >= 0.05
    assert c.lag_longest >= 0.04 and c.lag_dropped >= 1
    with wall.lock:
        seen = list(wall.feedback)
    assert all(f.fault is None for f in seen)  # no following-error fault: nothing jumped
    # arrived (without feedforward the drives' PD loops sag ~1 mm under the platform)
    assert np.abs(end.q - target).max() < 3e-3
