"""A drive's fault as the service's fault event says it (service/node/drive_faults.py)."""

from __future__ import annotations

from service.node.drive_faults import drive_fault_of

DF = {"kind": "drive_fault", "slider": 2, "node": 3, "error_code": 0x7121,
      "error_register": 1, "emcy": True, "t": 0.5}  # fmt: skip


def test_a_drive_fault_names_slider_node_and_code() -> None:
    got = drive_fault_of({"t": 0.5, "drive_fault": DF})
    assert got == (
        "drive fault on slider 2 (node 3): error code 0x7121 by EMCY",
        {"drive_fault": DF},
    )


def test_the_masters_kinds_and_the_bus() -> None:
    lost = drive_fault_of({"drive_fault": {**DF, "kind": "heartbeat_lost", "emcy": False}})
    assert lost is not None and lost[0] == "heartbeat lost on slider 2 (node 3)"
    bus = drive_fault_of({"drive_fault": {**DF, "kind": "bus_off", "slider": None, "node": None}})
    assert bus is not None and bus[0] == "bus off on the bus"


def test_feedback_without_one() -> None:
    assert drive_fault_of({"t": 0.0}) is None
    assert drive_fault_of({"drive_fault": "broken"}) is None
