"""The CiA 402 power state machine on both sides (service/drives/cia402/statemachine.py)."""

from __future__ import annotations

import pytest

from service.drives.cia402.statemachine import (
    DISABLE_OPERATION,
    DISABLE_VOLTAGE,
    ENABLE_OPERATION,
    FAULT_RESET,
    QUICK_STOP,
    SHUTDOWN,
    SW_FOLLOWS_TARGET,
    SWITCH_ON,
    DriveStateMachine,
    State,
    command_towards,
    enabled,
    state_of,
    statusword,
)


@pytest.mark.parametrize("state", list(State))
def test_every_state_reads_back_from_its_statusword(state: State) -> None:
    assert state_of(statusword(state, extra=0x0200)) is state


def test_statusword_values_of_the_standard() -> None:
    # CiA 402 table 30 with voltage enabled where the standard shows it
    assert statusword(State.SWITCH_ON_DISABLED) == 0x0040
    assert statusword(State.READY_TO_SWITCH_ON) == 0x0031
    assert statusword(State.SWITCHED_ON) == 0x0033
    assert statusword(State.OPERATION_ENABLED) == 0x0037
    assert statusword(State.FAULT) == 0x0008


def test_enabled_in_csp_needs_bit_12() -> None:
    sw = statusword(State.OPERATION_ENABLED)
    assert not enabled(sw) and enabled(sw, csp=False)
    assert enabled(sw | SW_FOLLOWS_TARGET)


def test_the_drive_walks_the_usual_path_and_back() -> None:
    sm = DriveStateMachine()
    assert sm.state is State.SWITCH_ON_DISABLED
    assert sm.controlword(SHUTDOWN) is State.READY_TO_SWITCH_ON
    assert sm.controlword(SWITCH_ON) is State.SWITCHED_ON
    assert sm.controlword(ENABLE_OPERATION) is State.OPERATION_ENABLED
    assert sm.controlword(DISABLE_OPERATION) is State.SWITCHED_ON
    assert sm.controlword(DISABLE_VOLTAGE) is State.SWITCH_ON_DISABLED


def test_enable_operation_is_ignored_from_switch_on_disabled() -> None:
    sm = DriveStateMachine()
    assert sm.controlword(ENABLE_OPERATION) is State.SWITCH_ON_DISABLED


@pytest.mark.parametrize(
    ("option", "after"), [(2, State.SWITCH_ON_DISABLED), (6, State.QUICK_STOP_ACTIVE)]
)
def test_quick_stop_follows_0x605a(option: int, after: State) -> None:
    sm = DriveStateMachine()
    for cw in (SHUTDOWN, SWITCH_ON, ENABLE_OPERATION):
        sm.controlword(cw)
    assert sm.controlword(QUICK_STOP, quick_stop_option=option) is after


def test_fault_reset_needs_a_rising_edge() -> None:
    sm = DriveStateMachine()
    sm.controlword(FAULT_RESET)  # bit 7 already high when the fault comes
    sm.fault()
    assert sm.controlword(FAULT_RESET) is State.FAULT  # no edge
    assert sm.controlword(DISABLE_VOLTAGE) is State.FAULT
    assert sm.controlword(FAULT_RESET) is State.SWITCH_ON_DISABLED


def test_master_commands_reach_each_wanted_state() -> None:
    for wanted in (State.SWITCHED_ON, State.OPERATION_ENABLED, State.SWITCH_ON_DISABLED):
        sm = DriveStateMachine()
        for _ in range(5):
            cw = command_towards(sm.state, wanted)
            if cw is None:
                break
            sm.controlword(cw)
        assert sm.state is wanted


def test_a_fault_needs_a_reset_not_a_command() -> None:
    assert command_towards(State.FAULT, State.OPERATION_ENABLED) is None
