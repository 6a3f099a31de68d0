"""CiA 402 drive profile as tables, shared by the master and the emulated drives.

The master (omniball_driver) and the emulated drives (omniball_sim) share them so the two
sides cannot disagree. No ROS, no CAN I/O here.

It lives in the bottom package, which every other depends on: the driver's library reaches
it without importing the simulator, and the simulator without importing the driver.

The shape follows canopen's ``profiles/p402.py``: statusword (mask, value) per state, the
device's transition table keyed by (state, command), and a route table giving the master
the next controlword on the way to a target state, one transition per control cycle.
"""

from __future__ import annotations

from enum import Enum

# Objects of the drive profile (CiA 402) used by both sides; DESIGN §4. The communication
# profile's objects, COB-IDs and codes are CiA 301's: see that module.
ABORT_CONNECTION_OPTION = 0x6007
ERROR_CODE = 0x603F
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
QUICK_STOP_OPTION = 0x605A
MODES_OF_OPERATION = 0x6060
MODES_OF_OPERATION_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
VELOCITY_ACTUAL = 0x606C
RATED_TORQUE = 0x6076
TORQUE_ACTUAL = 0x6077
PROFILE_DECELERATION = 0x6084
QUICK_STOP_DECELERATION = 0x6085
TORQUE_OFFSET = 0x60B2
#: Record: sub 1 the period's digits (UNSIGNED8), sub 2 its power of ten (INTEGER8) [s].
INTERPOLATION_TIME_PERIOD = 0x60C2
TARGET_VELOCITY = 0x60FF

PROFILE_VELOCITY_MODE = 3
CYCLIC_SYNC_VELOCITY_MODE = 9
#: What the master can ask a drive to run, by its name in the parameters.
VELOCITY_MODES = {'profile_velocity': PROFILE_VELOCITY_MODE,
                  'cyclic_sync_velocity': CYCLIC_SYNC_VELOCITY_MODE}


class State(Enum):
    """Power state machine states (CiA 402 §6.3)."""

    NOT_READY_TO_SWITCH_ON = 'NOT READY TO SWITCH ON'
    SWITCH_ON_DISABLED = 'SWITCH ON DISABLED'
    READY_TO_SWITCH_ON = 'READY TO SWITCH ON'
    SWITCHED_ON = 'SWITCHED ON'
    OPERATION_ENABLED = 'OPERATION ENABLED'
    QUICK_STOP_ACTIVE = 'QUICK STOP ACTIVE'
    FAULT_REACTION_ACTIVE = 'FAULT REACTION ACTIVE'
    FAULT = 'FAULT'


class Command(Enum):
    """Device control commands, as decoded from the controlword."""

    SHUTDOWN = 'shutdown'
    SWITCH_ON = 'switch on'
    ENABLE_OPERATION = 'enable operation'
    DISABLE_VOLTAGE = 'disable voltage'
    QUICK_STOP = 'quick stop'
    FAULT_RESET = 'fault reset'


#: statusword bits 0-3, 5, 6 identify the state: (mask, value) per state.
STATUSWORD_STATES = {
    State.NOT_READY_TO_SWITCH_ON: (0x4F, 0x00),
    State.SWITCH_ON_DISABLED: (0x4F, 0x40),
    State.READY_TO_SWITCH_ON: (0x6F, 0x21),
    State.SWITCHED_ON: (0x6F, 0x23),
    State.OPERATION_ENABLED: (0x6F, 0x27),
    State.QUICK_STOP_ACTIVE: (0x6F, 0x07),
    State.FAULT_REACTION_ACTIVE: (0x4F, 0x0F),
    State.FAULT: (0x4F, 0x08),
}

STATUSWORD_VOLTAGE_ENABLED = 1 << 4
STATUSWORD_WARNING = 1 << 7
STATUSWORD_REMOTE = 1 << 9
STATUSWORD_TARGET_REACHED = 1 << 10

#: Controlword the master sends for each command (bit 7 of FAULT_RESET must rise from 0).
CONTROLWORDS = {
    Command.SHUTDOWN: 0x06,
    Command.SWITCH_ON: 0x07,
    Command.ENABLE_OPERATION: 0x0F,
    Command.DISABLE_VOLTAGE: 0x00,
    Command.QUICK_STOP: 0x02,
    Command.FAULT_RESET: 0x80,
}

#: How the device reads a controlword: first matching (mask, value) wins, fault reset first.
CONTROLWORD_COMMANDS = (
    (0x80, 0x80, Command.FAULT_RESET),
    (0x82, 0x00, Command.DISABLE_VOLTAGE),
    (0x86, 0x02, Command.QUICK_STOP),
    (0x87, 0x06, Command.SHUTDOWN),
    (0x8F, 0x07, Command.SWITCH_ON),
    (0x8F, 0x0F, Command.ENABLE_OPERATION),
)

#: Device transitions (CiA 402 Fig. 6.3 numbers in comments). Missing pairs: no change.
TRANSITIONS = {
    (State.SWITCH_ON_DISABLED, Command.SHUTDOWN): State.READY_TO_SWITCH_ON,        # 2
    (State.READY_TO_SWITCH_ON, Command.SWITCH_ON): State.SWITCHED_ON,              # 3
    (State.READY_TO_SWITCH_ON, Command.ENABLE_OPERATION): State.SWITCHED_ON,       # 3
    (State.SWITCHED_ON, Command.ENABLE_OPERATION): State.OPERATION_ENABLED,        # 4
    (State.OPERATION_ENABLED, Command.SWITCH_ON): State.SWITCHED_ON,               # 5
    (State.SWITCHED_ON, Command.SHUTDOWN): State.READY_TO_SWITCH_ON,               # 6
    (State.READY_TO_SWITCH_ON, Command.DISABLE_VOLTAGE): State.SWITCH_ON_DISABLED,  # 7
    (State.READY_TO_SWITCH_ON, Command.QUICK_STOP): State.SWITCH_ON_DISABLED,      # 7
    (State.OPERATION_ENABLED, Command.SHUTDOWN): State.READY_TO_SWITCH_ON,         # 8
    (State.OPERATION_ENABLED, Command.DISABLE_VOLTAGE): State.SWITCH_ON_DISABLED,  # 9
    (State.SWITCHED_ON, Command.DISABLE_VOLTAGE): State.SWITCH_ON_DISABLED,        # 10
    (State.SWITCHED_ON, Command.QUICK_STOP): State.SWITCH_ON_DISABLED,             # 10
    (State.OPERATION_ENABLED, Command.QUICK_STOP): State.QUICK_STOP_ACTIVE,        # 11
    (State.QUICK_STOP_ACTIVE, Command.DISABLE_VOLTAGE): State.SWITCH_ON_DISABLED,  # 12
    (State.FAULT, Command.FAULT_RESET): State.SWITCH_ON_DISABLED,                  # 15
    (State.QUICK_STOP_ACTIVE, Command.ENABLE_OPERATION): State.OPERATION_ENABLED,  # 16
}

#: Master side: the command that moves one step from a state towards OPERATION ENABLED.
#: QUICK STOP ACTIVE goes round through SWITCH ON DISABLED so that a re-enable always
#: passes through the drive's full switch-on sequence.
ROUTE_TO_OPERATION_ENABLED = {
    State.SWITCH_ON_DISABLED: Command.SHUTDOWN,
    State.READY_TO_SWITCH_ON: Command.SWITCH_ON,
    State.SWITCHED_ON: Command.ENABLE_OPERATION,
    State.QUICK_STOP_ACTIVE: Command.DISABLE_VOLTAGE,
    State.FAULT: Command.FAULT_RESET,
}

#: States in which the power stage drives the motor.
POWERED_STATES = frozenset({State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE,
                            State.FAULT_REACTION_ACTIVE})


def state_from_statusword(statusword: int) -> State:
    """Return the state a statusword reports; NOT READY TO SWITCH ON if none matches."""
    for state, (mask, value) in STATUSWORD_STATES.items():
        if statusword & mask == value:
            return state
    return State.NOT_READY_TO_SWITCH_ON


def statusword_for(state: State) -> int:
    """Statusword bits 0-6 of a state (voltage-enabled bit set where the profile sets it)."""
    value = STATUSWORD_STATES[state][1]
    if state in (State.READY_TO_SWITCH_ON, State.SWITCHED_ON, State.OPERATION_ENABLED,
                 State.QUICK_STOP_ACTIVE):
        value |= STATUSWORD_VOLTAGE_ENABLED
    return value


def command_from_controlword(controlword: int) -> Command | None:
    """Return the command a controlword encodes (fault reset only means the rising edge)."""
    for mask, value, command in CONTROLWORD_COMMANDS:
        if controlword & mask == value:
            return command
    return None


#: The EMCY codes of a drive that stopped hearing its master: heartbeat consumer (0x1016) and
#: RPDO deadline (0x1400:05 event timer).
EMCY_HEARTBEAT = 0x8130
EMCY_RPDO_TIMEOUT = 0x8250

#: EMCY error codes (CiA 301 Table 21, CiA 402 Annex) the drives report, with their meaning.
EMCY_CODES = {
    0x0000: 'error reset or no error',
    0x1000: 'generic error',
    0x2310: 'continuous over-current',
    0x2320: 'short circuit at outputs',
    0x3210: 'DC link over-voltage',
    0x3220: 'DC link under-voltage',
    0x4210: 'excess temperature of the device',
    0x5000: 'device hardware',
    0x6100: 'internal software',
    0x7121: 'motor blocked',
    0x7305: 'incremental encoder 1 fault',
    0x8110: 'CAN overrun (objects lost)',
    0x8120: 'CAN in error passive mode',
    0x8130: 'life guard or heartbeat error',
    0x8140: 'recovered from bus off',
    0x8250: 'RPDO timeout',
    0x8400: 'velocity control deviation',
    0x8611: 'following error',
}


def describe_emcy(code: int) -> str:
    """Text for an EMCY error code: exact match, else its CiA 301 class (high byte)."""
    if code in EMCY_CODES:
        return EMCY_CODES[code]
    for mask in (0xFFF0, 0xFF00, 0xF000):
        error_class = code & mask
        if error_class and error_class in EMCY_CODES:
            return f'{EMCY_CODES[error_class]} (0x{code:04X})'
    if code & 0xFF00 == 0xFF00:
        return f'manufacturer specific (0x{code:04X})'
    return f'unknown error 0x{code:04X}'


def interpolation_period_digits(period: float) -> tuple[int, int]:
    """Return 0x60C2's (digits, power of ten) nearest to ``period`` [s].

    The finest power of ten whose digits still fit UNSIGNED8: 10 ms is (100, -4), 5 ms
    (50, -4), 3.33 ms (33, -4).
    """
    for power in range(-6, 1):
        digits = round(period / 10.0 ** power)
        if digits <= 0xFF:
            return digits, power
    raise ValueError(f'an interpolation period of {period} s does not fit 0x60C2')


def interpolation_period_from(digits: int, power: int) -> float:
    """Return the period [s] 0x60C2's sub-indices 1 and 2 name."""
    return digits * 10.0 ** power
