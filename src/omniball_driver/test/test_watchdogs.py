"""The heartbeat and setpoint watches on their own, at hand-picked instants."""

from __future__ import annotations

import pytest
from controller_fakes import PolicyRig, make_operational

from omniball_common.cia402 import State
from omniball_driver.controller.status import LinkState
from omniball_driver.controller.watchdogs import Watchdogs


class Rig(PolicyRig):
    def __init__(self, **changes: object) -> None:
        super().__init__(**changes)
        self.watchdogs = Watchdogs(self.table, self.settings, self.policy)


@pytest.fixture
def rig():
    return Rig()


def test_heartbeat_watch_succeeds_declaring_a_drive_lost_after_the_timeout_not_before(rig):
    for drive in rig.table.drives:
        make_operational(drive, 10.0, State.OPERATION_ENABLED)   # heard at 10.0
    rig.second.last_heartbeat = 10.2
    rig.watchdogs.watch_heartbeats(10.349)            # 0.349 s < heartbeat_timeout 0.35 s
    assert all(d.state is LinkState.OPERATIONAL for d in rig.table.drives)
    assert not rig.table.rescheduled.is_set() and rig.policy.stop_reason is None
    rig.watchdogs.watch_heartbeats(10.351)            # 0.351 s > 0.35 s; node 2 0.151 s
    assert rig.first.state is LinkState.LOST and rig.second.state is LinkState.OPERATIONAL
    assert rig.first.problem == rig.first.lost_reason == 'no heartbeat for 0.35 s'
    assert rig.first.statusword is None                      # nothing measured any more
    # Only stop frames go to it from now on (quick stop, zero target), until retried.
    assert rig.journal == [('suspend', 1, 'stopping')]
    # Tried again after the first back-off delay, retry_delay 0.2 s.
    assert rig.first.next_attempt == pytest.approx(10.551)
    assert rig.table.rescheduled.is_set()
    assert rig.policy.stop_reason == 'node 0x01 lost: no heartbeat for 0.35 s'


def test_heartbeat_watch_fails_to_judge_a_drive_not_operational(rig):
    rig.first.last_heartbeat = 0.0                            # never configured
    rig.watchdogs.watch_heartbeats(100.0)
    assert rig.first.state is LinkState.UNCONFIGURED and rig.policy.stop_reason is None


def test_excuse_succeeds_moving_the_silence_on_but_not_past_now(rig):
    rig.first.last_heartbeat, rig.second.last_heartbeat = 1.0, 1.9
    rig.watchdogs.excuse(0.94, now=2.0)
    assert rig.first.last_heartbeat == pytest.approx(1.94)   # 1.0 + 0.94
    assert rig.second.last_heartbeat == 2.0                  # 1.9 + 0.94 is beyond now


def test_setpoint_watch_succeeds_zeroing_a_setpoint_after_the_timeout_not_before(rig):
    rig.first.velocity_setpoint, rig.first.velocity_time = 3.0, 1.0
    rig.first.torque_setpoint, rig.first.torque_time = 0.1, 1.25
    rig.watchdogs.watch_setpoints(1.5)                # 0.5 s old: setpoint_timeout 0.5 s
    assert rig.first.velocity_setpoint == 3.0 and rig.watchdogs.setpoint_timeouts == 0
    rig.watchdogs.watch_setpoints(1.51)
    assert rig.first.velocity_setpoint == 0.0 and rig.first.torque_setpoint == 0.1
    assert rig.watchdogs.setpoint_timeouts == 1
    rig.watchdogs.watch_setpoints(1.76)               # the torque 0.51 s old
    assert rig.first.torque_setpoint == 0.0
    assert rig.watchdogs.setpoint_timeouts == 1       # the same lost stream


def test_setpoint_watch_succeeds_counting_a_torque_stream_lost_on_its_own(rig):
    # dynamics_node gone, the setpoints going on: that stream is lost, while moving.
    rig.first.velocity_setpoint, rig.first.velocity_time = 3.0, 1.4
    rig.first.torque_setpoint, rig.first.torque_time = 0.1, 1.0
    rig.watchdogs.watch_setpoints(1.51)
    assert rig.first.velocity_setpoint == 3.0 and rig.first.torque_setpoint == 0.0
    assert rig.watchdogs.setpoint_timeouts == 1


def test_setpoint_watch_succeeds_counting_a_drive_once_per_cycle(rig):
    for drive in rig.table.drives:
        drive.velocity_setpoint, drive.torque_setpoint = 2.0, 0.05   # all set at 0.0
    rig.watchdogs.watch_setpoints(1.0)
    assert rig.watchdogs.setpoint_timeouts == 2       # one per drive, not per value
    rig.watchdogs.watch_setpoints(2.0)                # zero is never stale
    assert rig.watchdogs.setpoint_timeouts == 2


def test_setpoint_watch_succeeds_taking_a_stream_ended_at_zero_for_a_stop(rig, caplog):
    # The demo's end: the last setpoint was zero velocity, with the feedforward's small
    # residue of torque (its filtered ẇ decays, never reaching 0) at 1.0 s, then silence.
    rig.first.velocity_setpoint, rig.first.velocity_time = 0.0, 1.0
    rig.first.torque_setpoint, rig.first.torque_time = 1e-6, 1.0
    with caplog.at_level('INFO', logger='omniball_driver.controller.watchdogs'):
        rig.watchdogs.watch_setpoints(1.51)           # 0.51 s > setpoint_timeout 0.5 s
    assert rig.first.torque_setpoint == 0.0           # zeroed all the same
    assert rig.watchdogs.setpoint_timeouts == 0       # a stop is not a lost stream
    assert [(r.levelname, r.getMessage()) for r in caplog.records] == [
        ('INFO', 'node 0x01: setpoints ended at zero velocity: torque offset 1e-06 N·m '
                 'zeroed after 0.50 s (a stop, not a lost stream)')]


def test_setpoint_watch_fails_a_stream_lost_while_moving_with_one_warn(rig, caplog):
    rig.first.velocity_setpoint, rig.first.velocity_time = 2.0, 1.0
    rig.first.torque_setpoint, rig.first.torque_time = 0.05, 1.2
    with caplog.at_level('INFO', logger='omniball_driver.controller.watchdogs'):
        rig.watchdogs.watch_setpoints(1.51)           # the velocity 0.51 s old
        rig.watchdogs.watch_setpoints(1.71)           # the torque 0.51 s old, behind it
    # The torque left behind the lost velocity is the same lost stream: one WARN, one count.
    assert [(r.levelname, r.getMessage()) for r in caplog.records] == [
        ('WARNING', 'node 0x01: no setpoint for 0.50 s: commanding zero'),
        ('INFO', 'node 0x01: torque offset 0.05 N·m of the lost setpoint stream zeroed')]
    assert rig.watchdogs.setpoint_timeouts == 1
    # A new stream that is lost again is counted again.
    rig.first.velocity_setpoint, rig.first.velocity_time = 2.0, 2.0
    rig.first.torque_setpoint, rig.first.torque_time = 0.05, 2.0
    rig.watchdogs.watch_setpoints(2.51)
    assert rig.watchdogs.setpoint_timeouts == 2
