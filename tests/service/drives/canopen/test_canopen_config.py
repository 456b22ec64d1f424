"""DRIVES.toml: the shipped default and the errors that name the field
(service/drives/canopen/config.py)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from service.drives.canopen.config import load_drives_config
from service.drives.canopen.errors import DrivesConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SHIPPED = Path(__file__).parents[4] / "service" / "drives" / "canopen" / "hit6_drives.toml"


def test_the_shipped_default_loads() -> None:
    cfg = load_drives_config()
    assert [e.node_id for e in cfg.drives] == [1, 2, 3, 4, 5, 6]
    assert cfg.timing.period == 0.004 and cfg.timing.lead_cycles == 1
    assert (cfg.interface, cfg.channel, cfg.bitrate) == ("socketcan", "can0", 1_000_000)
    assert cfg.drives[0].scaling.rated_force == pytest.approx(718.17, abs=0.01)
    assert cfg.pdo_set == "basic" and len(cfg.rpdos) == len(cfg.tpdos) == 1


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "drives.toml"
    p.write_text(text)
    return p


def edited(old: str, new: str) -> str:
    text = SHIPPED.read_text()
    assert old in text
    return text.replace(old, new, 1)


@pytest.mark.parametrize(
    ("old", "new", "names"),
    [
        ('interface = "socketcan"', 'interface = "udp_multicast"', "bus.interface"),
        ("bitrate = 1_000_000", "bitrate = 1_000", "bus.bitrate"),
        ("period = 0.004", "period = 0.0001", "cycle.period"),
        ('pdo_set = "basic"', 'pdo_set = "huge"', "cycle.pdo_set"),
        ("efficiency = 0.9", "efficiency = 1.5", "motor.efficiency"),
        ("counts_per_metre = 104857600.0", "counts_per_metre = -1.0", "motor.counts_per_metre"),
        ("node_id = 6", "node_id = 200", "drive[5].node_id"),
        ("node_id = 6", "node_id = 6\nsign = 2", "drive[5].sign"),
        ("[bus]", "[bus]\nspeed = 3", "bus.speed"),
    ],
)
def test_a_bad_field_is_named(tmp_path: Path, old: str, new: str, names: str) -> None:
    with pytest.raises(DrivesConfigError, match=re.escape(names)):
        load_drives_config(write(tmp_path, edited(old, new)))


def test_every_bad_field_is_named_at_once(tmp_path: Path) -> None:
    text = edited("efficiency = 0.9", "efficiency = 0").replace("node_id = 3", "node_id = 0")
    with pytest.raises(DrivesConfigError) as err:
        load_drives_config(write(tmp_path, text))
    assert "motor.efficiency" in err.value.message and "drive[2].node_id" in err.value.message


def test_node_ids_must_differ_and_not_be_the_masters(tmp_path: Path) -> None:
    with pytest.raises(DrivesConfigError, match=r"node ids \[1, 2, 3, 4, 5, 5\] are not distinct"):
        load_drives_config(write(tmp_path, edited("node_id = 6", "node_id = 5")))
    with pytest.raises(DrivesConfigError, match="master_node_id 6 is a drive's node id"):
        load_drives_config(write(tmp_path, edited("master_node_id = 127", "master_node_id = 6")))


def test_six_drives_exactly(tmp_path: Path) -> None:
    text = SHIPPED.read_text().rsplit("[[drive]]", 1)[0]
    with pytest.raises(DrivesConfigError, match=r"drive: .*at least 6"):
        load_drives_config(write(tmp_path, text))


def test_not_toml_and_a_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DrivesConfigError, match="not valid TOML"):
        load_drives_config(write(tmp_path, "[bus"))
    with pytest.raises(DrivesConfigError, match="No such file"):
        load_drives_config(tmp_path / "nope.toml")


def test_the_shipped_file_is_plain_toml() -> None:
    assert len(tomllib.loads(SHIPPED.read_text())["drive"]) == 6
