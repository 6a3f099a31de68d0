"""The link-state machine of a drive record, transition by transition, as a table.

Each row starts a fresh record of the generic drive (retry_delay 0.2 s, doubling) in a
state, applies one transition at t = 10 s and names what must follow: the new state, the
link suspended (with its stop frames still going out or not), when the next configuration
attempt is due, the problem the user is told, and whether the supervisor is woken.
"""

from __future__ import annotations

import math

import pytest
from controller_fakes import drive_setup, drive_table, make_operational, settings

from omniball_common.cia402 import State
from omniball_driver.controller.status import LinkState

NOW = 10.0
#: The first back-off delay of the default settings (retry_delay) [s].
FIRST_DELAY = 0.2


def _in_state(state: LinkState, lost_reason: str | None = None):
    journal: list[tuple] = []
    table = drive_table(journal, settings())
    drive = table.drives[0]
    if state is LinkState.OPERATIONAL:
        make_operational(drive, 1.0, State.OPERATION_ENABLED)
    else:
        drive.state = state
    drive.lost_reason = lost_reason
    drive.next_attempt = 0.0
    table.rescheduled.clear()
    journal.clear()
    return table, drive, journal


#: (start, lost_reason, transition, new state, suspend call, next attempt, problem, woken)
ROWS = [
    (LinkState.OPERATIONAL, None, lambda d: d.lose('no heartbeat for 0.40 s', NOW),
     LinkState.LOST, ('suspend', 1, 'stopping'), NOW + FIRST_DELAY,
     'no heartbeat for 0.40 s', True),
    (LinkState.LOST, 'no heartbeat for 0.40 s', lambda d: d.configure_now('is back', NOW),
     LinkState.UNCONFIGURED, ('suspend', 1), NOW, 'is back; configuring it', True),
    (LinkState.OPERATIONAL, None, lambda d: d.configure_now('rebooted', NOW),
     LinkState.UNCONFIGURED, ('suspend', 1), NOW, 'rebooted; configuring it', True),
    (LinkState.OPERATIONAL, None, lambda d: d.bus_failed(),
     LinkState.UNCONFIGURED, ('suspend', 1), 0.0, 'bus failed', False),
    (LinkState.CONFIGURING, None, lambda d: d.bus_failed(),
     LinkState.UNCONFIGURED, ('suspend', 1), 0.0, 'bus failed', False),
    (LinkState.LOST, 'no heartbeat for 0.40 s', lambda d: d.bus_failed(),
     LinkState.LOST, ('suspend', 1), 0.0, None, False),
    (LinkState.UNCONFIGURED, None, lambda d: d.start_configuring(),
     LinkState.CONFIGURING, None, 0.0, None, False),
    (LinkState.CONFIGURING, None,
     lambda d: d.configuration_failed('node 0x01: SDO timeout', False, NOW),
     LinkState.UNCONFIGURED, ('suspend', 1), NOW + FIRST_DELAY, 'node 0x01: SDO timeout',
     False),
    (LinkState.CONFIGURING, 'no heartbeat for 0.40 s',
     lambda d: d.configuration_failed('node 0x01: SDO timeout', False, NOW),
     LinkState.LOST, ('suspend', 1), NOW + FIRST_DELAY,
     'no heartbeat for 0.40 s; node 0x01: SDO timeout', False),
    (LinkState.CONFIGURING, None,
     lambda d: d.configuration_failed('node 0x01: no 0x6040', True, NOW),
     LinkState.INCOMPATIBLE, ('suspend', 1), math.inf,
     'node 0x01: no 0x6040; not retried until it boots again or ~/reset_faults is called',
     False),
    (LinkState.INCOMPATIBLE, None, lambda d: d.retry_incompatible(NOW),
     LinkState.UNCONFIGURED, None, NOW, None, True),
    (LinkState.UNCONFIGURED, None, lambda d: d.retry_incompatible(NOW),
     LinkState.UNCONFIGURED, None, 0.0, None, False),
    (LinkState.CONFIGURING, 'no heartbeat for 0.40 s',
     lambda d: d.take_setup(drive_setup(), NOW),
     LinkState.OPERATIONAL, None, 0.0, None, False),
]


@pytest.mark.parametrize('start, lost_reason, transition, state, suspend, attempt, problem, '
                         'woken', ROWS)
def test_link_transition_succeeds_as_its_row_says(start, lost_reason, transition, state,
                                                  suspend, attempt, problem, woken):
    table, drive, journal = _in_state(start, lost_reason)
    transition(drive)
    assert drive.state is state
    assert [entry for entry in journal if entry[0] == 'suspend'] == ([suspend] if suspend
                                                                     else [])
    assert drive.next_attempt == attempt
    assert drive.problem == problem
    assert table.rescheduled.is_set() is woken


def test_leaving_the_link_succeeds_forgetting_what_was_measured_and_sent():
    # Lost, reconfigured or cut off by the bus: no statusword, command or RPDO content of
    # the old link may be taken for the new one.
    for leave in (lambda d: d.lose('no heartbeat for 0.40 s', NOW),
                  lambda d: d.configure_now('booted', NOW), lambda d: d.bus_failed()):
        _, drive, _ = _in_state(LinkState.OPERATIONAL)
        drive.velocity_command, drive.sent_rpdo1 = 5.0, (0x0F, 100)
        leave(drive)
        assert drive.statusword is None
        assert drive.velocity_command == 0.0 and drive.sent_rpdo1 is None


def test_back_off_succeeds_doubling_over_failed_attempts():
    _, drive, _ = _in_state(LinkState.CONFIGURING)
    due = []
    for _ in range(4):
        drive.configuration_failed('node 0x01: SDO timeout', False, NOW)
        due.append(round(drive.next_attempt - NOW, 6))
        drive.start_configuring()
    assert due == [0.2, 0.4, 0.8, 1.6]
