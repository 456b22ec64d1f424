"""The commanded timeline: which slider setpoint holds at every instant of the service
clock, built from planned trajectories spliced one after another.

Samples sit on a fixed grid t_k = k·dt of the service clock. A trajectory is spliced in
at a grid time t_s: from t_s on it replaces whatever was planned (the drives are told the
same: a new batch supersedes earlier samples from its first timestamp on). After the last
segment ends, the timeline holds its final pose at rest, with the static feedforward force
that holds the platform against gravity. The timeline knows nothing of zenoh; the node
reads samples out of it and publishes them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from control.dynamics import MODELS
from control.kinematics import inverse_kinematics
from control.robot import Robot
from planner.trajectory import PlatformState, Trajectory

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Segment:
    """A trajectory played from grid time ``start`` [s] on the service clock."""

    trajectory: Trajectory
    start: float
    motion_id: str | None  # None for stops and servo plans
    cut: float = math.inf  # the last sample time kept when a splice cut it short
    servo_seq: int | None = None  # a servo plan: the stream message it answers

    @property
    def end(self) -> float:
        return min(self.start + self.trajectory.duration, self.cut)

    @property
    def was_cut(self) -> bool:
        return self.cut < self.start + self.trajectory.duration - 1e-12


@dataclass(frozen=True, eq=False)
class Samples:
    """A run of consecutive grid samples, all from one segment (or the hold)."""

    t: Array  # (K,)
    q: Array  # (K, 6)
    qd: Array
    qdd: Array
    tau_ff: Array
    motion_id: str | None
    servo_seq: int | None = None

    def to_messages(self) -> list[dict[str, object]]:
        t, q, qd, qdd, tau = (a.tolist() for a in (self.t, self.q, self.qd, self.qdd, self.tau_ff))
        return [
            {"t": t[k], "q": q[k], "qd": qd[k], "qdd": qdd[k], "tau_ff": tau[k]}
            for k in range(len(t))
        ]


@dataclass(frozen=True, eq=False)
class Hold:
    """Holding still at a pose: the state and the setpoint that keep it there."""

    state: PlatformState
    q: Array  # (6,) slider positions
    tau: Array  # (6,) feedforward that holds the platform against gravity


class Timeline:
    """Segments in time order, and the holds between and after them. Not thread-safe: the
    node guards it with its lock.

    A hold is in force from the end of the segment that led to it until the next segment
    starts: before the first segment, the pose the robot held when it was spliced in;
    after the last, where the last one ends.
    """

    def __init__(self, robot: Robot, hold: PlatformState, dt: float, model: str = "complete"):
        self.robot, self.dt, self.model = robot, dt, model
        self.segments: list[Segment] = []
        self._holds: list[tuple[float, Hold]] = [(-math.inf, self._hold(hold))]

    def _hold(self, state: PlatformState) -> Hold:
        ik = inverse_kinematics(self.robot, state.position, state.rotation)
        zero = np.zeros((1, 6))
        rest = PlatformState(state.position, state.rotation, np.zeros(6), np.zeros(6))
        return Hold(rest, ik.sliders[0], MODELS[self.model](self.robot, ik, zero, zero)[0])

    def hold_at(self, t: float) -> Hold:
        """The hold in force at ``t`` when no segment covers it."""
        for t_from, hold in reversed(self._holds):
            if t_from <= t + 1e-12:
                return hold
        return self._holds[0][1]

    @property
    def final_hold(self) -> Hold:
        return self._holds[-1][1]

    def grid(self, t: float) -> float:
        """The first grid time at or after ``t``."""
        return math.ceil(t / self.dt - 1e-6) * self.dt

    def segment_at(self, t: float) -> Segment | None:
        """The segment in force at time ``t`` (None: holding)."""
        for seg in reversed(self.segments):
            if seg.start <= t + 1e-12:
                return seg if t <= seg.end + 1e-12 else None
        return None

    def state_at(self, t: float) -> PlatformState:
        """The commanded platform state at grid time ``t``."""
        seg = self.segment_at(t)
        if seg is None:
            return self.hold_at(t).state
        k = round((t - seg.start) / self.dt)
        return seg.trajectory.state(min(k, len(seg.trajectory.t) - 1))

    def q_at(self, t: float) -> Array:
        """Commanded slider positions at any time (the sample in force then)."""
        seg = self.segment_at(t)
        if seg is None:
            return self.hold_at(t).q
        k = math.floor((t - seg.start) / self.dt + 1e-9)
        return seg.trajectory.q[min(max(k, 0), len(seg.trajectory.t) - 1)]

    def splice(self, segments: list[Segment]) -> list[Segment]:
        """Replace everything from ``segments[0].start`` on; returns the segments cut short
        or dropped (their motions were replaced)."""
        t0 = segments[0].start
        replaced = [s for s in self.segments if s.end > t0 - 1e-12]
        kept = [s for s in self.segments if s.start < t0 - 1e-12]
        self.segments = [
            dataclasses.replace(s, cut=t0 - self.dt) if s.end > t0 - 1e-12 else s for s in kept
        ]
        self.segments.extend(segments)
        last = segments[-1]
        self._holds = [h for h in self._holds if h[0] < t0 - 1e-12]
        self._holds.append(
            (last.end, self._hold(last.trajectory.state(len(last.trajectory.t) - 1)))
        )
        return replaced

    def prune(self, before: float) -> list[Segment]:
        """Forget segments that ended before ``before``; returns them (they finished)."""
        done = [s for s in self.segments if s.end < before]
        self.segments = [s for s in self.segments if s.end >= before]
        current = [i for i, h in enumerate(self._holds) if h[0] <= before]
        if current:  # holds that ended before the one in force now are of no further use
            self._holds = self._holds[current[-1] :]
        return done

    def samples(self, t_from: float, t_to: float) -> list[Samples]:
        """Grid samples with t_from < t ≤ t_to, in runs that each come from one segment."""
        # t_from is always a grid time (the last sample sent): round, never floor, so that
        # float error at service-clock magnitudes (~1e4 s) cannot skip or repeat a sample.
        first = round(t_from / self.dt) + 1
        last = math.floor(t_to / self.dt + 1e-6)
        runs: list[Samples] = []
        k = first
        while k <= last:
            t = k * self.dt
            seg = self.segment_at(t)
            if seg is None:  # hold until the next segment starts, or to the end
                nxt = [s.start for s in self.segments if s.start > t + 1e-12]
                stop = min(last, round(min(nxt) / self.dt) - 1) if nxt else last
                n = stop - k + 1
                ts = (np.arange(k, stop + 1) * self.dt).astype(np.float64)
                zero = np.zeros((n, 6))
                hold = self.hold_at(t)
                q, tau = np.tile(hold.q, (n, 1)), np.tile(hold.tau, (n, 1))
                runs.append(Samples(ts, q, zero, zero, tau, None))
                k = stop + 1
                continue
            tr = seg.trajectory
            j0 = round((t - seg.start) / self.dt)
            j1 = min(len(tr.t) - 1, j0 + (last - k))
            j1 = min(j1, round((seg.end - seg.start) / self.dt))  # a cut segment stops early
            sl = slice(j0, j1 + 1)
            ts = seg.start + tr.t[sl]
            runs.append(Samples(ts, tr.q[sl], tr.qd[sl], tr.qdd[sl], tr.tau_ff[sl], seg.motion_id,
                                seg.servo_seq))  # fmt: skip
            k += j1 - j0 + 1
        return runs
