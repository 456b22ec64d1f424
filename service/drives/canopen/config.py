"""The drive configuration, ``DRIVES.toml``: the bus, the cycle, the motors and each
drive's node id, sign and offset. Validated whole, like the robot description: a bad
file raises :class:`~service.drives.canopen.errors.DrivesConfigError` naming every bad
field, and never yields a partial configuration.

Positions are absolute encoders' counts: ``counts = sign · (q − offset) ·
counts_per_metre``. An incremental encoder needs homing first (CiA 402 homing mode 6,
then ``offset`` from the home switch); prrs does not home (docs/drives.md).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from control.errors import describe_validation
from service.drives.canopen.errors import DrivesConfigError
from service.drives.cia402.cycle import CycleTiming
from service.drives.cia402.objects import CONTROLWORD as CW
from service.drives.cia402.objects import (
    FOLLOWING_ERROR_ACTUAL,
    POSITION_ACTUAL,
    STATUSWORD,
    TARGET_POSITION,
    TORQUE_OFFSET,
    VELOCITY_ACTUAL,
    VELOCITY_OFFSET,
    Scaling,
    rated_force,
)

DEFAULT_FILE = "hit6_drives.toml"

#: The PDO sets: (RPDOs, TPDOs), each a list of PDOs, each a list of mapped objects.
PDO_SETS: dict[str, tuple[list[list[int]], list[list[int]]]] = {
    # 8 + 6 bytes per drive: ~35-40 % of a 1 Mbit/s bus at 4 ms with six drives
    "basic": ([[CW, TARGET_POSITION, TORQUE_OFFSET]], [[STATUSWORD, POSITION_ACTUAL]]),
    # a second pair with velocity offset, velocity actual and following error: 75-82 %
    "extended": (
        [[CW, TARGET_POSITION, TORQUE_OFFSET], [VELOCITY_OFFSET]],
        [[STATUSWORD, POSITION_ACTUAL], [VELOCITY_ACTUAL, FOLLOWING_ERROR_ACTUAL]],
    ),
}

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
NodeId = Annotated[int, Field(ge=1, le=127)]


class _Schema(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class _Bus(_Schema):
    # python-can interface names of real adapters, and "virtual" for the simulated one;
    # never udp_multicast (it leaves the host).
    interface: Literal["socketcan", "pcan", "kvaser", "virtual"]
    channel: str
    bitrate: Literal[125_000, 250_000, 500_000, 800_000, 1_000_000] = 1_000_000


class _Cycle(_Schema):
    period: Annotated[float, Field(ge=1e-3, le=0.1, allow_inf_nan=False)] = 4e-3
    lead_cycles: Annotated[int, Field(ge=0, le=10)] = 1
    sync_window: Positive = 2e-3  # 0x1007 [s]
    pdo_set: Literal["basic", "extended"] = "basic"
    master_node_id: NodeId = 127  # whose heartbeat the drives consume (0x1016)
    heartbeat_period: Annotated[float, Field(ge=1e-3, le=10)] = 0.1  # 0x1017 [s]
    heartbeat_timeout: Annotated[float, Field(ge=1e-3, le=30)] = 0.3  # consumer [s]
    lost_frames_limit: Annotated[int, Field(ge=1)] = 3  # in a row, per drive: fault
    late_syncs_limit: Annotated[int, Field(ge=1)] = 3  # in a row: fault
    # Wall clock: how far host stalls may put the cycle behind the service's time [s]
    # before it is a sync_late fault (real drives: about the SYNCs they tolerate missing)
    max_lag: Annotated[float, Field(ge=0, le=10, allow_inf_nan=False)] = 0.15
    sdo_timeout: Annotated[float, Field(gt=0, le=10)] = 0.3  # [s] per SDO answer
    # 0x6065/0x6066: just above the service's own limit (5 mm), so the service stops first
    following_error_window: Positive = 6e-3  # [m]
    following_error_timeout: Positive = 0.01  # [s]


class _Identity(_Schema):
    vendor_id: Annotated[int, Field(ge=0, le=0xFFFFFFFF)]
    product_code: Annotated[int, Field(ge=0, le=0xFFFFFFFF)]


class _Motor(_Schema):
    counts_per_metre: Positive
    rated_torque: Positive  # 0x6076 [N m]
    screw_lead: Positive  # [m per turn]
    efficiency: Annotated[float, Field(gt=0, le=1)] = 0.9
    identity: _Identity


class _Drive(_Schema):
    node_id: NodeId
    sign: Literal[1, -1] = 1
    offset: Annotated[float, Field(allow_inf_nan=False)] = 0.0  # [m], slider q at 0 counts


class _DrivesFile(_Schema):
    bus: _Bus
    cycle: _Cycle = _Cycle()
    motor: _Motor
    drive: Annotated[list[_Drive], Field(min_length=6, max_length=6)]

    @model_validator(mode="after")
    def _distinct_ids(self) -> _DrivesFile:
        ids = [d.node_id for d in self.drive]
        if len(set(ids)) != len(ids):
            raise ValueError(f"node ids {ids} are not distinct")
        if self.cycle.master_node_id in ids:
            raise ValueError(f"master_node_id {self.cycle.master_node_id} is a drive's node id")
        return self


@dataclass(frozen=True)
class DriveEntry:
    """One slider's drive."""

    slider: int  # 0..5
    node_id: int
    scaling: Scaling


@dataclass(frozen=True)
class DrivesConfig:
    """A validated drive configuration (SI except the counts of :class:`Scaling`)."""

    interface: str
    channel: str
    bitrate: int
    timing: CycleTiming
    sync_window: float
    pdo_set: str
    master_node_id: int
    heartbeat_period: float
    heartbeat_timeout: float
    lost_frames_limit: int
    late_syncs_limit: int
    max_lag: float
    sdo_timeout: float
    following_error_window: float
    following_error_timeout: float
    rated_torque: float
    vendor_id: int
    product_code: int
    drives: tuple[DriveEntry, ...]
    source: str

    @property
    def rpdos(self) -> list[list[int]]:
        return PDO_SETS[self.pdo_set][0]

    @property
    def tpdos(self) -> list[list[int]]:
        return PDO_SETS[self.pdo_set][1]

    def with_channel(self, interface: str, channel: str) -> DrivesConfig:
        """The same drives on another bus (the simulated devices' virtual one)."""
        return DrivesConfig(**{**self.__dict__, "interface": interface, "channel": channel})


def load_drives_config(path: str | Path | None = None) -> DrivesConfig:
    """Load ``DRIVES.toml``; ``None`` loads the shipped default for the default robot."""
    if path is None:
        text = (resources.files("service.drives.canopen") / DEFAULT_FILE).read_text()
        source = f"service/drives/canopen/{DEFAULT_FILE}"
    else:
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise DrivesConfigError(f"drives file {path}: {exc.strerror}", file=str(path)) from None
        source = str(path)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DrivesConfigError(f"{source}: not valid TOML: {exc}", file=source) from None
    return drives_config_from_dict(raw, source)


def drives_config_from_dict(raw: dict[str, Any], source: str = "<dict>") -> DrivesConfig:
    try:
        spec = _DrivesFile.model_validate(raw)
    except ValidationError as exc:
        raise DrivesConfigError(describe_validation(exc, source, "file"), file=source) from None
    m, c = spec.motor, spec.cycle
    force = rated_force(m.rated_torque, m.screw_lead, m.efficiency)
    try:
        timing = CycleTiming(period=c.period, lead_cycles=c.lead_cycles)
    except ValueError as exc:
        raise DrivesConfigError(f"{source}: cycle.period: {exc}", field="cycle.period") from None
    drives = tuple(
        DriveEntry(i, d.node_id, Scaling(m.counts_per_metre, d.sign, d.offset, force))
        for i, d in enumerate(spec.drive)
    )
    return DrivesConfig(
        interface=spec.bus.interface,
        channel=spec.bus.channel,
        bitrate=spec.bus.bitrate,
        timing=timing,
        sync_window=c.sync_window,
        pdo_set=c.pdo_set,
        master_node_id=c.master_node_id,
        heartbeat_period=c.heartbeat_period,
        heartbeat_timeout=c.heartbeat_timeout,
        lost_frames_limit=c.lost_frames_limit,
        late_syncs_limit=c.late_syncs_limit,
        max_lag=c.max_lag,
        sdo_timeout=c.sdo_timeout,
        following_error_window=c.following_error_window,
        following_error_timeout=c.following_error_timeout,
        rated_torque=m.rated_torque,
        vendor_id=m.identity.vendor_id,
        product_code=m.identity.product_code,
        drives=drives,
        source=source,
    )
