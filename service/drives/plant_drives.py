"""What both simulated drive nodes share: the MuJoCo plant behind six slider drives, the
``{ns}/cmd`` message as the drives take it, the brake, and when a braked drive re-enables.

A batch with ``"brake": true`` (the service's fault stop has ended) puts the drives on
their brakes; they stay there until a batch without it starts at rest where they stand. The
two nodes differ in time: :mod:`service.drives.wall_clock` plays its setpoints in real
time, :mod:`service.drives.lockstep` owns simulated time.
"""

from __future__ import annotations

import logging

import numpy as np

from control.errors import PrrsError
from control.plant import DriveSamples, MujocoPlant, PlantConfig
from control.pose import Pose
from control.robot import Robot
from service.protocol import decode, keys

log = logging.getLogger("prrs.sim")

#: A braked drive re-enables on a hold setpoint within this distance of where it is [m].
REENABLE_TOLERANCE = 1e-3


def parse_setpoints(payload: bytes) -> tuple[DriveSamples, bool]:
    """A ``{ns}/cmd`` message as drive samples and its brake flag; KeyError, TypeError or
    ValueError if bad."""
    msg = decode(payload)
    rows = msg["samples"]
    cols = {k: np.asarray([r[k] for r in rows], dtype=float) for k in ("q", "qd", "qdd", "tau_ff")}
    t = np.asarray([r["t"] for r in rows], dtype=float)
    return DriveSamples(t=t, **cols), msg.get("brake") is True


class PlantDrives:
    """Six simulated drives around one plant: the state both drive nodes keep and the
    rule by which they take a batch of setpoints (callers hold their own lock)."""

    def __init__(
        self,
        robot: Robot,
        robot_id: str,
        plant_config: PlantConfig | None,
        *,
        watchdog_timeout: float,
        start: Pose | None,
        t0: float,
    ) -> None:
        self.robot = robot
        base = plant_config or PlantConfig()
        config = PlantConfig(**{**base.__dict__, "watchdog_timeout": watchdog_timeout})
        self.plant = MujocoPlant(robot, config)
        self.plant.reset(start or robot.home, t0=t0)
        self.keys = keys(robot_id)
        self.rejected = 0  # batches refused: malformed, or refused by the plant

    def accepts(self, batch: DriveSamples, brake: bool) -> bool:
        """Whether ``batch`` is to be played: not when it puts the drives on their brakes,
        nor while they are braked unless it holds still where they stand (then they
        re-enable there)."""
        plant = self.plant
        if brake:  # the service's fault stop has ended: stand on the brakes
            if not plant.braked:
                plant.brake("commanded by the service after its fault stop")
                log.info("drives on their brakes at t = %.3f, as commanded", plant.now)
            return False
        if plant.braked:
            # A braked drive ignores motion until told to hold where it is: a batch that
            # starts at rest where it stands. What follows in the same batch (a move planned
            # right after the reset that released the brakes) plays on from there.
            still = len(batch.t) > 0 and np.abs(batch.qd[0]).max() == 0.0
            if not still or np.abs(batch.q[0] - plant.measure().q).max() > REENABLE_TOLERANCE:
                return False
            pose = plant.pose()
            plant.reset((pose[0], pose[1]), t0=plant.now)
            log.info("drives re-enabled at t = %.3f", plant.now)
        return True

    def play(self, batch: DriveSamples) -> None:
        """Hand ``batch`` to the plant's buffer (a batch it refuses is counted and logged)."""
        try:
            self.plant.command(batch)
        except PrrsError as exc:
            self.rejected += 1
            log.warning("setpoints refused: %s", exc)

    def malformed(self, exc: Exception) -> None:
        """A ``{ns}/cmd`` message that is not setpoints: counted, logged, ignored."""
        self.rejected += 1
        log.warning("malformed setpoints ignored: %s", exc)
