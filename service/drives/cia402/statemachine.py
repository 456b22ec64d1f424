"""The CiA 402 power state machine: states, the statusword that shows them, the
controlword commands that move between them, on both sides.

The drive side (:class:`DriveStateMachine`) is what a drive does with a controlword;
the master side (:func:`state_of`, :func:`command_towards`) reads a statusword and says
which controlword takes a drive one step towards the state it wants. Bit 12 in cyclic
synchronous position means "the drive follows the target"; bit 13, a following error.
"""

from __future__ import annotations

from enum import Enum


class State(Enum):
    NOT_READY_TO_SWITCH_ON = "not_ready_to_switch_on"
    SWITCH_ON_DISABLED = "switch_on_disabled"
    READY_TO_SWITCH_ON = "ready_to_switch_on"
    SWITCHED_ON = "switched_on"
    OPERATION_ENABLED = "operation_enabled"
    QUICK_STOP_ACTIVE = "quick_stop_active"
    FAULT_REACTION_ACTIVE = "fault_reaction_active"
    FAULT = "fault"


# statusword bits
SW_READY = 1 << 0
SW_SWITCHED_ON = 1 << 1
SW_OPERATION_ENABLED = 1 << 2
SW_FAULT = 1 << 3
SW_VOLTAGE_ENABLED = 1 << 4
SW_QUICK_STOP = 1 << 5  # active low: 1 while no quick stop runs
SW_SWITCH_ON_DISABLED = 1 << 6
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11
SW_FOLLOWS_TARGET = 1 << 12  # CSP: the drive follows the target value
SW_FOLLOWING_ERROR = 1 << 13

# controlword bits and commands
CW_SWITCH_ON = 1 << 0
CW_ENABLE_VOLTAGE = 1 << 1
CW_QUICK_STOP = 1 << 2  # active low
CW_ENABLE_OPERATION = 1 << 3
CW_FAULT_RESET = 1 << 7
SHUTDOWN = 0x06
SWITCH_ON = 0x07
ENABLE_OPERATION = 0x0F
DISABLE_OPERATION = 0x07
DISABLE_VOLTAGE = 0x00
QUICK_STOP = 0x02
FAULT_RESET = 0x80

#: (mask, value) of the statusword in each state, CiA 402 table 30.
_PATTERNS: tuple[tuple[State, int, int], ...] = (
    (State.NOT_READY_TO_SWITCH_ON, 0x4F, 0x00),
    (State.SWITCH_ON_DISABLED, 0x4F, 0x40),
    (State.READY_TO_SWITCH_ON, 0x6F, 0x21),
    (State.SWITCHED_ON, 0x6F, 0x23),
    (State.OPERATION_ENABLED, 0x6F, 0x27),
    (State.QUICK_STOP_ACTIVE, 0x6F, 0x07),
    (State.FAULT_REACTION_ACTIVE, 0x4F, 0x0F),
    (State.FAULT, 0x4F, 0x08),
)
_BITS = {state: value for state, _mask, value in _PATTERNS}


def state_of(statusword: int) -> State | None:
    """The state a statusword shows, or None if it shows none."""
    for state, mask, value in _PATTERNS:
        if statusword & mask == value:
            return state
    return None


def statusword(state: State, extra: int = 0) -> int:
    """The statusword of ``state`` with the other bits ``extra`` (remote, CSP bits)."""
    bits = _BITS[state]
    if state in (State.READY_TO_SWITCH_ON, State.SWITCHED_ON, State.OPERATION_ENABLED):
        bits |= SW_VOLTAGE_ENABLED
    return bits | (extra & ~0x6F)


def enabled(statusword_value: int, csp: bool = True) -> bool:
    """Operation enabled, and in CSP the drive following its target (bit 12)."""
    if state_of(statusword_value) is not State.OPERATION_ENABLED:
        return False
    return not csp or bool(statusword_value & SW_FOLLOWS_TARGET)


def command_towards(current: State, wanted: State) -> int | None:
    """The controlword that takes a drive from ``current`` one step towards ``wanted``
    (one of switch-on-disabled, switched-on, operation-enabled), or None if it is there
    or no command gets it there (a fault needs :data:`FAULT_RESET` first)."""
    if current is wanted:
        return None
    if wanted is State.SWITCH_ON_DISABLED:
        return DISABLE_VOLTAGE
    steps = {
        State.SWITCH_ON_DISABLED: SHUTDOWN,
        State.READY_TO_SWITCH_ON: SWITCH_ON,
        State.SWITCHED_ON: ENABLE_OPERATION if wanted is State.OPERATION_ENABLED else None,
        State.OPERATION_ENABLED: DISABLE_OPERATION if wanted is State.SWITCHED_ON else None,
        State.QUICK_STOP_ACTIVE: DISABLE_VOLTAGE,
    }
    return steps.get(current)


class DriveStateMachine:
    """A drive's side: the state and what a controlword does to it. Faults come from
    the drive itself (:meth:`fault`); quick stop and fault reactions end at once (the
    simulated drives hold on their brakes, which needs no ramp)."""

    def __init__(self) -> None:
        # A drive's power-up self-test ends in switch on disabled (transition 1).
        self.state = State.SWITCH_ON_DISABLED
        self._last_cw = 0

    def fault(self) -> None:
        """A fault in the drive: fault reaction, then fault (transitions 13, 14)."""
        self.state = State.FAULT

    def controlword(self, cw: int, quick_stop_option: int = 2) -> State:
        """Apply a controlword; returns the new state. ``quick_stop_option`` is 0x605A:
        0–4 end a quick stop in switch on disabled, 5–8 stay in quick stop active."""
        rising_reset = bool(cw & CW_FAULT_RESET) and not (self._last_cw & CW_FAULT_RESET)
        self._last_cw = cw
        s = self.state
        if s is State.FAULT:
            if rising_reset:
                self.state = State.SWITCH_ON_DISABLED  # transition 15
            return self.state
        if s is State.FAULT_REACTION_ACTIVE or cw & CW_FAULT_RESET:
            return s
        voltage = bool(cw & CW_ENABLE_VOLTAGE)
        quick = not (cw & CW_QUICK_STOP)
        if not voltage:  # disable voltage: transitions 7, 9, 10, 12
            self.state = State.SWITCH_ON_DISABLED
        elif quick and s is State.OPERATION_ENABLED:  # transition 11
            self.state = (
                State.QUICK_STOP_ACTIVE if quick_stop_option >= 5 else State.SWITCH_ON_DISABLED
            )
        elif quick and s in (State.READY_TO_SWITCH_ON, State.SWITCHED_ON):
            self.state = State.SWITCH_ON_DISABLED  # transitions 7, 10
        elif quick:
            pass  # quick stop in switch on disabled or quick stop active: stays
        elif s is State.QUICK_STOP_ACTIVE:
            if cw & 0x0F == ENABLE_OPERATION:  # transition 16
                self.state = State.OPERATION_ENABLED
        elif cw & 0x07 == SHUTDOWN:  # transitions 2, 6, 8
            if s in (State.SWITCH_ON_DISABLED, State.SWITCHED_ON, State.OPERATION_ENABLED):
                self.state = State.READY_TO_SWITCH_ON
        elif cw & 0x0F == SWITCH_ON:  # transitions 3, 5
            if s in (State.READY_TO_SWITCH_ON, State.OPERATION_ENABLED):
                self.state = State.SWITCHED_ON
        elif cw & 0x0F == ENABLE_OPERATION:  # transitions 4 (and 3 + 4)
            if s in (State.READY_TO_SWITCH_ON, State.SWITCHED_ON):
                self.state = State.OPERATION_ENABLED
        return self.state
