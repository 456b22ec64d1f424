"""The writer process of the rerun diagnostics: the batches of a
:class:`~service.diagnostics.recorder.Recorder` into a recording.

It runs as ``python -m service.diagnostics.writer`` (10 nice levels below the service),
reads the batches from its standard input and sends each entity's rows to a
``rr.RecordingStream`` as one column batch (``send_columns``: a call costs 0.1–0.5 ms
however long the column; a ``log`` per sample would cost that per sample), computes the
IK of the 3-D frames, logs events and plans, and closes the sinks when the pipe closes.
A writer whose service died reads the end of its pipe and finishes the same way. The
names it writes are :mod:`service.diagnostics.schema`'s; the layout
:mod:`service.diagnostics.blueprint`'s.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import pickle
import signal
import socket
import sys
import time
import urllib.parse
import uuid
from collections.abc import Sequence
from typing import IO, TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from control.robot import Robot
from service.diagnostics.blueprint import generate_blueprint
from service.diagnostics.recorder import BATCH_HEADER, RecorderConfig, Sinks
from service.diagnostics.schema import (
    APPLICATION_ID,
    CHAIN_COLOURS,
    CLOCK_ENTITY,
    POSE,
    POSE_COLOURS,
    SEQ_TIMELINE,
    SERIES,
    SLIDER_HALF_SIZE,
    SLIDERS,
    TIMELINE,
    WALL_TIMELINE,
    ns,
)
from service.realtime import name_thread

if TYPE_CHECKING:
    import rerun as rr

log = logging.getLogger("prrs.diagnostics")

Array = NDArray[np.float64]


def import_rerun() -> None:
    """Import rerun into this module's namespace (``rr``): only the writer process needs
    it, and importing it takes 0.3–0.7 s of CPU."""
    global rr
    import rerun as rr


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


def read_batches(stream: IO[bytes]) -> Any:
    """Yield the pickled batches on ``stream`` until it closes."""
    while True:
        head = stream.read(BATCH_HEADER.size)
        if len(head) < BATCH_HEADER.size:
            return
        (n,) = BATCH_HEADER.unpack(head)
        data = stream.read(n)
        if len(data) < n:
            return
        yield pickle.loads(data)  # our own parent's pipe: trusted


def main(argv: Sequence[str] | None = None) -> int:
    """The writer process: ``python -m service.diagnostics.writer [--save F] [--connect URL]
    [--spawn] [--name N] [--robot FILE] [--nice N]``, batches on stdin."""
    ap = argparse.ArgumentParser(
        prog="python -m service.diagnostics.writer", description=main.__doc__
    )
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
    name_thread(b"prrs-rerun")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    from control.robot import load_robot

    sinks = Sinks(save=args.save, connect=args.connect, spawn=args.spawn, name=args.name)
    writer = Writer(load_robot(args.robot), sinks)
    log.info("diagnostics recording to %s", sinks)
    batches = 0
    for payload in read_batches(sys.stdin.buffer):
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
