"""The service's side of the rerun diagnostics: a :class:`Recorder` that observes the
motion service and sends what it saw, in batches of arrays, to the writer process
(:mod:`service.diagnostics.writer`). It never imports rerun.

The observer call (on the service's control threads) only appends the message to a queue
of its kind. The recorder's thread moves what is queued into flat lists of floats every
``drain_period`` (so that messages die young, see :class:`RecorderConfig`) and once a
``batch_period`` pickles them as arrays down a pipe.

Why a process for the writing: in the service's own interpreter, rerun's import (~570
modules, 0.3–0.7 s of CPU) and its Python-level wrappers (most of the writing cost) held
the GIL; on a busy 2-core machine a thread holding it can be preempted, and once the
setpoint stream stopped for 125 ms while that happened: the simulated drives braked. The
service's side holds the GIL for about 3 ms per second, in steps well under a millisecond.

Signals: the writer runs in its own session, ignoring SIGINT and SIGTERM from its first
statement on (before its imports, which take a second), so a Ctrl-C or a SIGTERM to the
service's process group reaches only the service; the service then closes the pipe (the
writer's cue to write the rest and finish the file).
"""

from __future__ import annotations

import logging
import math
import os
import pickle
import struct
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from itertools import chain
from operator import itemgetter
from typing import Any

import numpy as np
from numpy.typing import NDArray

from service.diagnostics.schema import ns
from service.protocol import feedback_frame
from service.realtime import name_thread

log = logging.getLogger("prrs.diagnostics")

Array = NDArray[np.float64]

#: The length prefix of a pickled batch on the pipe to the writer.
BATCH_HEADER = struct.Struct("<Q")
#: The writer process's program: signals meant for the service are ignored before
#: anything is imported (``python -m`` would import the writer's module first, about a
#: second on a busy machine, during which a Ctrl-C of the group killed the writer, file
#: and all).
_WRITER_PROGRAM = (
    "import signal; signal.signal(signal.SIGINT, signal.SIG_IGN); "
    "signal.signal(signal.SIGTERM, signal.SIG_IGN); "
    "import sys; from service.diagnostics.writer import main; sys.exit(main(sys.argv[1:]))"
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
        name_thread(b"prrs-diagnose")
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
        servo_t, servo_v = self._list("servo.t"), self._list("servo.v")
        for m in states:
            target = (m.get("servo") or {}).get("target")
            if isinstance(target, dict) and "position" in target:
                servo_t.append(m["t"])
                servo_v.extend(target["position"])
                servo_v.extend(target.get("rpy", (0.0, 0.0, 0.0)))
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
        add("platform/servo_target", rows("servo.t", 1)[:, 0], rows("servo.v", 6))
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
            writer.stdin.write(BATCH_HEADER.pack(len(data)) + data)
            writer.stdin.flush()
        except (BrokenPipeError, OSError, ValueError):
            self._broken = True
            log.error("diagnostics: the writer process is gone (exit code %s); not recording",
                      writer.poll())  # fmt: skip


def _drain(queue: deque[Any]) -> list[Any]:
    """What is in a queue now (producers may go on appending meanwhile)."""
    return [queue.popleft() for _ in range(len(queue))]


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
