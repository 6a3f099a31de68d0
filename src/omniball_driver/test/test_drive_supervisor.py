"""The supervisor's steps on their own: reset, configure, retry, boot-ups, reconnect.

Each test calls :meth:`DriveSupervisor.supervise_once` (the body of its thread) directly,
on fake links and a fake network; no thread is started.
"""

from __future__ import annotations

import logging
import math
import time

import can
import pytest
from controller_fakes import FakeNetwork, PolicyRig, drive_setup, make_operational

from omniball_common import cia301
from omniball_common.cia402 import State
from omniball_driver.controller.bus_health import BusHealth
from omniball_driver.controller.drive_table import UNWATCHED
from omniball_driver.controller.status import LinkState
from omniball_driver.controller.supervisor import DriveSupervisor
from omniball_driver.drive.capabilities import MasterWatch
from omniball_driver.errors import BusUnavailable, IncompatibleDrive, SdoFailure

NMT_PRE_OPERATIONAL = 0x7F
ABSENT = SdoFailure(1, 'read', 0x1000, 0, 'timed out after 3 tries')


class Rig(PolicyRig):
    def __init__(self, **changes: object) -> None:
        super().__init__(**changes)
        self.network = FakeNetwork(self.journal)
        self.health = BusHealth(self.table, self.settings, self.policy)
        #: What each reopen attempt gives: a bus, or an exception to raise.
        self.buses: list[object] = []
        self.supervisor = DriveSupervisor(self.table, self.settings, self.network,
                                          self.reopen, self.policy, self.health)
        with self.table.lock:
            self.health.opened()                      # the bus given at start

    def reopen(self) -> object:
        bus = self.buses.pop(0)
        if isinstance(bus, Exception):
            raise bus
        return bus

    def sent(self) -> list[tuple]:
        sent, self.journal[:] = list(self.journal), []
        return sent

    def heartbeat(self, node_id: int, nmt_state: int, by_itself: bool = True) -> None:
        self.supervisor.heartbeat_received(node_id, nmt_state, by_itself)


@pytest.fixture
def rig():
    return Rig()


def test_start_up_succeeds_resetting_every_drive_before_configuring_any(rig):
    rig.supervisor.supervise_once()
    assert rig.sent() == [('reset communication', 1), ('reset communication', 2),
                          ('configure', 1), ('start', 1)]
    rig.supervisor.supervise_once()                   # one drive per step, reset once
    assert rig.sent() == [('configure', 2), ('start', 2)]
    assert all(d.state is LinkState.OPERATIONAL and d.configurations == 1
               for d in rig.table.drives)


def test_configure_fails_for_an_absent_drive_retrying_with_back_off(rig):
    rig.first.link.configured = ABSENT
    rig.first.problem = 'booted; configuring it'
    for delay in (0.2, 0.4):                          # retry_delay 0.2 s, doubling
        rig.first.next_attempt = 0.0                  # due now
        before = time.monotonic()
        rig.supervisor.supervise_once()
        after = time.monotonic()
        assert rig.first.state is LinkState.UNCONFIGURED
        assert rig.first.problem == 'node 0x01: SDO read 0x1000:00 timed out after 3 tries'
        assert before + delay <= rig.first.next_attempt <= after + delay
    assert rig.policy.stop_reason is None             # nothing ran: nothing to stop


def test_configure_fails_for_a_lost_drive_that_stays_lost(rig):
    rig.first.state = LinkState.LOST
    rig.first.lost_reason = rig.first.problem = 'no heartbeat for 0.36 s'
    rig.first.link.configured = ABSENT
    rig.supervisor.supervise_once()
    assert rig.first.state is LinkState.LOST
    assert rig.first.problem == ('no heartbeat for 0.36 s; node 0x01: SDO read 0x1000:00 '
                                 'timed out after 3 tries')


def test_configure_fails_for_an_incompatible_drive_until_it_boots_again(rig):
    rig.first.link.configured = IncompatibleDrive('node 0x01: cannot run in profile '
                                                  'velocity mode: no velocity actual 0x606C')
    rig.supervisor.supervise_once()
    assert rig.first.state is LinkState.INCOMPATIBLE and rig.first.next_attempt == math.inf
    assert rig.first.problem == ('node 0x01: cannot run in profile velocity mode: no velocity '
                                 'actual 0x606C; not retried until it boots again or '
                                 '~/reset_faults is called')
    rig.sent()
    rig.supervisor.supervise_once()                   # node 2's turn; node 1 is not due
    assert rig.sent() == [('configure', 2), ('start', 2)]
    rig.first.link.configured = drive_setup()
    rig.heartbeat(1, cia301.NMT_BOOT_UP)                     # it booted by itself
    assert rig.first.state is LinkState.UNCONFIGURED
    assert rig.first.problem == 'booted; configuring it' and rig.table.rescheduled.is_set()
    rig.supervisor.supervise_once()
    assert rig.first.state is LinkState.OPERATIONAL


def test_configure_fails_when_the_bus_fails_meanwhile(rig):
    rig.first.link.configured = can.CanOperationError('Network is down')
    rig.supervisor.supervise_once()
    assert not rig.table.connected
    assert rig.first.state is LinkState.UNCONFIGURED and rig.first.problem == 'bus failed'
    assert rig.health.status(time.monotonic()).last_error == 'Network is down'


def test_configure_fails_on_a_garbled_answer_and_the_supervisor_goes_on(rig, caplog):
    rig.first.link.configured = ValueError('bad mapping')
    with caplog.at_level(logging.ERROR):
        rig.supervisor.supervise_once()
    assert rig.first.problem == "node 0x01: configuration failed: ValueError('bad mapping')"
    assert caplog.records[-1].exc_info is not None    # with its traceback, once
    rig.supervisor.supervise_once()
    assert rig.second.state is LinkState.OPERATIONAL


def test_configured_succeeds_logging_a_drive_that_cannot_watch_the_master(rig, caplog):
    rig.first.link.configured = drive_setup(master_watch=MasterWatch.NONE)
    with caplog.at_level(logging.ERROR):
        rig.supervisor.supervise_once()
    assert rig.first.unwatched
    assert f'node 0x01 {UNWATCHED}' in caplog.messages


def test_boot_up_succeeds_stopping_both_when_a_running_drive_rebooted(rig):
    for drive in rig.table.drives:
        make_operational(drive, time.monotonic(), State.OPERATION_ENABLED)
    rig.heartbeat(2, cia301.NMT_BOOT_UP)
    assert rig.second.state is LinkState.UNCONFIGURED and rig.second.statusword is None
    assert rig.second.problem == 'rebooted; configuring it'
    assert rig.sent() == [('suspend', 2)]
    assert rig.policy.stop_reason == 'node 0x02 rebooted'


def test_heartbeat_succeeds_judging_pre_operational_only_once_settled(rig):
    make_operational(rig.first, time.monotonic())
    # Just started: a heartbeat sent before our NMT start may still say PRE-OPERATIONAL.
    rig.heartbeat(1, NMT_PRE_OPERATIONAL, by_itself=False)
    assert rig.first.state is LinkState.OPERATIONAL and rig.first.nmt_state == 0x7F
    rig.first.started_at -= 0.21                      # 2 × heartbeat_period 0.1 s ago
    rig.heartbeat(1, NMT_PRE_OPERATIONAL, by_itself=False)
    assert rig.first.problem == 'left OPERATIONAL for PRE-OPERATIONAL; configuring it'
    assert rig.policy.stop_reason == 'node 0x01 left OPERATIONAL for PRE-OPERATIONAL'


def test_heartbeat_succeeds_bringing_back_a_lost_drive_at_once(rig):
    rig.first.state, rig.first.lost_reason = LinkState.LOST, 'no heartbeat for 0.36 s'
    rig.first.next_attempt = time.monotonic() + 5.0
    rig.heartbeat(1, cia301.NMT_OPERATIONAL, by_itself=False)
    assert rig.first.state is LinkState.UNCONFIGURED and rig.first.lost_reason is None
    assert rig.first.next_attempt <= time.monotonic()
    assert rig.first.problem == 'is back; configuring it'


def test_heartbeat_fails_to_hurry_a_drive_whose_boot_up_we_asked_for(rig):
    rig.first.next_attempt = later = time.monotonic() + 0.4
    rig.heartbeat(1, cia301.NMT_BOOT_UP, by_itself=False)    # the answer to our reset
    assert rig.first.next_attempt == later and rig.first.problem is None
    rig.first.state = LinkState.CONFIGURING
    rig.first.backoff.next_delay()
    rig.heartbeat(1, cia301.NMT_BOOT_UP)                     # booted during an attempt
    assert rig.first.backoff.next_delay() == 0.2      # retried without growing delay


def test_heartbeat_succeeds_only_noted_while_shutting_down(rig):
    make_operational(rig.first, time.monotonic())
    with rig.table.lock:
        rig.policy.shut_down()
    rig.heartbeat(1, cia301.NMT_BOOT_UP)
    assert rig.first.state is LinkState.OPERATIONAL and rig.first.nmt_state == cia301.NMT_BOOT_UP


def test_reconnect_succeeds_with_back_off_then_resets_and_configures_again():
    rig = Rig(retry_delay=0.01, max_retry_delay=0.02)
    rig.health.failed('bus-off (error frame)')
    rig.sent()
    rig.buses = [BusUnavailable('cannot open virtual x: gone'),
                 BusUnavailable('cannot open virtual x: gone'), 'the new bus']
    before = time.monotonic()
    rig.supervisor.supervise_once()
    # Waited 0.01 s, then 0.02 s, between the three attempts.
    assert time.monotonic() - before >= 0.03
    assert rig.sent() == [('disconnect',), ('reconnect', 'the new bus')]
    status = rig.health.status(time.monotonic())
    assert status.connected and status.reconnects == 1
    assert status.last_error == 'cannot open virtual x: gone'
    assert all(d.next_attempt <= time.monotonic() for d in rig.table.drives)
    rig.supervisor.supervise_once()
    assert rig.sent() == [('reset communication', 1), ('reset communication', 2),
                          ('configure', 1), ('start', 1)]


def test_supervise_once_succeeds_waiting_until_a_drive_is_due(rig):
    rig.supervisor.supervise_once()
    rig.supervisor.supervise_once()                   # both configured
    rig.first.state = LinkState.LOST
    rig.first.next_attempt = time.monotonic() + 0.05
    rig.sent()
    before = time.monotonic()
    rig.supervisor.supervise_once()
    assert time.monotonic() - before >= 0.04 and rig.sent() == []
    rig.supervisor.supervise_once()                   # due now
    assert rig.sent() == [('configure', 1), ('start', 1)]
