"""Which drive node a stack starts (service/stack/drive_nodes.py)."""

from __future__ import annotations

import pytest

from service.stack.drive_nodes import drive_node_argv, snapped


def test_the_drive_nodes() -> None:
    assert drive_node_argv("sim") == ["sim"]
    assert drive_node_argv("canopen") == ["canopen", "--simulate"]
    assert drive_node_argv("canopen", "d.toml") == [
        "canopen", "--simulate", "--drives-config", "d.toml",
    ]  # fmt: skip


def test_unknown_drives_and_a_config_for_sim_are_refused() -> None:
    with pytest.raises(ValueError, match="expected one of"):
        drive_node_argv("ethercat")
    with pytest.raises(ValueError, match="drives_config is for"):
        drive_node_argv("sim", "d.toml")


def test_instants_snap_up_to_the_cycle_grid() -> None:
    assert snapped(0.281, 0.004) == 0.284
    assert snapped(0.28, 0.004) == 0.28  # already there, rounding or not
    assert snapped(1.187, 0.004) == 1.188
    assert snapped(0.123, 0.001) == 0.123
