"""A servo stream delivered on the simulated clock: targets at simulated instants, with a
seeded jitter and seeded drops, each message taken by the service while time stands.

:func:`schedule` is the sender's side, a pure function: the targets (times and poses,
resampled at ``rate`` if given) become messages numbered in sending order, each delayed by
a jitter uniform in [0, ``jitter``] and lost with probability ``drop``, drawn from
``numpy.random.default_rng(seed)``; they arrive in order of arrival, so a message
overtaken by a later one arrives after it and is stale. :func:`deliver` runs simulated
time to each arrival, publishes the message, and lets time go on only once the service has
taken it (its ``servo_handled`` count): the same script gives the same run to the bit.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from control.errors import InvalidRequestError, is_finite_number

if TYPE_CHECKING:
    from service.stack.runner import SimRun

#: Messages in one stream at most (ten minutes at 1 kHz).
MAX_MESSAGES = 600_000
#: Rows of a CSV file: t, x, y, z[, roll, pitch, yaw] (SI).
CSV_FIELDS = ("t", "x", "y", "z", "roll", "pitch", "yaw")


@dataclass(frozen=True)
class Delivery:
    """One message: when it arrives [s from the stream's start], its number in sending
    order, when it was sent (its ``t``) and the pose [x, y, z, roll, pitch, yaw]."""

    arrives: float
    seq: int
    sent: float
    pose: tuple[float, ...]


Targets = tuple[list[float], list[list[float]]]  # times [s], poses [x, y, z, r, p, y]


def read_csv(path: str | Path, *, mm: bool = False, deg: bool = False) -> Targets:
    """The times and poses of a CSV file with a header ``t,x,y,z[,roll,pitch,yaw]``
    (``mm``: positions in millimetres; ``deg``: angles in degrees)."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise InvalidRequestError(f"servo file {path}: {exc.strerror}", field="file") from None
    times: list[float] = []
    poses: list[list[float]] = []
    for i, row in enumerate(rows):
        try:
            t = float(row["t"])
            xyz = [float(row[k]) * (1e-3 if mm else 1.0) for k in ("x", "y", "z")]
            rpy = [float(row.get(k) or 0.0) for k in ("roll", "pitch", "yaw")]
        except (KeyError, TypeError, ValueError):
            raise InvalidRequestError(
                f"servo file {path}: row {i + 2}: expected numbers in columns "
                f"{','.join(CSV_FIELDS)}",
                field="file",
            ) from None
        times.append(t)
        poses.append(xyz + (list(np.radians(rpy)) if deg else rpy))
    return times, poses


def check_targets(times: Any, poses: Any, where: str = "servo") -> Targets:
    """Times (increasing, finite, ≥ 0) and poses (6 finite numbers each, or 3: no rotation)."""
    if not (isinstance(times, list) and isinstance(poses, list) and len(times) == len(poses)):
        raise InvalidRequestError(
            f"{where}: times and poses must be lists of one length", field="times"
        )
    if not 1 <= len(times) <= MAX_MESSAGES:
        raise InvalidRequestError(f"{where}: 1 to {MAX_MESSAGES} targets", field="times")
    out_p: list[list[float]] = []
    last = -np.inf
    for i, (t, p) in enumerate(zip(times, poses, strict=True)):
        if not is_finite_number(t) or t < 0 or t <= last:
            raise InvalidRequestError(f"{where}: times[{i}]: expected increasing seconds ≥ 0",
                                      field="times")  # fmt: skip
        last = t
        if not (isinstance(p, list) and len(p) in (3, 6) and all(map(is_finite_number, p))):
            raise InvalidRequestError(
                f"{where}: poses[{i}]: expected [x, y, z] or [x, y, z, roll, pitch, yaw]",
                field="poses",
            )
        out_p.append([float(x) for x in p] + [0.0] * (6 - len(p)))
    return [float(t) for t in times], out_p


def resample(times: Sequence[float], poses: Sequence[Sequence[float]], rate: float) -> Targets:
    """The targets at ``rate`` [Hz] from the first time to the last, linearly interpolated
    per coordinate (poses vary slowly between rows: rpy is interpolated as numbers)."""
    t = np.asarray(times, dtype=float)
    x = np.asarray(poses, dtype=float)
    n = int(np.floor((t[-1] - t[0]) * rate + 1e-9)) + 1
    ts = t[0] + np.arange(n) / rate
    out = np.column_stack([np.interp(ts, t, x[:, k]) for k in range(x.shape[1])])
    return ts.tolist(), out.tolist()


def schedule(
    times: Sequence[float],
    poses: Sequence[Sequence[float]],
    *,
    jitter: float = 0.0,
    drop: float = 0.0,
    seed: int = 0,
) -> list[Delivery]:
    """The messages as they arrive (module docstring)."""
    rng = np.random.default_rng(seed)
    n = len(times)
    delay = rng.uniform(0.0, jitter, n) if jitter > 0 else np.zeros(n)
    lost = rng.random(n) < drop if drop > 0 else np.zeros(n, dtype=bool)
    out = [
        Delivery(float(times[i] + delay[i]), i, float(times[i]), tuple(poses[i]))
        for i in range(n)
        if not lost[i]
    ]
    out.sort(key=lambda d: (d.arrives, d.seq))
    return out


def message(session: str, d: Delivery) -> bytes:
    """The ``{ns}/servo`` message of one delivery."""
    pose = {"position": list(d.pose[:3]), "rpy": list(d.pose[3:6])}
    return json.dumps({"session": session, "seq": d.seq, "pose": pose, "t": d.sent}).encode()


def deliver(run: SimRun, session: str, deliveries: Sequence[Delivery], start: float) -> int:
    """Deliver the messages at ``start`` + their arrival times on the simulated clock;
    returns how many went out. Each is published once time stands there, and time goes on
    once the service has taken it."""
    key = run.keys["servo"]
    pub = run.session.declare_publisher(key)
    seen = [-1]  # the latest servo_seq seen on {ns}/cmd

    def on_cmd(sample: Any) -> None:
        msg = json.loads(sample.payload.to_bytes())
        if isinstance(msg.get("servo_seq"), int):
            seen[0] = max(seen[0], msg["servo_seq"])

    sub = run.session.declare_subscriber(run.keys["cmd"], on_cmd)
    try:
        handled = int(run.client.request("status", b'{"brief":true}')["servo_handled"])
        for d in deliveries:
            run.run_until(start + d.arrives)
            pub.put(message(session, d))
            handled += 1
            run.wait_servo(handled, lambda: seen[0])
    finally:
        pub.undeclare()
        sub.undeclare()
    return len(deliveries)


def commanded_poses(robot: Any, q: np.ndarray) -> np.ndarray:
    """The platform poses (N, 6) [x, y, z, roll, pitch, yaw] the slider setpoints q (N, 6)
    command (forward kinematics, each from the one before)."""
    from control.kinematics import forward_kinematics

    out = np.empty((len(q), 6))
    guess = None
    for k in range(len(q)):
        fk = forward_kinematics(robot, q[k], guess)
        guess = (fk.position, fk.rotation)
        out[k] = np.concatenate([fk.position, fk.rpy])
    return out


def tracking_lag(
    t_cmd: np.ndarray,
    x_cmd: np.ndarray,
    t_target: np.ndarray,
    x_target: np.ndarray,
    *,
    longest: float = 0.2,
    step: float = 1e-3,
) -> tuple[float, float]:
    """The lag d [s] in [0, ``longest``] (on a grid of ``step``) that minimises the RMS
    [m] of the position of the commanded pose against the target sent d earlier,
    RMS(d) = sqrt(mean_k ‖x_cmd(t_k) − x_target(t_k − d)‖²) over the commanded samples
    t_k whose t_k − d lies inside the targets' time span (targets linearly interpolated),
    and that minimum RMS: (d, RMS(d))."""
    best = (0.0, float("inf"))
    for d in np.arange(0.0, longest + 1e-12, step):
        tk = t_cmd - d
        m = (tk >= t_target[0]) & (tk <= t_target[-1])
        if m.sum() < 2:
            continue
        ref = np.column_stack([np.interp(tk[m], t_target, x_target[:, i]) for i in range(3)])
        rms = float(np.sqrt(np.mean(np.sum((x_cmd[m, :3] - ref) ** 2, axis=1))))
        if rms < best[1]:
            best = (float(d), rms)
    return best
