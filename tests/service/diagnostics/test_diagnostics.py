"""Diagnostics in rerun: a real `prrs serve --rerun-save` run with the simulated drives
writes a recording that reads back to what went out over zenoh, and `prrs inspect`
reports what the run's own messages say happened. Headless; real processes, no mocks."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from control import load_robot
from control.errors import PrrsError
from control.pose import matrix_from_rpy
from service.diagnostics.recording import Recording, Series, in_batches, played
from service.diagnostics.writer import quaternions_xyzw
from tests.system.stack import Stack

ROBOT = load_robot()
HOME = np.asarray(ROBOT.home.position)


@dataclass
class Run:
    rrd: Path
    cmd: list[dict[str, Any]]  # every cmd message the test's subscriber got, in order
    events: list[dict[str, Any]]
    states: list[dict[str, Any]]
    stream: dict[str, np.ndarray]  # what the drives played, from those messages

    @property
    def seqs(self) -> list[int]:
        return [m["seq"] for m in self.cmd]


def _recover(stack: Stack) -> None:
    """Reset a fault once its stop has ended (the service, not diagnostics, is under load
    here: on a busy 2-core machine a stall can trip the following-error limit)."""
    deadline = time.monotonic() + 10.0
    while stack.client.status()["fault"] is not None:
        try:
            stack.client.reset()
        except PrrsError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def _move(stack: Stack, position: np.ndarray, rpy: tuple[float, ...] = (0.0, 0.0, 0.0)) -> Any:
    try:
        return stack.client.move(position.tolist(), rpy)
    except PrrsError:
        _recover(stack)
        return None


def _wait(stack: Stack, reply: Any) -> None:
    if reply is not None and stack.client.wait(reply["motion_id"], timeout=10)["event"] == "fault":
        _recover(stack)


def _motions(stack: Stack) -> None:
    """A move, a replacement mid-motion, a stop mid-motion (whatever faults happen, the
    recording must say what went out)."""
    _recover(stack)  # the drives can brake before the first setpoints reach them on a
    # loaded machine (a start-up race of the stack, not of diagnostics)
    _wait(stack, _move(stack, HOME + [0.0, 0.06, 0.0]))
    replaced = _move(stack, HOME + [0.0, -0.08, 0.01])
    time.sleep(0.15)
    _wait(stack, _move(stack, HOME + [0.01, 0.03, -0.01], (0.02, 0.0, 0.03)))
    _wait(stack, replaced)
    _move(stack, HOME + [0.0, 0.08, 0.0])
    time.sleep(0.2)
    if stack.client.status()["fault"] is None:
        stack.client.stop()
    stack.wait_event("stopped")
    time.sleep(0.3)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Run]:
    tmp = tmp_path_factory.mktemp("diagnostics")
    rrd = tmp / "run.rrd"
    stack = Stack(tmp, serve_args=("--rerun-save", str(rrd)))
    # The 1 kHz feedback is not needed here; parsing it in this process made zenoh drop
    # setpoint batches on their way to the test when the machine was busy.
    stack.stop_recording("feedback")
    try:
        _motions(stack)
    finally:
        stack.close()  # SIGTERM: the service must complete the file on its way out
    yield Run(rrd, list(stack.cmd), list(stack.events), list(stack.states), stack.stream())


@pytest.fixture(scope="module")
def rec(run: Run) -> Recording:
    return Recording(run.rrd)


def _inspect(*args: str) -> str:
    out = subprocess.run(
        [sys.executable, "-m", "service.cli", "inspect", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_the_file_is_complete_and_holds_the_entity_tree_and_the_blueprint(
    run: Run, rec: Recording
) -> None:
    """After SIGTERM the .rrd verifies; the scene, the slider series and the event log are
    there with their static parts, and the blueprint has the views it promises."""
    rerun_cli = Path(sys.executable).with_name("rerun")
    # Written without a footer (service.diagnostics.writer.open_recording: it cost the writer
    # 40 MB per 10 min), so rerun verifies the chunks, not the manifest.
    verify = subprocess.run(
        [str(rerun_cli), "rrd", "verify", "--check-footers", "false", str(run.rrd)],
        capture_output=True,
    )
    assert verify.returncode == 0, verify.stderr.decode()
    assert rec.application_id == "prrs"
    for entity in (
        "robot/rails", "robot/sliders", "robot/rods", "robot/platform", "robot/platform/joints",
        "robot/plan/path", "robot/plan/target", "sliders/q_cmd", "sliders/qd_cmd",
        "forces/tau_ff", "sliders/q", "sliders/qd", "errors/following", "platform/pose_cmd",
        "platform/pose_est", "platform/condition", "timing/lead", "timing/period", "events",
        "plans",
    ):  # fmt: skip
        assert entity in rec.entities, entity
    rails = rec.static("robot/rails", "LineStrips3D:strips")
    assert rails is not None and np.asarray(rails).size == 6 * 2 * 3
    assert rec.static("sliders/q_cmd", "SeriesLines:names") == [[f"slider {i}" for i in range(6)]]
    assert rec.static("robot/sliders", "Boxes3D:labels") == [[f"chain {i}" for i in range(6)]]
    # Six boxes and six rods per frame, moving at a rate a viewer can follow (30 Hz).
    boxes = rec.series("robot/sliders", "Boxes3D:centers")
    assert boxes.values.shape[1] == 6 * 3
    rate = (len(boxes.t) - 1) / (boxes.t[-1] - boxes.t[0])  # frames come from ~50 Hz states
    assert 25.0 <= rate <= 35.0, rate
    kinds = {(v.kind, v.name) for v in rec.views}
    for view in (("3D", "robot"), ("TimeSeries", "slider positions"),
                 ("TimeSeries", "following errors"), ("TimeSeries", "feedforward forces"),
                 ("TextLog", "events")):  # fmt: skip
        assert view in kinds, view
    # The measured 3-D scene agrees with itself: each rod starts at its slider.
    rods = rec.series("robot/rods", "LineStrips3D:strips")
    assert np.array_equal(rods.t_ns, boxes.t_ns)
    start = rods.values.reshape(len(rods), 6, 2, 3)[:, :, 0]
    np.testing.assert_allclose(start, boxes.values.reshape(len(boxes), 6, 3), atol=1e-5)


def _rows(series: Series, seqs: set[int]) -> Series:
    """The rows of the batches numbered ``seqs``."""
    assert series.seq is not None
    keep = np.isin(series.seq, sorted(seqs))
    return Series(series.entity, series.component, series.t_ns[keep], series.values[keep],
                  series.seq[keep])  # fmt: skip


def test_commanded_positions_equal_the_commands_sent_sample_by_sample(
    run: Run, rec: Recording
) -> None:
    """Every cmd message the test got over zenoh is in the recording, sample for sample:
    same timestamps (to the nanosecond, the timeline's unit), same values (float64 exact).
    The recording may hold more: the recorder sees each batch before it is published, and
    on a busy machine zenoh drops some on their way to a slow subscriber (this test)."""
    seqs = run.seqs
    assert seqs == sorted(seqs) and len(seqs) > 100  # fewer, longer batches on the sim clock
    got = set(seqs)
    q = in_batches(rec.series("sliders/q_cmd"))
    assert q.seq is not None
    assert got <= set(q.seq.tolist())
    sent_t = np.round(np.array([s["t"] for m in run.cmd for s in m["samples"]]) * 1e9)
    for entity, key in (("sliders/q_cmd", "q"), ("sliders/qd_cmd", "qd"),
                        ("forces/tau_ff", "tau_ff")):  # fmt: skip
        series = _rows(in_batches(rec.series(entity)), got)
        sent = np.array([s[key] for m in run.cmd for s in m["samples"]])
        assert np.array_equal(series.t_ns, sent_t.astype(np.int64)), entity
        assert np.array_equal(series.seq, [m["seq"] for m in run.cmd for _ in m["samples"]])
        assert np.array_equal(series.values, sent), entity
    # The read-back's rule for what the drives played, on those batches, is the test's
    # own (Stack.stream) on the messages.
    p = played(_rows(q, got))
    assert np.array_equal(p.t_ns, np.round(run.stream["t"] * 1e9).astype(np.int64))
    assert np.array_equal(p.values, run.stream["q"])
    # And on every batch recorded: one setpoint per 1 ms, no hole, from start to end.
    whole = played(q)
    assert np.all(np.diff(whole.t_ns) == 1_000_000)


def _peak_played(messages: dict[int, list[tuple[float, Any]]]) -> np.ndarray:
    """Max |value| per slider of what the drives play from batches {seq: [(t, values)]}:
    each batch supersedes from its first timestamp on (Stack.stream's rule)."""
    t: list[float] = []
    rows: list[Any] = []
    for k in sorted(messages):
        batch = messages[k]
        while t and t[-1] >= batch[0][0] - 1e-6:
            t.pop()
            rows.pop()
        t += [x for x, _ in batch]
        rows += [v for _, v in batch]
    return np.abs(np.asarray(rows, dtype=float)).max(axis=0)


def test_played_keeps_what_a_later_batch_did_not_supersede() -> None:
    """The read-back rule on a rewind: batch 2 starts inside batch 1 and replaces its tail;
    rows arrive sorted by time (as rerun stores them) and are put back in sending order."""
    t = np.array([1, 2, 3, 4, 5, 3, 4, 5, 6]) * 1_000_000  # ns
    seq = np.array([1, 1, 1, 1, 1, 2, 2, 2, 2])
    v = np.array([[10], [20], [30], [40], [50], [31], [41], [51], [61]], dtype=float)
    order = np.lexsort((seq, t))  # how the file returns them: by time
    s = Series("sliders/q_cmd", "Scalars:scalars", t[order], v[order], seq[order])
    sent = in_batches(s)
    assert sent.values.ravel().tolist() == [10, 20, 30, 40, 50, 31, 41, 51, 61]
    p = played(sent)
    assert (p.t_ns // 1_000_000).tolist() == [1, 2, 3, 4, 5, 6]
    assert p.values.ravel().tolist() == [10, 20, 31, 41, 51, 61]


def test_inspect_reports_the_runs_own_figures(run: Run, rec: Recording) -> None:
    """Motion durations as the service's events said, peak |tau_ff| per slider as the
    commands that went out, the faults as reported, and the stop."""
    summary = json.loads(_inspect(str(run.rrd), "--json"))
    motions = {m["motion_id"]: m for m in summary["motions"]}
    started = [e for e in run.events if e["event"] == "motion_started"]
    assert started and {e["motion_id"] for e in started} <= set(motions)
    for e in run.events:
        m = motions.get(e["motion_id"]) if e["motion_id"] else None
        if e["event"] == "motion_finished":
            assert m is not None and m["outcome"] == "finished"
            assert m["duration"] == pytest.approx(e["detail"]["duration"], abs=1e-9)
        elif e["event"] == "motion_replaced":
            assert m is not None and m["outcome"] == f"replaced by {e['detail']['by']}"
            ran = max(0.0, e["detail"]["at"] - m["starts_at"])  # 0: replaced before it began
            assert m["duration"] == pytest.approx(ran, abs=1e-9)
    # The peak force of what the drives played, from the test's own messages; for batches
    # sent before the test subscribed, or dropped by zenoh on their way to it, the
    # recording's copy stands in.
    tau = in_batches(rec.series("forces/tau_ff"))
    assert tau.seq is not None
    messages = {m["seq"]: [(s["t"], s["tau_ff"]) for s in m["samples"]] for m in run.cmd}
    for k in set(tau.seq.tolist()) - set(messages):
        rows = tau.seq == k
        messages[k] = list(zip((tau.t_ns[rows] * 1e-9).tolist(), tau.values[rows], strict=True))
    np.testing.assert_array_equal(summary["peak_tau_ff"], _peak_played(messages))
    faults = [e for e in run.events if e["event"] == "fault"]
    assert [f["code"] for f in summary["faults"]] == [f["detail"]["code"] for f in faults]
    assert len(summary["stops"]) == sum(e["event"] == "stopped" for e in run.events) >= 1
    # The following error: the largest in the recording's state rows, which hold every
    # state message the test saw (it may have missed some).
    err = np.abs(rec.series("errors/following").values).max(axis=0)
    np.testing.assert_array_equal(summary["max_following_error"], err)
    seen = np.abs([s["following_error"] for s in run.states if s["following_error"]]).max(axis=0)
    assert (seen <= err).all()
    # And for people: the same motions and figures.
    text = _inspect(str(run.rrd))
    for mid in motions:
        assert mid in text
    assert "peak |tau_ff| [N]" in text and "max |following err|" in text


def test_csv_export_of_one_series(run: Run, rec: Recording) -> None:
    """`--csv forces/tau_ff`: t and six columns, what the drives played, exact; and the
    drives played what the test's messages say wherever it has the messages."""
    rows = list(csv.reader(io.StringIO(_inspect(str(run.rrd), "--csv", "forces/tau_ff"))))
    assert rows[0] == ["t"] + [f"slider {i}" for i in range(6)]
    data = np.array(rows[1:], dtype=float)
    t_ns = np.round(data[:, 0] * 1e9).astype(np.int64)
    whole = played(in_batches(rec.series("forces/tau_ff")))
    assert np.array_equal(t_ns, whole.t_ns) and np.array_equal(data[:, 1:], whole.values)
    at = np.isin(t_ns, np.round(run.stream["t"] * 1e9).astype(np.int64))
    agree = np.isin(np.round(run.stream["t"] * 1e9).astype(np.int64), t_ns[at])
    assert agree.all()
    same = (data[at, 1:] == run.stream["tau_ff"]).all(axis=1)
    # A sample differs only where a batch zenoh dropped on the way to the test replaced it.
    assert same.mean() > 0.95, same.mean()


def test_quaternions_for_rerun_match_the_rotations() -> None:
    """x, y, z, w from rotation matrices: rotating by the quaternion is rotating by R."""
    rng = np.random.default_rng(6)
    R = matrix_from_rpy(rng.uniform(-0.5, 0.5, (50, 3)))
    xyzw = quaternions_xyzw(R)
    v, w = xyzw[:, :3], xyzw[:, 3:]
    p = rng.normal(size=(50, 3))
    # p' = p + 2w (v × p) + 2 v × (v × p)
    vp = np.cross(v, p)
    rotated = p + 2 * w * vp + 2 * np.cross(v, vp)
    np.testing.assert_allclose(rotated, np.einsum("nij,nj->ni", R, p), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(xyzw, axis=1), 1.0, atol=1e-15)


# ---- signals: everything observed before a Ctrl-C is in the file --------------------

ROOT = Path(__file__).resolve().parents[3]

#: A stand-in for `prrs serve --rerun-save`: feeds a recorder one planned motion (its plan,
#: events, every setpoint, 100 Hz states, 1 kHz feedback) on a service clock starting at
#: 1000 s, starts the recorder, says "ready" and waits for SIGINT or SIGTERM, then closes
#: the recorder as the service does.
_FAKE_SERVICE = r"""
import json, signal, sys, threading, time
import numpy as np
from control import load_robot
from planner.plan import plan
from planner.request import parse_request
from service.diagnostics.recorder import Recorder, Sinks

done = threading.Event()
for sig in (signal.SIGINT, signal.SIGTERM):
    signal.signal(sig, lambda *_: done.set())
robot = load_robot()
target = {"position": list(np.add(robot.home.position, [0.0, 0.02, 0.0]))}
traj = plan(robot, parse_request({"kind": "ptp", "target": target}))
t0, start = 1000.0, 1000.5
rec = Recorder(Sinks(save=sys.argv[1]))
rec.set_clock(lambda: start + traj.duration + 0.5, origin=t0)
rec("event", {"t": start - 0.01, "event": "motion_started", "motion_id": "m1",
              "detail": {"request": {"kind": "ptp", "target": target}, **traj.summary()}})
rec("plan", {"motion_id": "m1", "start": start, "trajectory": traj})
t = start + traj.t
for seq, k in enumerate(range(0, len(t), 20)):
    rec("cmd", {"seq": seq, "motion_id": "m1", "samples": [
        {"t": float(t[i]), "q": traj.q[i].tolist(), "qd": traj.qd[i].tolist(),
         "qdd": traj.qdd[i].tolist(), "tau_ff": traj.tau_ff[i].tolist()}
        for i in range(k, min(k + 20, len(t)))]})
for i in range(len(t)):
    rec("feedback", {"t": float(t[i]), "q": traj.q[i].tolist(), "qd": traj.qd[i].tolist()})
    if i % 10 == 0:
        rec("state", {"t": float(t[i]), "q": traj.q[i].tolist(), "following_error": [0.0] * 6,
                      "pose": {"position": traj.position[i].tolist(), "rpy": traj.rpy[i].tolist()}})
rec("event", {"t": float(t[-1]), "event": "motion_finished", "motion_id": "m1",
              "detail": {"duration": traj.duration}})
rec.start()
print(json.dumps({"ready": True, "samples": len(t), "t_first": float(t[0]),
                  "t_last": float(t[-1]), "unix": time.time()}), flush=True)
done.wait(60)
rec.close()
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_the_process_group_while_the_writer_starts_loses_nothing(
    tmp_path: Path, sig: int
) -> None:
    """Ctrl-C (SIGINT to the whole process group) or SIGTERM at once after the recorder
    started, while its writer process is still importing: the writer survives, the
    service's side hands it everything, and the .rrd holds the whole motion, with the
    ``time`` timeline from 0 at the service's origin and ``wall_time`` when it happened.
    No process prints a traceback."""
    rrd = tmp_path / "signalled.rrd"
    child = subprocess.Popen(
        [sys.executable, "-c", _FAKE_SERVICE, str(rrd)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own group, as a terminal's job: the signal goes to all
    )
    try:
        assert child.stdout is not None
        ready = json.loads(child.stdout.readline())
        began = time.monotonic()
        os.killpg(child.pid, sig)
        _, err = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
    closed = time.monotonic() - began
    assert child.returncode == 0, err
    assert "Traceback" not in err, err
    rec = Recording(rrd)
    q = rec.series("sliders/q_cmd")
    assert len(q) == ready["samples"]  # every setpoint fed before the signal
    assert q.t[0] == pytest.approx(ready["t_first"]) and q.t[-1] == pytest.approx(ready["t_last"])
    assert len(rec.series("sliders/q")) == ready["samples"]
    events = [json.loads(e)["event"] for e in rec.texts("events", "event").values]
    assert events == ["motion_started", "motion_finished"]
    assert "plans" in rec.entities and "platform/pose_cmd" in rec.entities
    # The time axis starts at the origin the service gave (1000 s on its clock) ...
    assert rec.origin_ns == 1000 * 10**9
    # ... and the wall clock says when: within the seconds the child ran.
    assert rec.started_at is not None
    assert ready["unix"] - 120 < rec.started_at < ready["unix"] + 1
    print(f"\n{signal.Signals(sig).name}: recording complete {closed:.2f} s after the signal")


def test_the_recording_shows_the_tool_and_work_frames(tmp_path: Path) -> None:
    """`prrs run --rerun-save` of a move in tool and work frames: the recording holds the
    tool frame under the platform and the work frame in the base, where the request put
    them (and the plain frames for a move without them)."""
    script = tmp_path / "frames.json"
    tool, work = [0.0, 0.01, 0.06], [0.0, 0.0, -0.1282]
    script.write_text(json.dumps({"steps": [
        {"request": {"kind": "ptp", "target": {"position": [0, 0, 0.06]},
                     "tool": {"position": tool}, "work": {"position": work}}},
        {"request": {"kind": "ptp", "target": {"position": list(HOME)}}},
    ]}))  # fmt: skip
    rrd = tmp_path / "frames.rrd"
    out = subprocess.run(
        [sys.executable, "-m", "service.cli", "run", str(script), "--json", "--rerun-save",
         str(rrd)], capture_output=True, text=True, timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    rec = Recording(rrd)
    for entity, where in (("robot/platform/tool", tool), ("robot/work", work)):
        s = rec.series(entity, "Transform3D:translation")
        assert len(s) == 2
        np.testing.assert_allclose(np.asarray(s.values)[0], where, atol=1e-12)
        np.testing.assert_allclose(np.asarray(s.values)[1], [0, 0, 0], atol=1e-12)
