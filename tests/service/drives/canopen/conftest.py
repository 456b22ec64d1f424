"""A bench for the CANopen tests: simulated devices and the master on a virtual bus of
their own, and the frames the devices saw, decoded."""

from __future__ import annotations

import itertools
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field

import pytest

from control import load_robot
from control.robot import Robot
from service.drives.canopen.config import DrivesConfig, load_drives_config
from service.drives.canopen.device import SimulatedDrive
from service.drives.canopen.lockstep_link import LockstepLink
from service.drives.canopen.master_bus import MasterBus
from service.drives.canopen.rack import DeviceRack

_channels = itertools.count()


@dataclass
class Bench:
    robot: Robot
    cfg: DrivesConfig
    rack: DeviceRack
    bus: MasterBus
    link: LockstepLink
    closers: list[object] = field(default_factory=list)

    def sdo_requests(self) -> list[tuple[int, str, int, int, int]]:
        """Every SDO request the devices saw, in order: (node, "r"/"w", index, sub, value)."""
        out = []
        for f in self.rack.frames:
            if 0x601 <= f.can_id <= 0x67F:
                ccs = f.data[0] >> 5
                index, sub = struct.unpack_from("<HB", f.data, 1)
                value = struct.unpack_from("<I", f.data, 4)[0]
                out.append((f.can_id - 0x600, "w" if ccs == 1 else "r", index, sub, value))
        return out

    def nmt(self) -> list[tuple[int, int]]:
        return [(f.data[0], f.data[1]) for f in self.rack.frames if f.can_id == 0]

    def rpdo_controlwords(self) -> list[tuple[int, int]]:
        """(node, controlword) of every RPDO1 the devices saw, in order."""
        return [
            (f.can_id - 0x200, struct.unpack_from("<H", f.data)[0])
            for f in self.rack.frames
            if 0x201 <= f.can_id <= 0x27F
        ]


@pytest.fixture(scope="session")
def robot() -> Robot:
    return load_robot()


@pytest.fixture
def make_bench(robot: Robot) -> Iterator[object]:
    """``make_bench(nodes=..., overrides={node: {(index, sub): value}})``: devices at
    ``nodes`` (default the configured six), the master configured for six."""
    made: list[Bench] = []

    def make(
        nodes: list[int] | None = None,
        overrides: dict[int, dict[tuple[int, int], int]] | None = None,
        pdo_set: str = "basic",
    ) -> Bench:
        cfg = load_drives_config().with_channel("virtual", f"prrs-test-{next(_channels)}")
        cfg = DrivesConfig(**{**cfg.__dict__, "sdo_timeout": 0.05, "pdo_set": pdo_set})
        by_id = {e.node_id: e for e in cfg.drives}
        ids = nodes if nodes is not None else list(by_id)
        link = LockstepLink()
        drives = [
            SimulatedDrive(n, by_id[n].scaling, serial=1000 + n, overrides=(overrides or {}).get(n))
            for n in ids
        ]
        rack = DeviceRack(robot, drives, cfg.channel, link=link)
        rack.start()
        bench = Bench(robot, cfg, rack, MasterBus(cfg), link)
        made.append(bench)
        return bench

    yield make
    for b in made:
        b.bus.close()
        b.rack.close()
