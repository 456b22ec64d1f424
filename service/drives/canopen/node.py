"""``prrs canopen``: the CiA 402 master as the service's drive node.

Towards the service it is a drive node like ``prrs sim``: it takes ``{ns}/cmd``,
publishes ``{ns}/feedback`` (one sample per SYNC, stamped with the SYNC's time, in
frames: ``sim_frame_cycles`` cycles a message on the simulated clock, ``frame_cycles``
on the wall clock) and ``{ns}/alive``, and on the simulated clock hosts
``{ns}/sim/run``. Towards the bus it is the master of :mod:`.bringup` and
:mod:`.master`. With ``simulate`` the six drives are :mod:`.rack`'s simulated devices on
a python-can ``virtual`` bus in this process; the master's code is the one that would
talk to real drives.

On the simulated clock the node hands out time in cycles, a frame at a time: a frame
runs once the service's setpoints cover the position every one of its cycles latches
(``t_k`` + lead) and the runner's budget has reached its cycles; frames end on a grid of
cycles or at the budget, so where they end never depends on when messages arrived. The
setpoints are taken at the SYNC instants. The service's brake (``"brake": true``)
disables operation from the first SYNC at or after the batch that carries it; a batch
that holds still where the drives stand re-enables them (after a fault: a fault reset
first), all six in one SYNC. Every feedback sample (t, q, q̇ as float64) is folded into
``feedback_sha256``, as ``prrs sim --clock sim`` does.

On the wall clock the cycle is :mod:`.wall_cycle`'s thread; this node's publishing
thread takes its feedback off it, reads a fault's error code by SDO where the drive sent
no EMCY, tells late SYNCs and lost TPDOs made by host stalls (a witness process sees
those, :mod:`service.drives.stalls`) from the rest, and publishes the counts.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import threading
import time
from array import array
from collections import deque
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from control.errors import InvalidRequestError, PrrsError, number_in_range
from control.plant import PlantConfig
from control.pose import Pose
from control.robot import Robot
from service.drives.canopen.bringup import BringUp, DriveReport
from service.drives.canopen.config import DrivesConfig
from service.drives.canopen.deadline import helper_thread
from service.drives.canopen.device import SimulatedDrive
from service.drives.canopen.lockstep_link import LockstepLink
from service.drives.canopen.master import Cia402Master, CycleFeedback
from service.drives.canopen.master_bus import MasterBus
from service.drives.canopen.rack import INJECTIONS, DeviceRack, Injection
from service.drives.canopen.setpoint_inbox import SetpointInbox
from service.drives.canopen.wall_cycle import CycleTimes, WallCycle, in_stalls
from service.drives.cia402.statemachine import state_of
from service.drives.plant_drives import parse_setpoints
from service.drives.sim_bodies import MAX_SIM_TIME, parse_reset
from service.drives.sim_budget import SimBudget
from service.drives.stalls import StallWitness
from service.protocol import (
    alive_who,
    answer,
    decode_body,
    encode,
    encode_measured,
    keys,
)
from service.realtime import freeze_heap

log = logging.getLogger("prrs.canopen")

#: Wall-clock period of the liveness messages while time stands still [s].
ALIVE_PERIOD = 0.5
#: Injections the master does itself: a SYNC sent late (on the wall clock really late,
#: past the window; CODE how many in a row), the wall clock's cycle thread standing
#: still (CODE [ms]).
MASTER_INJECTIONS = ("late_sync", "stall")
#: Wall clock: a late SYNC or a lost TPDO is told to be a host stall's once the witness
#: has reported the stalls up to then [s].
CLASSIFY_AFTER = 0.1


@dataclass(frozen=True)
class CanopenNodeConfig:
    clock: str = "sim"  # "sim": the node hands out time in cycles; "wall": real time
    simulate: bool = True  # the simulated devices on a virtual bus
    sim_timeout: float = 5.0  # [s] of wall time without a sign of the service: brake
    watchdog: float = 0.02  # wall clock: the setpoints run out this long: disable
    frame_cycles: int = 5  # wall clock: cycles per feedback message (20 ms)
    # Sim clock: cycles per feedback message (20 ms, as prrs sim's frames). The service
    # keeps its setpoints 45 ms ahead (ServiceConfig.sim_lookahead): a frame and the next
    # (their targets one cycle further still) are covered when the service takes the
    # one before, so the two processes run side by side instead of taking turns.
    sim_frame_cycles: int = 5
    until: float | None = None  # initial time budget [s]; None runs freely
    start: Pose | None = None
    candump: str | None = None  # write every frame candump-style here at the end
    injections: tuple[Injection, ...] = field(default_factory=tuple)


class CanopenDrives(SimBudget):
    """See the module docstring. Construction brings the drives up (raises
    :class:`~service.drives.canopen.errors.BringUpError`); :meth:`start` runs the cycle."""

    log = log  # the logger of SimBudget's replies

    def __init__(
        self,
        robot: Robot,
        session: zenoh.Session,
        robot_id: str,
        drives: DrivesConfig,
        config: CanopenNodeConfig | None = None,
        plant_config: PlantConfig | None = None,
    ) -> None:
        self.cfg = config or CanopenNodeConfig()
        self.robot = robot
        self.keys = keys(robot_id)
        self.rack: DeviceRack | None = None
        self.link: LockstepLink | None = None
        if self.cfg.clock == "sim" and not self.cfg.simulate:
            raise InvalidRequestError(
                "the simulated clock needs the simulated drives (--simulate): real drives "
                "run on the wall clock",
                field="simulate",
            )
        if self.cfg.simulate:
            # a channel of this process alone: python-can's virtual bus never leaves it
            drives = drives.with_channel("virtual", f"prrs-canopen-{robot_id}-{os.getpid()}")
            self.link = LockstepLink() if self.cfg.clock == "sim" else None
            devices = [
                SimulatedDrive(e.node_id, e.scaling, serial=0x5000 + e.node_id)
                for e in drives.drives
            ]
            wall = time.monotonic if self.cfg.clock == "wall" else None
            logged = wall is None or self.cfg.candump is not None
            self.rack = DeviceRack(robot, devices, drives.channel, plant_config=plant_config,
                                   start=self.cfg.start, link=self.link, clock=wall,
                                   log_frames=logged)  # fmt: skip
            for inj in self.cfg.injections:
                if inj.kind not in MASTER_INJECTIONS:  # the master's, below
                    self.rack.inject(inj)
            self.rack.start()
        self.drives_cfg = drives
        self.timing = drives.timing
        self.bus = MasterBus(drives)
        try:
            self.reports: list[DriveReport] = BringUp(self.bus, drives, robot).run()
        except PrrsError:
            self._close_bus()
            raise
        self.master = Cia402Master(
            self.bus, drives, [r.position for r in self.reports], link=self.link
        )
        self.master.enable()
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._inbox = SetpointInbox(self.timing)
        self._until = math.inf if self.cfg.until is None else float(self.cfg.until)
        self._heard_service: float | None = None
        self._hash = hashlib.sha256()
        self._last: CycleFeedback | None = None
        self._last_msg: dict[str, Any] = {}
        self._superseded: tuple[float, float] | None = None  # (first t, arrived)
        self.wall: WallCycle | None = None  # the wall clock's cycle (below)
        self.rejected = 0
        self.failure: dict[str, Any] | None = None  # why the cycle stopped, if it did
        self._reset_asked = self._reset_done = 0  # new worlds asked for, and made
        self._origin = 0.0  # where this world's time began
        block = zenoh.CongestionControl.BLOCK  # lockstep: a lost message would stop time
        self._pub = session.declare_publisher(self.keys["feedback"], congestion_control=block)
        self._pub_alive = session.declare_publisher(self.keys["alive"])
        self._entities: list[Any] = [
            session.declare_subscriber(self.keys["cmd"], self._on_cmd),
            session.declare_subscriber(self.keys["alive"], self._on_alive),
            session.declare_queryable(self.keys["sim_run"] + "/inject", self._on_inject),
        ]
        if self.cfg.clock == "sim":
            self._entities.append(session.declare_queryable(self.keys["sim_run"], self._on_run))
            self._entities.append(session.declare_queryable(self.keys["sim_reset"], self._on_reset))
        if self.cfg.clock == "wall":
            self.bus.realtime_receiver()
            self._witness = StallWitness()
            self._fbq: deque[tuple[CycleFeedback, CycleTimes, Any]] = deque()
            self._events: list[tuple[str, float, float, float, int]] = []  # to classify
            self.in_host_stalls = {"late_syncs": 0, "lost_frames": 0}
            # |SYNC-to-SYNC time − period| of every pair of SYNCs sent [s], and its summary
            self._jitter: array[float] = array("d")
            self._last_sent: float | None = None
            self.sync_jitter: dict[str, float] = {}
            pairs = zip(self.drives_cfg.drives, self.reports, strict=True)
            self.wall = WallCycle(
                self.master, self._inbox, self._cond,
                np.array([e.scaling.metres(r.position) for e, r in pairs]),
                watchdog=self.cfg.watchdog, max_lag=drives.max_lag,
                switches=self._wall_switches, heard_service=lambda: self._heard_service,
                emit=self._emit,
            )  # fmt: skip
        for inj in self.cfg.injections:
            if inj.kind in MASTER_INJECTIONS:
                self._inject_master(inj.kind, inj.at, inj.code)
        if self.wall is not None:
            freeze_heap()  # a full collection over the start-up's objects stalls the cycle
        run = self._run if self.cfg.clock == "sim" else self._publish_wall
        self._thread = threading.Thread(target=run, name="prrs-canopen", daemon=True)

    # ---- lifecycle ---------------------------------------------------------------------

    def start(self) -> None:
        if self.wall is not None:
            self.wall.start()
        self._thread.start()

    def close(self) -> None:
        """Stop the cycle; disable the drives and set them pre-operational."""
        if self.wall is not None:
            self.wall.stop()
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        self._thread.join(timeout=5.0)
        if self.wall is not None:
            self._witness.close()
        for e in self._entities:
            e.undeclare()
        try:
            self.master.shutdown()
        except PrrsError as exc:
            log.warning("shutting the drives down: %s", exc)
        self._close_bus()

    def _close_bus(self) -> None:
        self.bus.close()
        if self.rack is not None:
            self.rack.close()
            if self.cfg.candump:
                Path(self.cfg.candump).write_text("\n".join(self.rack.log_lines()) + "\n")

    def digest(self) -> str:
        with self._cond:
            return self._hash.hexdigest()

    # ---- inputs ----------------------------------------------------------------------------

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        if self.wall is not None:
            helper_thread()
        try:
            batch, brake = parse_setpoints(sample.payload.to_bytes())
        except (KeyError, TypeError, ValueError) as exc:
            self.rejected += 1
            log.warning("malformed setpoints ignored: %s", exc)
            return
        with self._cond:
            self._heard_service = time.monotonic()
            covered = self._inbox.buffer.covered_index * self.timing.dt
            if len(batch.t) and float(batch.t[0]) < covered - 0.5 * self.timing.dt:
                # it replaces setpoints already buffered (a stop, a retarget): when it came
                self._superseded = (float(batch.t[0]), self._heard_service)
            self._inbox.put(batch, brake)
            self._cond.notify_all()

    def _on_alive(self, sample: zenoh.Sample) -> None:
        if self.wall is not None:
            helper_thread()
        if alive_who(sample.payload.to_bytes()) == "service":
            with self._cond:
                self._heard_service = time.monotonic()

    def _on_reset(self, query: zenoh.Query) -> None:
        answer(query, self.keys["sim_reset"], self._reset_world, log)

    def _reset_world(self, raw: bytes) -> dict[str, Any]:
        """``{}``: a new world at the next whole second (``{ns}/sim/reset``, as ``prrs sim``
        has it): the plant at its start pose at rest, the drives powered off and on and
        brought up anew, the setpoints dropped, the hash restarted. The cycle's thread
        does it between frames; the reply is the new world's report."""
        parse_reset(raw)
        with self._cond:
            self._reset_asked += 1
            asked = self._reset_asked
            self._cond.notify_all()
            if not self._cond.wait_for(lambda: self._reset_done >= asked, 30.0):
                raise InvalidRequestError("the drives did not start a new world in 30 s")
            return self._report()

    def _new_world(self) -> None:
        """On the cycle's thread, between frames (see :meth:`_on_reset`)."""
        assert self.rack is not None and self._last is not None
        origin = math.floor(self._last.t + 1e-9) + 1.0
        k0 = round(origin / self.timing.period)
        self.rack.new_world(self.cfg.start or self.robot.home, origin, k0)
        self.reports = BringUp(self.bus, self.drives_cfg, self.robot).run()
        with self._cond:
            self.master = Cia402Master(self.bus, self.drives_cfg,
                                       [r.position for r in self.reports], link=self.link,
                                       first_sync=k0)  # fmt: skip
            self.master.enable()
            self._inbox = SetpointInbox(self.timing)
            self._hash = hashlib.sha256()
            self._origin = origin
        pairs = zip(self.drives_cfg.drives, self.reports, strict=True)
        q0 = np.array([e.scaling.metres(r.position) for e, r in pairs])
        self._frame([(q0, np.zeros(6))], world_reset=True)  # enabled where they stand
        log.info("a new world at t = %.3f", origin)

    def _on_inject(self, query: zenoh.Query) -> None:
        answer(query, self.keys["sim_run"] + "/inject", self._inject, log)

    def _inject(self, raw: bytes) -> dict[str, Any]:
        """A fault injected into the simulated drives (tests): ``{"at": T, "kind": KIND,
        "node": N, "code": C}``, KIND one of die, fault, lose_tpdos, lose_heartbeat,
        late_sync, stall."""
        body = decode_body(raw)
        if not isinstance(body, dict) or set(body) - {"at", "kind", "node", "code"}:
            raise InvalidRequestError('expected {"at", "kind", "node", "code"}', field="body")
        at = number_in_range(body.get("at", 0.0), 0.0, MAX_SIM_TIME, "at", unit="s")
        kind = body.get("kind")
        if kind in MASTER_INJECTIONS:
            code = body.get("code", 1 if kind == "late_sync" else 50)
            if isinstance(code, bool) or not isinstance(code, int) or not 1 <= code <= 1000:
                raise InvalidRequestError("code: expected an integer in [1, 1000]", field="code")
            if kind == "stall" and self.wall is None:
                raise InvalidRequestError(
                    "stall: the cycle thread stands still on the wall clock only", field="kind"
                )
            self._inject_master(kind, at, code)
        elif kind in INJECTIONS and self.rack is not None:
            code = body.get("code", 0x1000 if kind == "fault" else 1)
            try:  # a node or code that is no integer, or no such drive
                self.rack.inject(Injection(at, kind, int(body.get("node", 0)), int(code)))
            except (ValueError, TypeError) as exc:
                raise InvalidRequestError(f"body: {exc}") from None
        else:
            raise InvalidRequestError(
                f"kind: expected one of {[*INJECTIONS, *MASTER_INJECTIONS]}", field="kind"
            )
        return {"ok": True}

    def _inject_master(self, kind: str, at: float, code: int) -> None:
        """``late_sync``: the ``code`` SYNCs from the one at or after ``at`` [s, the
        feedback's time] go out late; ``stall``: the cycle thread stands still ``code``
        ms at that SYNC."""
        k = math.ceil(at / self.timing.period - 1e-9)
        if kind == "late_sync" and self.wall is not None:
            self.wall.late_from(k, max(code, 1))
            return
        with self._cond:
            if kind == "late_sync":
                self.master.late_at.update(range(k, k + max(code, 1)))
            elif self.wall is not None:
                self.wall.stalls_at[k] = code * 1e-3

    def _report(self) -> dict[str, Any]:
        last = self._last_msg
        return {
            "ok": True,
            "clock": "sim",
            "t": last.get("t", 0.0),
            "origin": self._origin,
            "until": None if math.isinf(self._until) else self._until,
            "steps": self.master.k,
            "period": self.timing.period,  # a runner's instants snap to this grid
            "failed": self.failure,
            # each drive's CiA 402 state as its latest TPDO said (what 0x605C made of a brake)
            "drive_states": [
                st.value if st is not None else None
                for st in (state_of(w) for w in (self._last.statuswords if self._last else []))
            ],
            "feedback_sha256": self._hash.hexdigest(),
            "braked": last.get("braked", False),
            "brake_reason": last.get("brake_reason"),
            "true_position": last.get("true_position"),
            "true_rotation": last.get("true_rotation"),
            **self.master.counters(),
        }

    # ---- the cycle -------------------------------------------------------------------------

    def _short_of_budget(self) -> bool:
        return self._next_t() <= self._until + 1e-9

    def _next_t(self) -> float:
        return self.timing.sync_time(self.master.k)

    def _apply_switches(self) -> None:
        """The service's brake or its release at the next SYNC (under the lock)."""
        here = self._last.q if self._last is not None else None
        if here is None:
            return
        self._wall_switches(self.master.k, here)

    def _frame_plan(self) -> list[tuple[np.ndarray, np.ndarray]] | None:
        """The setpoints of each cycle of the next frame when all of it may run now, else
        None (under the lock): up to the next point of the frame grid or the budget,
        whichever comes first, and only once the service's setpoints cover all of it, so
        where frames end never depends on when messages arrived."""
        k, per = self.master.k, self.cfg.sim_frame_cycles
        end = (k // per + 1) * per  # the first cycle of the next frame
        plan = []
        for j in range(k, end):
            if self.timing.sync_time(j) > self._until + 1e-9:
                break
            setpoints = self._inbox.setpoints(j)
            if setpoints is None:
                return None
            plan.append(setpoints)
        return plan or None

    def _run(self) -> None:
        """The simulated clock (see the module docstring)."""
        pairs = zip(self.drives_cfg.drives, self.reports, strict=True)
        q0 = np.array([e.scaling.metres(r.position) for e, r in pairs])
        try:
            self._frame([(q0, np.zeros(6))])  # SYNC 0: enable where they stand, t = 0
            last_alive = time.monotonic()
            while not self._stop.is_set():
                with self._cond:
                    reset = self._reset_asked > self._reset_done
                if reset:
                    self._new_world()
                    with self._cond:
                        self._reset_done = self._reset_asked
                        self._cond.notify_all()
                    continue
                with self._cond:
                    plan = self._frame_plan()
                    if plan is None:
                        waited = self._cond.wait(ALIVE_PERIOD)
                        if not waited or time.monotonic() - last_alive >= ALIVE_PERIOD:
                            last_alive = time.monotonic()
                            self._alive()
                        continue
                    k_end = self.master.k + len(plan)
                    self._inbox.done_with(k_end - 1)
                self._frame(plan)
        except PrrsError as exc:  # a run failure (a frame lost on a lossless bus): no retry
            log.error("the drive cycle stopped: %s", exc)
            with self._cond:
                self.failure = exc.to_dict()
                self._last_msg = {**self._last_msg, "braked": True, "brake_reason": exc.message}
                self._until = -math.inf  # time stops here; a runner waiting is answered
                self._cond.notify_all()

    def _frame(
        self, plan: list[tuple[np.ndarray, np.ndarray]], *, world_reset: bool = False
    ) -> None:
        """The cycles of one frame, then its feedback message (``world_reset``: the first
        of a new world, said once)."""
        fbs, poses = [], []
        for q, tau in plan:
            with self._cond:
                self._apply_switches()
            fbs.append(self.master.cycle(q, tau))
            if self.rack is not None:
                poses.append(self.rack.sync_pose)
        with self._cond:
            self._last = fbs[-1]
            self._publish(fbs, poses, "sim", world_reset=world_reset)
            self._cond.notify_all()  # for a runner waiting for its budget

    # ---- the wall clock: the cycle thread's feedback, published off it -------------------

    def _wall_switches(self, k: int, here: np.ndarray) -> None:
        """The service's brake or its release at SYNC k (under the lock: on the wall clock
        the cycle thread's, on the simulated clock the cycle's)."""
        change = self._inbox.switch(k, here)
        if change is True:
            self.master.disable()
            log.info("drives disabled at t = %.3f, as the service commands", self._next_t())
        elif change is False:
            self.master.enable()  # after a fault: the fault reset first
            log.info("drives re-enabled at t = %.3f", self._next_t())

    def _emit(self, fb: CycleFeedback, times: CycleTimes) -> None:
        """From the cycle thread: one cycle's feedback for the publishing thread."""
        pose = self.rack.sync_pose if self.rack is not None else None
        with self._cond:
            self._fbq.append((fb, times, pose))
            self._cond.notify_all()

    def _publish_wall(self) -> None:
        """The publishing thread: the cycles' feedback in frames of ``frame_cycles``
        (sooner when a fault is new), a fault's error code read by SDO when the drive
        sent no EMCY, late SYNCs and lost TPDOs told by cause."""
        helper_thread()
        frame: list[CycleFeedback] = []
        poses: list[Any] = []
        while not self._stop.is_set():
            with self._cond:
                if not self._fbq:
                    self._cond.wait(0.1)
                items = list(self._fbq)
                self._fbq.clear()
            for fb, times, pose in items:
                if fb.fault is not None and fb.fault.kind == "drive_fault" and not fb.fault.emcy:
                    node = fb.fault.node
                    if node is not None and not fb.fault.error_code:
                        fb.fault = replace(fb.fault, error_code=self.master.error_code(node))
                        self.master.fault = fb.fault
                before = times.due - self.timing.period  # a stall then delays it too
                if times.new_late_syncs:
                    self._events.append(("late_syncs", before, times.sent, times.ended,
                                         times.new_late_syncs))  # fmt: skip
                if times.new_lost_frames:
                    self._events.append(("lost_frames", before, times.ended, times.ended,
                                         times.new_lost_frames))  # fmt: skip
                if self._last_sent is not None:
                    self._jitter.append(abs(times.sent - self._last_sent - self.timing.period))
                self._last_sent = times.sent
                frame.append(fb)
                if pose is not None:
                    poses.append(pose)
                if len(frame) >= self.cfg.frame_cycles or fb.fault is not None:
                    self._classify()
                    self._summarize_jitter()
                    with self._cond:
                        self._last = fb
                    self._publish(frame, poses, "wall")
                    frame, poses = [], []

    def _summarize_jitter(self) -> None:
        """The SYNC period jitter's p50 / p99 / max so far (once a second: a percentile
        over a long run's samples costs a few ms, off the cycle thread)."""
        n = len(self._jitter)
        if n and n - int(self.sync_jitter.get("n", 0)) >= round(1.0 / self.timing.period):
            x = np.frombuffer(self._jitter, dtype=float)
            p50, p99 = np.percentile(x, [50, 99])
            self.sync_jitter = {"p50": float(p50), "p99": float(p99), "max": float(x.max()),
                                "n": n}  # fmt: skip

    def _classify(self) -> None:
        """Count the late SYNCs and lost TPDOs that a host stall explains, once the
        witness has had time to report the stalls up to them."""
        now = time.monotonic()
        ready = [e for e in self._events if e[3] < now - CLASSIFY_AFTER]
        if not ready:
            return
        self._events = [e for e in self._events if e[3] >= now - CLASSIFY_AFTER]
        spans = np.array([(e[1], e[2]) for e in ready])
        stalled = in_stalls(spans, self._witness.stalls())
        for e, s in zip(ready, stalled, strict=True):
            if s:
                self.in_host_stalls[e[0]] += e[4]

    def wall_counters(self) -> dict[str, Any]:
        """The wall clock's counts beyond the master's: host stalls as the cycle thread
        and as the witness saw them, the lag, faults by kind, and how many of the late
        SYNCs and lost TPDOs a host stall explains."""
        if self.wall is None:
            return {}
        return {
            **self.wall.counters.to_dict(),
            "witness_stalls": self._witness.count,
            "witness_stall_longest": self._witness.longest,
            "late_syncs_in_host_stalls": self.in_host_stalls["late_syncs"],
            "lost_frames_in_host_stalls": self.in_host_stalls["lost_frames"],
            "faults": dict(self.master.faults),
            "sync_jitter": dict(self.sync_jitter),
        }

    def _publish(
        self,
        fbs: list[CycleFeedback],
        poses: list[tuple[np.ndarray, np.ndarray]],
        clock: str,
        *,
        world_reset: bool = False,
    ) -> None:
        """One frame: its cycles' samples in ``frame`` (with the plant's true pose when the
        drives are simulated), the last of them in ``t``, ``q``, ``qd``; each sample folded
        into the hash."""
        t = np.array([f.t for f in fbs])
        q = np.array([f.q for f in fbs])
        qd = np.array([f.qd for f in fbs])
        with self._cond:  # the wall clock publishes off the lock: the digest reads it
            self._hash.update(np.column_stack([t, q, qd]).astype(np.float64).tobytes())
        last = fbs[-1]
        braked = not last.enabled
        reason = None
        if self.master.fault is not None:
            reason = self.master.fault.describe()
        elif self._inbox.braked:
            reason = "commanded by the service after its fault stop"
        elif braked:
            reason = "the drives are not enabled"
        msg: dict[str, Any] = {
            "t": last.t,
            "q": last.q.tolist(),
            "qd": last.qd.tolist(),
            "braked": braked,
            "brake_reason": reason,
            "clock": clock,
            "superseded": None if self._superseded is None else list(self._superseded),
            **last.counters,
            **self.wall_counters(),
        }
        frame: dict[str, Any] = {"t": t.tolist(), "q": q.tolist(), "qd": qd.tolist()}
        if poses:
            # the simulation's ground truth, for tests: a real drive cannot know it
            msg["true_position"] = poses[-1][0].tolist()
            msg["true_rotation"] = poses[-1][1].ravel().tolist()
            frame["true_position"] = [p.tolist() for p, _R in poses]
            frame["true_rotation"] = [R.ravel().tolist() for _p, R in poses]
        fault = next((f.fault for f in fbs if f.fault is not None), None)
        if fault is not None:
            msg["drive_fault"] = fault.to_dict()
        with self._cond:
            self._last_msg = msg  # its repeats do not say world_reset
        marks = {"world_reset": True} if world_reset else {}
        self._pub.put(encode_measured({**msg, **marks, "frame": frame}, q, qd))

    def _alive(self) -> None:
        """While time stands still (under the lock): repeat the last feedback, say we are
        alive, and disable the drives if the service has been silent too long."""
        waiting_for_service = self._next_t() <= self._until + 1e-9
        if self._heard_service is not None and waiting_for_service:
            silent = time.monotonic() - self._heard_service
            if silent > self.cfg.sim_timeout and not self._inbox.braked:
                log.warning("no sign of the service for %.1f s: the drives are disabled", silent)
                self._inbox.braked = True  # until a hold where they stand
                self.master.disable()
        if self._last_msg:
            repeat = {k: v for k, v in self._last_msg.items() if k != "drive_fault"}
            self._pub.put(encode({**repeat, "repeat": True}))
        self._pub_alive.put(encode({"who": "drives", "t": self._last_msg.get("t", 0.0)}))
