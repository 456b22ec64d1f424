"""Execution tests of your own, on the simulated clock: exact on any machine.

:func:`sim_robot` starts the motion service and the simulated drives (MuJoCo) as real
processes on loopback, on the simulated clock with time handed out by your test: nothing
moves between two of your calls, so a request lands at the same simulated instant
whatever the host, and every run gives the same numbers to the bit::

    from service.testing import sim_robot

    def test_a_move_arrives(tmp_path):
        with sim_robot(tmp_path) as robot:
            reply = robot.client.move([0.0, 0.1, -0.1282])
            end = robot.wait(reply["motion_id"])          # runs simulated time to the end
            assert end["event"] == "motion_finished"
            assert end["detail"]["position_error"] < 1e-6
            fb = robot.feedback()                         # measured t, q, qd; true pose
            assert abs(fb["true_position"][-1][1] - 0.1) < 1e-5
            robot.advance(0.2)                            # 0.2 s more of simulated time

``robot`` is a :class:`service.stack.runner.SimRun` with recording on: ``client`` (a
:class:`service.client.Client`), ``t`` (simulated time), ``run_until(t)``,
``advance(dt)``, ``wait(motion_id)``, ``wait_event(name)``, ``events``, ``true_pose()``,
``drives()`` (time and feedback SHA-256), ``stream()`` (the setpoints the drives play)
and :func:`feedback` below. Flags of ``prrs sim`` (the plant: ``--payload 15``,
``--noise 1e-6 0``, ...; ``--sim-timeout``) go in ``plant_args``, flags of
``prrs serve`` in ``serve_args``.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from service.stack.runner import SimRun


class SimRobot(SimRun):
    """A :class:`SimRun` that records what the drives measured."""

    def feedback(self) -> dict[str, np.ndarray]:
        """Every feedback sample up to now: ``t`` (N,), ``q`` and ``qd`` (N, 6) as
        measured, ``true_position`` (N, 3) and ``true_rotation`` (N, 3, 3) of the plant."""
        # The drives' own frames (not what a test itself published there), each sample once:
        # a repeat adds only what the recorder missed (a fresh stack's t = 0, published
        # before the recorder joined, arrives as a repeat).
        keys = ("t", "q", "qd", "true_position", "true_rotation")
        frames, last = [], -np.inf
        for m in self.stack.seen("feedback"):
            f = m.get("frame", {})
            if m.get("repeat") and "true_position" in m:  # a repeat is its last sample
                f = {k: [m[k]] for k in keys}
            if "true_position" not in f:
                continue
            t = np.asarray(f["t"], dtype=float).reshape(-1)
            new = t > last + 1e-12
            if m.get("repeat") and not new.any():
                continue
            frames.append({k: np.asarray(f[k], dtype=float).reshape(len(t), -1)[new] for k in keys})
            last = max(last, float(t[-1]))

        def column(key: str, width: int) -> np.ndarray:
            rows = [f[key].reshape(-1, width) for f in frames]
            return np.concatenate(rows) if rows else np.empty((0, width))

        return {
            "t": column("t", 1)[:, 0],
            "q": column("q", 6),
            "qd": column("qd", 6),
            "true_position": column("true_position", 3),
            "true_rotation": column("true_rotation", 9).reshape(-1, 3, 3),
        }

    def stream(self) -> dict[str, np.ndarray]:
        """The setpoints the drives play (later batches supersede earlier samples)."""
        return self.stack.stream()


@contextmanager
def sim_robot(
    tmp: Path,
    *,
    robot_file: str | None = None,
    plant_args: Sequence[str] = (),
    serve_args: Sequence[str] = (),
    drives: str = "sim",
    drives_config: str | None = None,
) -> Iterator[SimRobot]:
    """A service and simulated drives on the simulated clock (see the module docstring);
    everything is stopped when the block ends. Logs go to ``tmp``. ``drives="canopen"``:
    the CiA 402 master over CANopen with simulated CiA 402 drives (``prrs canopen
    --simulate``, ``drives_config`` its DRIVES.toml) in place of ``prrs sim``; time then
    moves in its 4 ms cycles."""
    robot = SimRobot(tmp, robot_file=robot_file, sim_args=plant_args, serve_args=serve_args,
                     record=True, drives=drives, drives_config=drives_config)  # fmt: skip
    try:
        yield robot
    finally:
        robot.close()
