"""The per-drive table: what a record forgets, what a configuration resets, what it shows."""

from __future__ import annotations

import pytest
from controller_fakes import drive_setup, drive_table, make_operational, settings

from omniball_common.cia402 import State, statusword_for
from omniball_driver.controller.status import LinkState
from omniball_driver.drive.capabilities import MasterWatch


@pytest.fixture
def table():
    return drive_table([], settings())


def test_take_setup_succeeds_starting_the_drive_afresh(table):
    drive = table.drives[0]
    drive.problem = drive.lost_reason = 'no heartbeat for 0.40 s'
    drive.statusword, drive.velocity_sync = statusword_for(State.FAULT), 7
    drive.fault_reported = drive.enabled_since_configured = True
    drive.configurations = 1
    drive.backoff.next_delay()                          # 0.2 s used: the next would be 0.4
    drive.take_setup(drive_setup(rated_torque_mnm=240), now=5.0)
    assert drive.state is LinkState.OPERATIONAL
    assert drive.problem is None and drive.lost_reason is None
    assert drive.statusword is None and drive.velocity_sync == -1
    assert not drive.fault_reported and not drive.enabled_since_configured
    assert drive.started_at == drive.last_heartbeat == 5.0
    assert drive.configurations == 2
    assert drive.backoff.next_delay() == 0.2            # back to retry_delay
    # Its own rated torque 0.24 N·m at the motor: 1000 ‰ is 4 × 0.24 = 0.96 N·m at the roller.
    assert drive.units.roller_torque(1000) == pytest.approx(0.96)


def test_forget_link_succeeds_keeping_the_position_continuous(table):
    drive = table.drives[0]
    make_operational(drive, 1.0, State.OPERATION_ENABLED)
    drive.position = drive.unwrapper.update(1000)
    drive.velocity_command, drive.sent_rpdo1 = 3.0, (0x0F, 7823)
    drive.forget_link()
    assert drive.statusword is None and drive.cia402_state is None
    assert drive.velocity_command == 0.0 and drive.sent_rpdo1 is None
    # A rebooted drive counts from 5 again: the next sample is the new reference.
    assert drive.unwrapper.update(5) == 1000 and drive.unwrapper.update(105) == 1100


def test_all_disabled_succeeds_only_once_no_drive_can_move(table):
    first, second = table.drives
    make_operational(first, 1.0, State.OPERATION_ENABLED)
    make_operational(second, 1.0, State.SWITCH_ON_DISABLED)
    assert not table.all_disabled()
    first.statusword = statusword_for(State.FAULT)           # its fault reaction stops it
    assert table.all_disabled()
    first.statusword = statusword_for(State.QUICK_STOP_ACTIVE)
    assert not table.all_disabled()
    first.state = LinkState.LOST                             # out of reach, it stops itself
    assert table.all_disabled()
    first.state = LinkState.OPERATIONAL
    table.connected = False
    assert table.all_disabled()


def test_all_enabled_fails_while_a_drive_is_not_operational(table):
    for drive in table.drives:
        make_operational(drive, 1.0, State.OPERATION_ENABLED)
    assert table.all_enabled()
    table.drives[1].state = LinkState.LOST
    assert not table.all_enabled()


def test_status_succeeds_in_roller_units(table):
    drive = table.drives[0]
    make_operational(drive, 1.0, State.OPERATION_ENABLED)
    drive.velocity, drive.velocity_command = 26076, 10.5
    status = drive.status()
    # 26076 / 2607.5946 = 10.00002 rad/s; the error is 10.5 − 10.00002.
    assert status.velocity_actual == pytest.approx(10.00002, abs=1e-5)
    assert status.velocity_error == pytest.approx(0.49998, abs=1e-5)
    assert status.cia402_state == 'OPERATION ENABLED' and status.configurations == 1
    assert status.features == (('master watch', 'heartbeat consumer 0x1016'),)
    assert not status.unwatched
    assert table.drives[1].status().velocity_actual is None     # nothing measured yet


def test_unwatched_succeeds_only_for_a_drive_configured_without_a_master_watch(table):
    drive = table.drives[0]
    assert not drive.unwatched                                  # not configured at all
    make_operational(drive, 1.0, setup=drive_setup(master_watch=MasterWatch.NONE))
    assert drive.unwatched
    make_operational(drive, 2.0, setup=drive_setup(master_watch=MasterWatch.LIFE_GUARDING))
    assert not drive.unwatched


def test_states_text_succeeds_naming_each_drive(table):
    make_operational(table.drives[0], 1.0, State.SWITCH_ON_DISABLED)
    assert table.states_text() == 'node 0x01 SWITCH ON DISABLED, node 0x02 state unknown'
