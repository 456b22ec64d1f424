"""The stable import path of the simulated robot behind its drives.

``from control.plant import MujocoPlant`` is what users and the motion service write; the
plant itself lives with the rest of the simulator in :mod:`control.sim.plant`. This module
only re-exports its public names, so that the path keeps working wherever the code moves.
"""

from control.sim.plant import (
    Disturbance,
    DriveFaultError,
    DriveSamples,
    Friction,
    Measurement,
    MujocoPlant,
    Payload,
    PlantConfig,
    PlantTrace,
    SliderSetpoints,
    perturbed_robot,
)

__all__ = [
    "Disturbance",
    "DriveFaultError",
    "DriveSamples",
    "Friction",
    "Measurement",
    "MujocoPlant",
    "Payload",
    "PlantConfig",
    "PlantTrace",
    "SliderSetpoints",
    "perturbed_robot",
]
