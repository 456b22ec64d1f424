"""Rerun diagnostics of the motion service: what the robot did, live or from a file.

Two halves, in two processes:

- :class:`Recorder`, in the service, is a :class:`~service.node.MotionService` observer.
  The observer call (on the service's control threads) only appends the message to a
  queue of its kind. The recorder's thread moves what is queued into flat lists of floats
  every 50 ms (so that messages die young, see :class:`RecorderConfig`) and once a second
  pickles them as arrays down a pipe. It never imports rerun.
- :class:`Writer`, in a child process (``python -m service.diagnostics``, 10 nice levels
  below the service), reads the batches and sends each entity's rows to a
  ``rr.RecordingStream`` as one column batch (``send_columns``: a call costs 0.1–0.5 ms
  however long the column; a ``log`` per sample would cost that per sample), computes
  the IK of the 3-D frames, logs events and plans, and closes the sinks when the pipe
  closes.

Why a process: in the service's own interpreter, rerun's import (~570 modules, 0.3–0.7 s
of CPU) and its Python-level wrappers (most of the writing cost) held the GIL; on a busy
2-core machine a thread holding it can be preempted, and once the setpoint stream stopped
for 125 ms while that happened: the simulated drives braked. The service's side now holds
the GIL for about 3 ms per second, in steps well under a millisecond.

Timelines: ``time`` (a duration) is the service clock [s] from the service's start, rounded
to the nanosecond: the clock the setpoints, states and events carry (CLOCK_MONOTONIC, or
the simulated clock), less its value at the origin (:meth:`Recorder.set_clock`, else the
first time the recorder sees). ``wall_time`` (a timestamp) is when each row happened, in
UTC: the recorder pairs the service clock with the system clock every ``drain_period``
and the writer interpolates. The origin is kept as the static ``clock`` entity
(``origin_ns``), so a reader gets the service clock back (:mod:`service.recording` does).
Slider series hold six values per row ("slider 0" … "slider 5", chains counted from 0 as
in :mod:`control`).

Signals: the writer runs in its own session, ignoring SIGINT and SIGTERM from its first
statement on (before its imports, which take a second), so a Ctrl-C or a SIGTERM to the
service's process group reaches only the service; the service then closes the pipe (the
writer's cue to write the rest and finish the file). A writer whose service died reads
the end of its pipe and finishes the same way.

Entity tree::

    clock                      AnyValues origin_ns (service clock at time 0 [ns]), static
    robot                      ViewCoordinates (Z up), static
    robot/rails                6 rails over their strokes, static
    robot/sliders              Boxes3D, one per chain ("chain 0" …), at the measured slider
                               positions (3-D rate, 30 Hz)
    robot/rods                 LineStrips3D, one per chain, universal to spherical joint
                               (IK of the estimated pose)
    robot/platform             Transform3D of the estimated pose; axes, static
    robot/platform/joints      the polygon of the spherical joints, platform frame, static
    robot/platform/tool        Transform3D of the motion's tool frame (platform frame when
                               none), with axes, at each motion's start
    robot/work                 Transform3D of the motion's work frame (base frame when none)
    robot/plan/path            LineStrips3D of the planned positions, at each plan's start
    robot/plan/target          Transform3D of the target pose; its joint polygon below
    sliders/q_cmd, qd_cmd      commanded position [m] and speed [m/s]: every sample sent
    forces/tau_ff              commanded feedforward force [N]: every sample sent
    sliders/q, sliders/qd      measured (the drives' 1 kHz feedback)
    errors/following           following error q − q_cmd [m] (state, 50 Hz; 10 Hz at rest)
    platform/pose_cmd          x, y, z [m], roll, pitch, yaw [rad] planned, 1 ms
    platform/pose_est          the same estimated from feedback (state, 50 Hz; 10 Hz at rest)
    platform/condition         Jacobian condition number of the estimated pose (3-D rate)
    timing/lead                t_sample − t_send of a batch's first and last sample [s]
    timing/period              time between two setpoint batches sent [s]
    timing/late_samples        the drives' count of setpoints that came late (if sent)
    timing/diagnostics         per batch: wall and CPU time of the service's side, CPU
                               time of the writer process [s]
    events                     TextLog of the service's events; ``event``: the JSON
    plans                      TextLog of each plan's summary; ``summary``: the JSON

The commanded series are logged as sent, batch after batch, each row also on a second
timeline ``cmd_seq`` (a sequence: the ``seq`` of its batch). A batch supersedes the samples
sent before it from its own first timestamp on (a replacement or a stop rewinds up to the
lookahead), so a rewound stretch holds two rows per timestamp. Rerun sorts the rows of a
chunk by time, so the file does not keep the order of sending; ``cmd_seq`` does. What the
drives played is recovered by ordering the rows by (cmd_seq, time) and keeping a row only
if no later row has an earlier or equal time (:func:`service.recording.played`; the
drives' own rule).
``platform/pose_cmd`` is logged up to where a later plan or a stop replaced it (a stop's
own trajectory is not observed, so after a stop the line ends).
"""

from __future__ import annotations

import argparse
import ctypes
import json
import logging
import math
import os
import pickle
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import urllib.parse
import uuid
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import chain
from operator import itemgetter
from typing import IO, TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from control.robot import Robot
from service.protocol import feedback_frame

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

log = logging.getLogger("prrs.diagnostics")

Array = NDArray[np.float64]

APPLICATION_ID = "prrs"
TIMELINE = "time"
WALL_TIMELINE = "wall_time"  # when it happened (UTC)
CLOCK_ENTITY = "clock"  # static: origin_ns, the service clock at 0 on ``time``
SEQ_TIMELINE = "cmd_seq"  # the batch number of a commanded sample: the order of sending
SLIDERS = [f"slider {i}" for i in range(6)]
POSE = ["x", "y", "z", "roll", "pitch", "yaw"]
#: Entities whose rows supersede earlier rows from their own time on (see the module doc).
COMMANDED = ("sliders/q_cmd", "sliders/qd_cmd", "forces/tau_ff")
#: Series names of every time-series entity.
SERIES: dict[str, list[str]] = {
    "sliders/q_cmd": SLIDERS,
    "sliders/qd_cmd": SLIDERS,
    "forces/tau_ff": SLIDERS,
    "sliders/q": SLIDERS,
    "sliders/qd": SLIDERS,
    "errors/following": SLIDERS,
    "platform/pose_cmd": POSE,
    "platform/pose_est": POSE,
    "platform/condition": ["condition"],
    "timing/lead": ["first sample", "last sample"],
    "timing/period": ["period"],
    "timing/late_samples": ["late samples"],
    "timing/diagnostics": ["wall (service)", "CPU (service)", "CPU (writer)"],
}
# One colour per chain, the same in the 3-D view and in every plot.
CHAIN_COLOURS = np.array(
    [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
     [140, 86, 75]], dtype=np.uint8,
)  # fmt: skip
POSE_COLOURS = np.array(
    [[228, 26, 28], [77, 175, 74], [55, 126, 184], [255, 127, 0], [152, 78, 163],
     [166, 86, 40]], dtype=np.uint8,
)  # fmt: skip
SLIDER_HALF_SIZE = (0.03, 0.02, 0.012)  # [m] only for drawing
_FRAME = struct.Struct("<Q")  # length prefix of a pickled batch on the pipe
#: The writer process's program: signals meant for the service are ignored before
#: anything is imported (``python -m`` would import this module first, about a second on
#: a busy machine, during which a Ctrl-C of the group killed the writer, file and all).
_WRITER_PROGRAM = (
    "import signal; signal.signal(signal.SIGINT, signal.SIG_IGN); "
    "signal.signal(signal.SIGTERM, signal.SIG_IGN); "
    "import sys; from service.diagnostics import main; sys.exit(main(sys.argv[1:]))"
)


@dataclass(frozen=True)
class RecorderConfig:
    """How often the recorder converts and writes, and how much it may hold."""

    batch_period: float = 1.0  # [s] between batches to the writer (what a live viewer lags)
    drain_period: float = 0.1  # [s] between moves of the queued messages into lists:
    # messages held for a whole batch survived into the collector's older generations and
    # made its collections 4x as frequent, up to 50 ms each (holding the GIL)
    rate_3d: float = 30.0  # [Hz] of the 3-D scene and the condition number
    max_queue: int = 200_000  # messages per kind (~3 min of feedback); beyond: dropped
    close_timeout: float = 7.0  # [s] to finish writing once the service stopped (the stack
    # that runs it kills it 10 s after SIGTERM)
    writer_nice: int = 10  # the writer process this much below the service
    pose_cmd_lag: float = 0.25  # [s] planned poses wait this long for a replacement
    path_points: int = 400  # at most this many points per planned path line


@dataclass(frozen=True)
class Sinks:
    """Where a recording goes (any combination; see :func:`open_recording`)."""

    save: str | None = None  # an .rrd file
    connect: str | None = None  # a viewer's gRPC URL
    spawn: bool = False  # start a viewer
    name: str = "prrs serve"  # the recording's name in the viewer

    @property
    def any(self) -> bool:
        return self.save is not None or self.connect is not None or self.spawn

    @property
    def live(self) -> bool:
        return self.connect is not None or self.spawn

    def to_args(self) -> list[str]:
        out = ["--name", self.name]
        if self.save is not None:
            out += ["--save", os.path.abspath(self.save)]
        if self.connect is not None:
            out += ["--connect", self.connect]
        if self.spawn:
            out.append("--spawn")
        return out


# ---- the service's side: queues, arrays, a pipe (no rerun here) ----------------------


class Recorder:
    """The service's side of the diagnostics (see the module docstring).

    Cheap to build: it only makes the queues, so it can be an observer from the service's
    first message (``observers=[recorder]``). :meth:`start` starts the writer process and
    the thread that converts what is queued every ``drain_period`` and sends it every
    ``batch_period``. :meth:`close` (after the service's) sends the rest and waits for the
    writer to close its sinks, so that an .rrd is complete when the service has exited.
    """

    def __init__(
        self, sinks: Sinks, *, robot_file: str | None = None, config: RecorderConfig | None = None
    ) -> None:
        self.sinks, self.robot_file, self.cfg = sinks, robot_file, config or RecorderConfig()
        self.dropped = 0  # messages refused because a queue was full
        self.cpu = 0.0  # [s] of CPU the recorder's thread used (this process only)
        # One queue per kind, drained in bulk: per-message method calls were half of what
        # the recorder cost. Events and plans share one, in order (a replacement's event
        # comes before the plan that replaced).
        self._cmd: deque[tuple[dict[str, Any], float]] = deque()
        self._feedback: deque[dict[str, Any]] = deque()
        self._state: deque[dict[str, Any]] = deque()
        self._slow: deque[tuple[str, dict[str, Any]]] = deque()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="prrs-diagnostics", daemon=True)
        self._writer: subprocess.Popen[bytes] | None = None
        self._broken = False  # the writer went away: stop sending
        # Flat lists of floats, extended each tick at C level (map, chain) and turned into
        # arrays once a batch: a list of floats is one object for the collector, the
        # messages are released right away, and a tick costs a few calls, not dozens of
        # small numpy operations (which made the recorder's thread cost ~1.7 % of a core).
        self._lists: dict[str, list[float]] = {}
        self._events: list[tuple[str, dict[str, Any]]] = []
        self._last_send: float | None = None
        self._next_frame = -np.inf
        self._last_late: int | None = None
        self._now = -np.inf  # the newest service time seen
        self._cpu_batch = 0.0  # CPU since the last batch went out
        self._clock: Callable[[], float] | None = None  # the service clock, if given
        self._origin: float | None = None  # service time at 0 on the ``time`` timeline
        # (service time, Unix time, CLOCK_MONOTONIC) when the latest state was published
        # (the observer runs right after), and the pairs sent to the writer for wall time
        self._state_clock: tuple[float, float, float] | None = None
        self._anchors: list[tuple[float, float]] = []

    def set_clock(self, now: Callable[[], float], origin: float | None = None) -> None:
        """Use the service's clock ``now`` (e.g. ``MotionService.now``) for the times the
        recorder stamps itself (when a batch went out, what a batch cost); ``origin``
        (default: ``now()`` at this call, the service's start) is 0 on ``time``.

        Without this call the recorder reads the service clock off the state messages
        (their time, plus the CLOCK_MONOTONIC time since: exact in wall mode, close on a
        simulated clock paced to real time) and the origin is the first time it sees.
        """
        self._clock = now
        self._origin = float(now() if origin is None else origin)

    def _service_now(self) -> float:
        """The service clock now; NaN before it is known (no set_clock, no state yet)."""
        if self._clock is not None:
            return self._clock()
        latest = self._state_clock
        if latest is None:
            return math.nan
        return latest[0] + (time.monotonic() - latest[2])

    # ---- the observer (control threads) ------------------------------------------------

    def __call__(self, kind: str, msg: dict[str, Any]) -> None:
        """Queue one message; never blocks, never raises (the service calls this)."""
        limit = self.cfg.max_queue
        if kind == "feedback":
            if len(self._feedback) < limit:
                self._feedback.append(msg)
                return
        elif kind == "cmd":
            if len(self._cmd) < limit:
                # The time of sending: the cmd observer runs right after the publication.
                self._cmd.append((msg, self._service_now()))
                return
        elif kind == "state":
            t = msg.get("t")
            if isinstance(t, float | int):
                self._state_clock = (t, time.time(), time.monotonic())
            if len(self._state) < limit:
                self._state.append(msg)
                return
        elif len(self._slow) < limit:
            self._slow.append((kind, msg))
            return
        self.dropped += 1

    # ---- lifecycle -------------------------------------------------------------------

    def start(self) -> None:
        args = [sys.executable, "-c", _WRITER_PROGRAM, *self.sinks.to_args()]
        args += ["--nice", str(self.cfg.writer_nice)]
        if self.robot_file is not None:
            args += ["--robot", os.path.abspath(self.robot_file)]
        # Its log goes where the service's goes. In a session of its own and ignoring
        # SIGINT and SIGTERM (a Ctrl-C or a stop of the whole group must not cut the file
        # short), it ends when the pipe closes.
        # rerun warns once per file that it has no footer (we chose that: open_recording).
        env = {**os.environ}
        env.setdefault("RUST_LOG", "warn,re_log_encoding::rrd::file_sink=error")
        try:
            self._writer = subprocess.Popen(
                args, stdin=subprocess.PIPE, start_new_session=True, env=env
            )
        except OSError:  # the service runs on without diagnostics
            log.exception("diagnostics: the writer process did not start; not recording")
            self._broken = True
        self._thread.start()

    def close(self) -> None:
        """Send everything queued; wait (up to ``close_timeout``) for the writer to finish.

        A recorder never started (the service stopped while starting) starts now, so that
        what it queued is written all the same."""
        deadline = time.monotonic() + self.cfg.close_timeout
        if self._thread.ident is None and not self._broken:
            self.start()
        self._stop.set()
        if self._thread.ident is not None:
            self._thread.join(self.cfg.close_timeout)  # it sends the rest, closes the pipe
        writer = self._writer
        if writer is None:
            return
        if self._thread.is_alive():  # stuck on a pipe the writer does not read: give up
            log.error("diagnostics: the writer stopped reading; the recording ends early")
            writer.kill()
            return
        try:
            writer.wait(max(0.5, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:  # e.g. a viewer gone away: rerun waits 5 s for it
            log.warning("diagnostics: the writer is still closing its sinks; leaving it to it")

    def _run(self) -> None:
        _name_thread(b"prrs-diagnose")
        t0, batches = time.monotonic(), 0
        next_send = t0 + self.cfg.batch_period
        while not self._stop.wait(self.cfg.drain_period):
            send = time.monotonic() >= next_send
            self._tick(send=send)
            if send:
                batches += 1
                next_send = max(next_send + self.cfg.batch_period, time.monotonic())
        self._tick(send=True, final=True)
        writer = self._writer
        if writer is not None and writer.stdin is not None:
            try:  # the writer finishes the recording when its input ends
                writer.stdin.close()
            except OSError:
                pass
        wall = max(time.monotonic() - t0, 1e-9)
        log.info(
            "diagnostics: %d batches, %.3f s CPU in the service (%.2f %% of a core), "
            "%d messages dropped", batches + 1, self.cpu, 100 * self.cpu / wall, self.dropped,
        )  # fmt: skip

    def _tick(self, send: bool, final: bool = False) -> None:
        cpu0, wall0, start = time.thread_time(), time.monotonic(), self._service_now()
        unix = time.time()
        latest = self._state_clock
        if latest is not None:
            if not self._anchors or latest[0] > self._anchors[-1][0]:
                self._anchors.append(latest[:2])
        elif self._clock is not None:
            self._anchors.append((start, time.time()))
        # Each kind on its own: a bug in one must not lose the others' messages. Diagnostics
        # must not take the service down either: say so, go on.
        for convert, queue in (
            (self._convert_cmd, self._cmd),
            (self._convert_feedback, self._feedback),
            (self._convert_states, self._state),
            (self._convert_slow, self._slow),
        ):
            try:
                convert(_drain(queue))
            except Exception:
                log.exception("diagnostics could not convert messages")
        cpu = time.thread_time() - cpu0
        if send:
            try:
                self._send(final, start, wall0, self._cpu_batch + cpu, unix)
            except Exception:
                log.exception("diagnostics could not send a batch")
            cpu = time.thread_time() - cpu0
            self._cpu_batch = 0.0
        else:
            self._cpu_batch += cpu
        self.cpu += cpu

    # ---- converting (the recorder's thread) ------------------------------------------

    def _list(self, name: str) -> list[float]:
        out = self._lists.get(name)
        if out is None:
            out = self._lists[name] = []
        return out

    def _convert_cmd(self, batches: list[tuple[dict[str, Any], float]]) -> None:
        batches = [(m, ts) for m, ts in batches if m["samples"]]
        if not batches:
            return
        samples = [s for m, _ in batches for s in m["samples"]]
        self._list("cmd.t").extend(map(itemgetter("t"), samples))
        self._list("cmd.seq").extend(m["seq"] for m, _ in batches for _ in m["samples"])
        for key in ("q", "qd", "tau_ff"):
            self._list(f"cmd.{key}").extend(chain.from_iterable(map(itemgetter(key), samples)))
        self._list("lead").extend(
            chain.from_iterable(
                (ts, m["samples"][0]["t"] - ts, m["samples"][-1]["t"] - ts) for m, ts in batches
            )
        )

    def _convert_feedback(self, fb: list[dict[str, Any]]) -> None:
        if not fb:
            return
        # A message holds one sample, or a frame of them (the wall-clock drives).
        frames = [feedback_frame(m) for m in fb]
        self._list("fb.t").extend(chain.from_iterable(f["t"] for f in frames))
        for k in ("q", "qd"):
            self._list(f"fb.{k}").extend(
                chain.from_iterable(chain.from_iterable(f[k] for f in frames))
            )
        if "late_samples" in fb[-1]:  # the simulated drives count late setpoints
            self._list("fb.late").extend(
                chain.from_iterable(
                    [m.get("late_samples", -1)] * len(f["t"])
                    for m, f in zip(fb, frames, strict=True)
                )
            )

    def _convert_states(self, states: list[dict[str, Any]]) -> None:
        if not states:
            return
        self._now = max(self._now, max(m["t"] for m in states))
        err = [m for m in states if m.get("following_error") is not None]
        self._list("err.t").extend(map(itemgetter("t"), err))
        self._list("err.v").extend(chain.from_iterable(map(itemgetter("following_error"), err)))
        # The 3-D scene at its own, lower rate, on average exactly rate_3d; sliders from the
        # same message's q (the feedback its pose was estimated from).
        period = 1.0 / self.cfg.rate_3d
        est_t, est, frame = self._list("est.t"), self._list("est.v"), self._list("frame")
        for m in states:
            pose = m.get("pose")
            if pose is None:
                continue
            t = m["t"]
            est_t.append(t)
            est.extend(pose["position"])
            est.extend(pose["rpy"])
            if m.get("q") is not None and t >= self._next_frame - 1e-6:
                self._next_frame += period
                if self._next_frame <= t:  # after a gap (or at the start): no burst
                    self._next_frame = t + period
                frame.append(t)
                frame.extend(est[-6:])
                frame.extend(m["q"])

    def _convert_slow(self, items: list[tuple[str, dict[str, Any]]]) -> None:
        for kind, msg in items:
            if kind == "plan":  # the arrays the writer needs, not the Trajectory object
                traj = msg["trajectory"]
                msg = {
                    "motion_id": msg["motion_id"],
                    "start": float(msg["start"]),
                    "summary": traj.summary(),
                    "t": traj.t,
                    "position": traj.position,
                    "rotation": traj.rotation,
                }
            self._events.append((kind, msg))

    # ---- sending (the recorder's thread) ---------------------------------------------

    def _send(self, final: bool, start: float, wall0: float, cpu: float, unix: float) -> None:
        lists, self._lists = self._lists, {}
        if self._origin is None:  # the first time seen: of a message, or now
            firsts = [v[0] for k in ("cmd.t", "fb.t", "err.t", "est.t") if (v := lists.get(k))]
            for kind, m in self._events:
                t = m["start"] if kind == "plan" else m.get("t")
                if isinstance(t, float | int):
                    firsts.append(t)
            self._origin = float(min(firsts, default=start if math.isfinite(start) else 0.0))

        def rows(name: str, width: int) -> Array:
            return np.array(lists.get(name, ()), dtype=float).reshape(-1, width)

        series: list[tuple[str, NDArray[np.int64], Array, NDArray[np.int64] | None]] = []

        def add(entity: str, t: Array, v: Array, seq: NDArray[np.int64] | None = None) -> None:
            if len(t):
                series.append((entity, ns(t), v, seq))

        t = rows("cmd.t", 1)[:, 0]
        seq = np.array(lists.get("cmd.seq", ()), dtype=np.int64)
        add("sliders/q_cmd", t, rows("cmd.q", 6), seq)
        add("sliders/qd_cmd", t, rows("cmd.qd", 6), seq)
        add("forces/tau_ff", t, rows("cmd.tau_ff", 6), seq)
        lead = rows("lead", 3)
        lead = lead[np.isfinite(lead[:, 0])]  # sent before the service clock was known
        add("timing/lead", lead[:, 0], lead[:, 1:])
        if len(lead):
            last = np.nan if self._last_send is None else self._last_send
            period = np.diff(np.concatenate([[last], lead[:, 0]]))
            ok = np.isfinite(period)
            add("timing/period", lead[ok, 0], period[ok, None])
            self._last_send = float(lead[-1, 0])
        t = rows("fb.t", 1)[:, 0]
        add("sliders/q", t, rows("fb.q", 6))
        add("sliders/qd", t, rows("fb.qd", 6))
        late = rows("fb.late", 1)[:, 0]
        if len(late) == len(t) and len(late):
            prev = np.concatenate([[np.nan if self._last_late is None else self._last_late], late])
            changed = late != prev[:-1]
            add("timing/late_samples", t[changed], late[changed, None])
            self._last_late = int(late[-1])
        add("errors/following", rows("err.t", 1)[:, 0], rows("err.v", 6))
        add("platform/pose_est", rows("est.t", 1)[:, 0], rows("est.v", 6))
        frames = rows("frame", 13)
        events, self._events = self._events, []
        payload = {
            "series": series,
            "frames": (ns(frames[:, 0]), frames[:, 1:]) if len(frames) else None,
            "slow": events,
            "now": self._now,
            "final": final,
            "dropped": self.dropped,
            "cost": (start, time.monotonic() - wall0, cpu, unix),
            "origin": int(ns(self._origin)),
            "anchors": self._anchors,
        }
        self._anchors = []
        self._write(pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL))

    def _write(self, data: bytes) -> None:
        writer = self._writer
        if self._broken or writer is None or writer.stdin is None:
            return
        try:  # blocks (off the control threads) while the writer catches up
            writer.stdin.write(_FRAME.pack(len(data)) + data)
            writer.stdin.flush()
        except (BrokenPipeError, OSError, ValueError):
            self._broken = True
            log.error("diagnostics: the writer process is gone (exit code %s); not recording",
                      writer.poll())  # fmt: skip


def _drain(queue: deque[Any]) -> list[Any]:
    """What is in a queue now (producers may go on appending meanwhile)."""
    return [queue.popleft() for _ in range(len(queue))]


def ns(t: Any) -> NDArray[np.int64]:
    """Service-clock seconds to integer nanoseconds, rounded (rerun truncates floats)."""
    return np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)


def _name_thread(name: bytes) -> None:
    """Give the calling thread an OS-level name (``top -H``, /proc/PID/task/TID/comm), so
    what diagnostics cost is visible apart from the control threads."""
    try:
        ctypes.CDLL("libc.so.6").prctl(15, name[:15], 0, 0, 0)  # PR_SET_NAME
    except (OSError, AttributeError):
        pass


def recorder_from_args(
    *,
    save: str | None,
    connect: str | None,
    spawn: bool,
    robot_file: str | None = None,
    name: str = "prrs serve",
) -> Recorder | None:
    """The recorder the ``--rerun-*`` flags ask for (not started), or None for none.

    With a live viewer (``connect``, ``spawn``) batches go out every 0.25 s instead of 1 s:
    a person watching wants the lag short more than the service wants the ~0.1 % of a core.
    """
    sinks = Sinks(save=save, connect=connect, spawn=spawn, name=name)
    if not sinks.any:
        return None
    config = RecorderConfig(batch_period=0.25 if sinks.live else 1.0)
    return Recorder(sinks, robot_file=robot_file, config=config)


# ---- the writer process: rerun ---------------------------------------------------------


def import_rerun() -> None:
    """Import rerun into this module's namespace (``rr``, ``rrb``): only the writer needs
    it, and importing it takes 0.3–0.7 s of CPU."""
    global rr, rrb
    import rerun as rr
    import rerun.blueprint as rrb


def quaternions_xyzw(R: Array) -> Array:
    """Unit quaternions ``(N, 4)`` in rerun's x, y, z, w order from rotations ``(N, 3, 3)``.

    Magnitudes from the diagonal, signs from the skew part (w ≥ 0); accurate to ~1e-8 away
    from half turns, which a platform never makes.
    """
    d = np.stack([R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=-1)
    w = 0.5 * np.sqrt(np.maximum(0.0, 1.0 + d[:, 0] + d[:, 1] + d[:, 2]))
    x = 0.5 * np.sqrt(np.maximum(0.0, 1.0 + d[:, 0] - d[:, 1] - d[:, 2]))
    y = 0.5 * np.sqrt(np.maximum(0.0, 1.0 - d[:, 0] + d[:, 1] - d[:, 2]))
    z = 0.5 * np.sqrt(np.maximum(0.0, 1.0 - d[:, 0] - d[:, 1] + d[:, 2]))
    x = np.copysign(x, R[:, 2, 1] - R[:, 1, 2])
    y = np.copysign(y, R[:, 0, 2] - R[:, 2, 0])
    z = np.copysign(z, R[:, 1, 0] - R[:, 0, 1])
    out = np.stack([x, y, z, w], axis=-1)
    return np.asarray(out / np.linalg.norm(out, axis=-1, keepdims=True))


def joint_polygon(robot: Robot) -> Array:
    """The spherical joints in the platform frame, ordered around its z axis, closed."""
    a = robot.platform_joints
    order = np.argsort(np.arctan2(a[:, 1], a[:, 0]))
    return np.asarray(a[np.append(order, order[0])])


def generate_blueprint() -> rrb.Blueprint:
    """The layout a recording opens with: the robot in 3-D above the event log, beside
    plots two by two (slider positions and speeds in tabs, following errors; forces; pose,
    conditioning and loop timing in tabs), the side panels collapsed.

    Each plot is tall enough for its legend's six sliders: five plots in a column beside
    the open side panels left room for four at 1920×1080; four rows, five at 1440×900
    (seen in the viewer).
    """
    import_rerun()
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="robot", origin="robot"),
                rrb.TextLogView(name="events", origin="/", contents=["events", "plans"]),
                row_shares=[3, 1],
            ),
            rrb.Grid(
                rrb.Tabs(
                    rrb.TimeSeriesView(
                        name="slider positions", origin="/", contents=["sliders/q_cmd", "sliders/q"]
                    ),
                    rrb.TimeSeriesView(
                        name="slider speeds", origin="/", contents=["sliders/qd_cmd", "sliders/qd"]
                    ),
                ),
                rrb.TimeSeriesView(name="following errors", origin="errors"),
                rrb.TimeSeriesView(name="feedforward forces", origin="forces"),
                rrb.Tabs(
                    rrb.TimeSeriesView(
                        name="platform pose",
                        origin="/",
                        contents=["platform/pose_cmd", "platform/pose_est"],
                    ),
                    rrb.TimeSeriesView(
                        name="conditioning", origin="/", contents=["platform/condition"]
                    ),
                    rrb.TimeSeriesView(name="loop timing", origin="timing"),
                ),
                grid_columns=2,
            ),
            column_shares=[2, 3],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        auto_views=False,
    )


def viewer_listening(url: str, timeout: float = 0.5) -> bool:
    """Whether something accepts connections where the gRPC ``url`` points
    (``rerun+http://HOST:PORT/proxy``; rerun's default port 9876)."""
    parts = urllib.parse.urlsplit(url)
    try:
        with socket.create_connection((parts.hostname or "127.0.0.1", parts.port or 9876), timeout):
            return True
    except (OSError, ValueError):
        return False


def open_recording(
    *,
    save: str | None = None,
    connect: str | None = None,
    spawn: bool = False,
    name: str = "prrs serve",
) -> rr.RecordingStream:
    """A recording stream with the given sinks (any combination) and the blueprint sent.

    Parameters
    ----------
    save : path of an .rrd file to write (works headless)
    connect : a viewer's gRPC URL, e.g. ``rerun+http://127.0.0.1:9876/proxy``; skipped
        with a warning when nothing listens there (rerun would wait 5 s for it when
        attaching and again when closing)
    spawn : start a viewer (needs a display) and stream to it
    name : the recording's name in the viewer
    """
    import_rerun()
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4().hex)
    # Wall-clock timelines would only duplicate ``time`` (and differ per row).
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    sinks: list[Any] = []
    if save is not None:
        # No footer: with one, the sink keeps every chunk's metadata in memory until the
        # file closes (rerun's docs: it "grows linearly with the number of chunks"),
        # ~3 KB per chunk here, ~21 chunks a second: the writer grew 40 MB per 10 min.
        # Without it reading scans the whole file, which prrs inspect does anyway.
        sinks.append(rr.FileSink(save, write_footer=False))
    if spawn and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        # rerun would start a viewer that dies at once, then wait 6 s for it
        log.warning("diagnostics: no display to spawn a rerun viewer on")
    elif spawn:
        # The viewer next to this interpreter (a venv's bin is often not on PATH).
        here = os.path.join(os.path.dirname(sys.executable), "rerun")
        try:
            rr.spawn(connect=False, recording=rec,
                     executable_path=here if os.path.exists(here) else None)  # fmt: skip
        except Exception as exc:  # no viewer installed: record to the other sinks
            log.warning("diagnostics: could not start a rerun viewer: %s", exc)
        if connect is None:
            connect = "rerun+http://127.0.0.1:9876/proxy"
    if connect is not None:
        if viewer_listening(connect):
            sinks.append(rr.GrpcSink(connect))
        else:
            log.warning("diagnostics: no rerun viewer listening at %s; not streaming live", connect)
    if sinks:
        rec.set_sinks(*sinks)
    rec.send_recording_name(name)
    rec.send_blueprint(generate_blueprint())
    return rec


class Writer:
    """The batches of a :class:`Recorder` into a recording (in the writer process)."""

    def __init__(self, robot: Robot, sinks: Sinks, config: RecorderConfig | None = None) -> None:
        self.robot, self.cfg = robot, config or RecorderConfig()
        self.rec = open_recording(
            save=sinks.save, connect=sinks.connect, spawn=sinks.spawn, name=sinks.name
        )
        self._dropped_reported = 0
        self._targets = 0  # plans seen
        self._now = -np.inf
        self._origin_ns: int | None = None  # service clock at 0 on ``time`` [ns]
        self._anchor_t = np.empty(0)  # service clock [s] ...
        self._anchor_unix = np.empty(0)  # ... and Unix time [s] at the same instants
        self._cpu = time.process_time()  # [s] of this process at the last batch
        # Planned poses not yet written: (t, x y z r p y) waiting for a possible replacement.
        self._pose_cmd_t = np.empty(0)
        self._pose_cmd = np.empty((0, 6))
        self._log_static()

    def close(self) -> None:
        """Flush every sink and finish the file (its footer)."""
        self.rec.disconnect()

    def write(self, payload: dict[str, Any]) -> None:
        """One batch of :meth:`Recorder._send`: series, 3-D frames, events and plans."""
        if self._origin_ns is None:
            self._origin_ns = int(payload["origin"])
            self.rec.log(CLOCK_ENTITY, rr.AnyValues(origin_ns=self._origin_ns), static=True)
        if payload["anchors"]:
            t, unix = np.asarray(payload["anchors"], dtype=float).T
            keep = t > (self._anchor_t[-1] if len(self._anchor_t) else -np.inf)
            self._anchor_t = np.concatenate([self._anchor_t, t[keep]])
            self._anchor_unix = np.concatenate([self._anchor_unix, unix[keep]])
        self._now = max(self._now, payload["now"])
        for entity, t_ns, values, seq in payload["series"]:
            self._scalars(entity, t_ns, values, seq)
        if payload["frames"] is not None:
            t_ns, rows = payload["frames"]
            self._write_frames(t_ns, rows[:, :6], rows[:, 6:])
        for kind, msg in payload["slow"]:
            if kind == "event":
                self._on_event(msg)
            elif kind == "plan":
                self._on_plan(msg)
        self._write_pose_cmd(payload["final"])
        dropped = payload["dropped"]
        if dropped > self._dropped_reported:
            self._at(self._now if np.isfinite(self._now) else self._origin * 1e-9)
            self.rec.log("events", rr.TextLog(
                f"diagnostics dropped {dropped - self._dropped_reported} messages "
                "(queue full)", level="WARN"))  # fmt: skip
            self._dropped_reported = dropped
        # The writer's CPU since the previous batch: rerun's native threads encode and write
        # after send_columns returns, so this batch's share shows partly in the next row.
        cpu_now = time.process_time()
        start, wall, cpu, unix = payload["cost"]
        row = [[wall, cpu, cpu_now - self._cpu]]
        if math.isfinite(start):  # at its own wall time (the sim clock may stand still)
            when = np.array([round(unix * 1e9)], dtype=np.int64).astype("datetime64[ns]")
            self._scalars("timing/diagnostics", ns([start]), row, wall=when)
        self._cpu = cpu_now

    # ---- static scene ------------------------------------------------------------------

    def _log_static(self) -> None:
        rec, robot = self.rec, self.robot
        rec.log("robot", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rails = np.stack(
            [
                np.column_stack([robot.stroke[:, 0], robot.rail_y, robot.rail_z]),
                np.column_stack([robot.stroke[:, 1], robot.rail_y, robot.rail_z]),
            ],
            axis=1,
        )
        labels = [f"chain {i}" for i in range(6)]
        rec.log(
            "robot/rails",
            rr.LineStrips3D(rails, colors=CHAIN_COLOURS, radii=0.004, labels=labels),
            static=True,
        )
        # One entity per kind with one instance per chain, not one entity per chain: each
        # entity costs a send_columns call per batch (12 per-chain calls took 1.7 ms, the
        # two of six instances 0.3 ms). Only what never changes is static: a static
        # component hides the temporal values of the same component.
        rec.log(
            "robot/sliders",
            rr.Boxes3D.from_fields(
                half_sizes=[SLIDER_HALF_SIZE] * 6,
                colors=CHAIN_COLOURS,
                fill_mode="solid",
                labels=labels,
                show_labels=False,
            ),
            static=True,
        )
        rec.log(
            "robot/rods",
            rr.LineStrips3D.from_fields(colors=CHAIN_COLOURS, radii=0.005, labels=labels,
                                        show_labels=False),
            static=True,
        )  # fmt: skip
        polygon = rr.LineStrips3D([joint_polygon(robot)], colors=[[200, 200, 200]], radii=0.004)
        rec.log("robot/platform", rr.TransformAxes3D(0.1), static=True)
        rec.log("robot/platform/joints", polygon, static=True)
        rec.log(
            "robot/plan/path",
            rr.LineStrips3D.from_fields(colors=[[250, 200, 0]], radii=0.002),
            static=True,
        )
        for entity, names in SERIES.items():
            colours = (
                CHAIN_COLOURS
                if names is SLIDERS
                else POSE_COLOURS
                if names is POSE
                else POSE_COLOURS[: len(names)]
            )
            thin = entity.endswith("_cmd")  # commanded thinner than measured
            rec.log(
                entity,
                rr.SeriesLines(names=names, colors=colours, widths=1.0 if thin else 2.0),
                static=True,
            )

    # ---- writing -----------------------------------------------------------------------

    def _at(self, t: float) -> None:
        """Log what follows at service time ``t`` [s] (on both timelines)."""
        t_ns = ns([t])
        self.rec.set_time(TIMELINE, duration=np.timedelta64(int(t_ns[0]) - self._origin, "ns"))
        self.rec.set_time(WALL_TIMELINE, timestamp=self._wall(t_ns)[0])

    @property
    def _origin(self) -> int:
        return 0 if self._origin_ns is None else self._origin_ns

    def _wall(self, t_ns: NDArray[np.int64]) -> NDArray[np.datetime64]:
        """When service times ``t_ns`` happened (UTC): interpolated between the recorder's
        (service clock, Unix time) pairs, at the clock's rate before the first and after
        the last."""
        t = t_ns * 1e-9
        at, unix = self._anchor_t, self._anchor_unix
        if len(at) == 0:  # no pair yet: this process's clocks (right in wall mode)
            at, unix = np.array([time.monotonic()]), np.array([time.time()])
        wall = np.interp(t, at, unix)
        wall = np.where(t < at[0], unix[0] + (t - at[0]), wall)
        wall = np.where(t > at[-1], unix[-1] + (t - at[-1]), wall)
        return np.round(wall * 1e9).astype(np.int64).astype("datetime64[ns]")

    def _time_columns(
        self, t_ns: NDArray[np.int64], wall: NDArray[np.datetime64] | None = None
    ) -> list[rr.TimeColumn]:
        """Rows at service times ``t_ns`` [ns] on both timelines (``wall``: when, if known
        better than from the service clock)."""
        return [
            rr.TimeColumn(TIMELINE, duration=(t_ns - self._origin).astype("timedelta64[ns]")),
            rr.TimeColumn(WALL_TIMELINE, timestamp=self._wall(t_ns) if wall is None else wall),
        ]

    def _scalars(
        self,
        entity: str,
        t_ns: Any,
        values: Any,
        seq: NDArray[np.int64] | None = None,
        wall: NDArray[np.datetime64] | None = None,
    ) -> None:
        """One column batch of an entity's Scalars (``values`` in rows)."""
        t_ns = np.asarray(t_ns, dtype=np.int64)
        if len(t_ns) == 0:
            return
        indexes = self._time_columns(t_ns, wall)
        if seq is not None:
            indexes.append(rr.TimeColumn(SEQ_TIMELINE, sequence=seq))
        v = np.asarray(values, dtype=float).reshape(len(t_ns), -1)
        columns = rr.Scalars.columns(scalars=v[:, 0] if v.shape[1] == 1 else v)
        self.rec.send_columns(entity, indexes=indexes, columns=columns)

    def _write_frames(self, t_ns: NDArray[np.int64], pose: Array, q: Array) -> None:
        """The 3-D scene of the sampled states: one IK call for all of them."""
        from control.kinematics import inverse_kinematics
        from control.pose import matrix_from_rpy

        robot = self.robot
        t = self._time_columns(t_ns)
        R = matrix_from_rpy(pose[:, 3:])
        ik = inverse_kinematics(robot, pose[:, :3], R)
        A = pose[:, None, :3] + ik.arms  # (N, 6, 3) spherical joint centres
        B = A - ik.rods  # universal joint centres
        self.rec.send_columns(
            "robot/platform",
            indexes=t,
            columns=rr.Transform3D.columns(translation=pose[:, :3], quaternion=quaternions_xyzw(R)),
        )
        self._scalars("platform/condition", t_ns, ik.condition)
        n = len(q)
        centres = np.stack(
            [q, np.broadcast_to(robot.rail_y, q.shape), np.broadcast_to(robot.rail_z, q.shape)],
            axis=-1,
        )  # (N, 6, 3)
        self.rec.send_columns(
            "robot/sliders",
            indexes=t,
            columns=rr.Boxes3D.columns(centers=centres.reshape(-1, 3)).partition([6] * n),
        )
        strips = np.stack([B, A], axis=2).reshape(-1, 2, 3).astype(np.float32)  # (N·6, 2, 3)
        self.rec.send_columns(
            "robot/rods",
            indexes=t,
            columns=rr.LineStrips3D.columns(strips=strips).partition([6] * n),
        )

    def _on_event(self, msg: dict[str, Any]) -> None:
        name, motion_id, detail = msg["event"], msg.get("motion_id"), msg.get("detail") or {}
        if name == "motion_replaced" and "at" in detail:
            self._cut_pose_cmd(float(detail["at"]))
        level = {"fault": "ERROR", "motion_replaced": "WARN", "stopped": "WARN"}.get(name, "INFO")
        text = f"{name} {motion_id or ''}".rstrip()
        if name == "motion_started":
            req = detail.get("request", {})
            self._at(msg["t"])
            self._log_frames(req)
            text += (
                f": {req.get('kind')} of {detail.get('duration', float('nan')):.3f} s, binding "
                f"limit {detail.get('binding_limit')}; request {json.dumps(req)}"
            )
        elif name == "motion_finished":
            text += f" after {detail.get('duration', float('nan')):.3f} s"
        elif name == "motion_replaced":
            text += f" by {detail.get('by')} at t = {detail.get('at', float('nan')):.3f}"
        elif name == "fault":
            text += f": {detail.get('code')}: {detail.get('message')}"
        elif detail:
            text += f": {json.dumps(detail)}"
        self._at(msg["t"])
        self.rec.log("events", rr.TextLog(text, level=level), rr.AnyValues(event=json.dumps(msg)))

    def _log_frames(self, request: dict[str, Any]) -> None:
        """The motion's tool frame (in platform coordinates, so it moves with the platform)
        and work frame (in base coordinates): the platform and base frames when absent."""
        from control.errors import PrrsError
        from control.pose import Pose

        for entity, field in (("robot/platform/tool", "tool"), ("robot/work", "work")):
            try:
                pose = Pose.from_dict(request[field], field) if field in request else None
            except PrrsError:
                pose = None
            p = np.zeros(3) if pose is None else np.asarray(pose.position, dtype=float)
            R = np.eye(3) if pose is None else pose.rotation
            quat = rr.Quaternion(xyzw=quaternions_xyzw(R[None])[0])
            self.rec.log(entity, rr.Transform3D(translation=p, quaternion=quat),
                         rr.TransformAxes3D(0.05))  # fmt: skip

    def _on_plan(self, plan: dict[str, Any]) -> None:
        from control.pose import rpy_from_matrix

        start, motion_id, summary = plan["start"], plan["motion_id"], plan["summary"]
        position, rotation = plan["position"], plan["rotation"]
        self._at(start)
        self.rec.log(
            "plans",
            rr.TextLog(
                f"plan {motion_id}: {summary['kind']} of {summary['duration']:.3f} s, "
                f"binding limit {summary['binding_limit']}, {summary['samples']} samples"
            ),
            rr.AnyValues(summary=json.dumps({"motion_id": motion_id, "start": start, **summary})),
        )
        step = max(1, len(plan["t"]) // self.cfg.path_points)
        path = np.concatenate([position[::step], position[-1:]])
        self.rec.log("robot/plan/path", rr.LineStrips3D([path]))
        target = rr.Transform3D(
            translation=position[-1],
            quaternion=rr.Quaternion(xyzw=quaternions_xyzw(rotation[-1:])[0]),
        )
        if self._targets == 0:  # the target's axes and joints first appear with the first
            # plan (static ones would stand at the origin until then); then only it moves
            self.rec.log("robot/plan/target", target, rr.TransformAxes3D(0.06))
            polygon = rr.LineStrips3D([joint_polygon(self.robot)], colors=[[250, 200, 0]])
            self.rec.log("robot/plan/target/joints", polygon)
        else:
            self.rec.log("robot/plan/target", target)
        self._targets += 1
        self._cut_pose_cmd(start)
        pose = np.column_stack([position, rpy_from_matrix(rotation)])
        self._pose_cmd_t = np.concatenate([self._pose_cmd_t, start + plan["t"]])
        self._pose_cmd = np.concatenate([self._pose_cmd, pose])

    def _cut_pose_cmd(self, t: float) -> None:
        keep = self._pose_cmd_t < t - 1e-9
        self._pose_cmd_t, self._pose_cmd = self._pose_cmd_t[keep], self._pose_cmd[keep]

    def _write_pose_cmd(self, final: bool) -> None:
        """Planned poses up to where a replacement can no longer cut them."""
        horizon = np.inf if final else self._now - self.cfg.pose_cmd_lag
        out = self._pose_cmd_t <= horizon
        if out.any():
            self._scalars("platform/pose_cmd", ns(self._pose_cmd_t[out]), self._pose_cmd[out])
            self._pose_cmd_t, self._pose_cmd = self._pose_cmd_t[~out], self._pose_cmd[~out]


def _read_batches(stream: IO[bytes]) -> Any:
    """Yield the pickled batches on ``stream`` until it closes."""
    while True:
        head = stream.read(_FRAME.size)
        if len(head) < _FRAME.size:
            return
        (n,) = _FRAME.unpack(head)
        data = stream.read(n)
        if len(data) < n:
            return
        yield pickle.loads(data)  # our own parent's pipe: trusted


def main(argv: Sequence[str] | None = None) -> int:
    """The writer process: ``python -m service.diagnostics [--save F] [--connect URL]
    [--spawn] [--name N] [--robot FILE] [--nice N]``, batches on stdin."""
    ap = argparse.ArgumentParser(prog="python -m service.diagnostics", description=main.__doc__)
    ap.add_argument("--save")
    ap.add_argument("--connect")
    ap.add_argument("--spawn", action="store_true")
    ap.add_argument("--name", default="prrs serve")
    ap.add_argument("--robot")
    ap.add_argument("--nice", type=int, default=10)
    args = ap.parse_args(argv)
    # Ends when the service closes the pipe, not on signals meant for the service.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        os.nice(args.nice)
    except OSError:
        pass
    _name_thread(b"prrs-rerun")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    from control.robot import load_robot

    sinks = Sinks(save=args.save, connect=args.connect, spawn=args.spawn, name=args.name)
    writer = Writer(load_robot(args.robot), sinks)
    log.info("diagnostics recording to %s", sinks)
    batches = 0
    for payload in _read_batches(sys.stdin.buffer):
        try:
            writer.write(payload)
        except Exception:  # one bad batch must not end the recording
            log.exception("diagnostics could not write a batch")
        batches += 1
    writer.close()
    log.info("diagnostics: %d batches written, %.2f s CPU", batches, time.process_time())
    return 0


if __name__ == "__main__":
    sys.exit(main())
