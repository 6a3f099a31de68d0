"""The stop policy on its own: what stops the drives, what latches, what blocks enabling."""

from __future__ import annotations

import pytest
from controller_fakes import PolicyRig, drive_setup, make_operational

from omniball_common.cia402 import State, statusword_for
from omniball_driver.controller.drive_table import UNWATCHED
from omniball_driver.controller.status import LinkState
from omniball_driver.drive.capabilities import MasterWatch
from omniball_driver.drive.cia402_stepper import Target
from omniball_driver.fault_codes import EmcyReport

HEARTBEAT_LOST = 0x8130
OVER_CURRENT = 0x2310


def emcy(node_id: int, code: int, register: int = 0x11) -> EmcyReport:
    return EmcyReport(node_id, code, register, bytes(5))


class Rig(PolicyRig):
    """Two drives and the policy over them; enable_on_start as given."""

    def __init__(self, **changes: object) -> None:
        changes.setdefault('enable_on_start', False)
        super().__init__(**changes)

    def ready(self, state: State = State.SWITCH_ON_DISABLED) -> None:
        for drive in self.table.drives:
            make_operational(drive, 1.0, state)

    def report(self, drive, state: State) -> None:
        previous = drive.cia402_state
        drive.statusword = statusword_for(state)
        self.policy.state_reported(drive, previous)


@pytest.fixture
def rig():
    return Rig()


def test_target_succeeds_enabling_only_when_wanted_and_every_drive_is_ready(rig):
    rig.ready()
    assert rig.policy.target() is Target.SWITCH_ON_DISABLED          # not asked
    rig.policy.enable_wanted = True
    assert rig.policy.target() is Target.OPERATION_ENABLED
    rig.second.state = LinkState.LOST
    assert rig.policy.target() is Target.SWITCH_ON_DISABLED          # one missing stops both
    rig.second.state = LinkState.OPERATIONAL
    rig.second.emcy_latched, rig.second.last_emcy = True, emcy(2, OVER_CURRENT)
    assert rig.policy.target() is Target.SWITCH_ON_DISABLED
    rig.second.emcy_latched = False
    rig.second.statusword = statusword_for(State.FAULT_REACTION_ACTIVE)
    assert rig.policy.target() is Target.SWITCH_ON_DISABLED
    rig.second.statusword = statusword_for(State.SWITCH_ON_DISABLED)
    rig.policy.shut_down()
    assert rig.policy.target() is Target.SWITCH_ON_DISABLED and not rig.policy.enable_wanted


def test_fault_succeeds_keeping_the_first_reason_and_dropping_the_request(rig):
    rig.policy.enable_wanted = True
    rig.policy.fault('node 0x02 lost: no heartbeat for 0.36 s')
    rig.policy.fault('node 0x01 reports FAULT')                      # a consequence
    assert rig.policy.stop_reason == 'node 0x02 lost: no heartbeat for 0.36 s'
    assert not rig.policy.enable_wanted


def test_fault_succeeds_keeping_the_request_with_auto_enable():
    rig = Rig(auto_enable=True)
    rig.policy.fault('CAN bus failed: bus-off (error frame)')
    assert rig.policy.enable_wanted
    assert rig.policy.stop_reason == 'CAN bus failed: bus-off (error frame)'


def test_note_cycle_succeeds_clearing_the_stop_reason_once_both_run_again():
    rig = Rig(auto_enable=True)
    rig.ready(State.OPERATION_ENABLED)
    rig.policy.fault('node 0x01 reports FAULT')
    rig.report(rig.first, State.SWITCH_ON_DISABLED)                  # both stopped
    rig.report(rig.second, State.SWITCH_ON_DISABLED)
    for drive in rig.table.drives:
        drive.setpoint_since_stop = True                             # fresh setpoints
    rig.policy.note_cycle()                                          # the stop is over
    assert rig.policy.target() is Target.OPERATION_ENABLED
    rig.report(rig.first, State.OPERATION_ENABLED)
    rig.policy.note_cycle()                                          # node 2 on its way
    assert rig.policy.stop_reason == 'node 0x01 reports FAULT'
    rig.report(rig.second, State.OPERATION_ENABLED)
    rig.policy.note_cycle()
    assert rig.policy.stop_reason is None


def test_state_reported_succeeds_stopping_once_per_fault(rig):
    rig.ready(State.OPERATION_ENABLED)
    rig.report(rig.first, State.FAULT)
    assert rig.policy.stop_reason == 'node 0x01 reports FAULT'
    rig.policy.stop_reason = None
    rig.report(rig.first, State.FAULT)                               # the same fault
    assert rig.policy.stop_reason is None
    rig.report(rig.first, State.SWITCH_ON_DISABLED)                  # reset …
    rig.report(rig.first, State.FAULT_REACTION_ACTIVE)               # … and a new one
    assert rig.policy.stop_reason == 'node 0x01 reports FAULT REACTION ACTIVE'


def test_master_loss_emcy_fails_to_latch_before_any_drive_was_enabled(rig):
    rig.ready()
    rig.policy.enable_wanted = True
    rig.policy.emcy_received(emcy(2, HEARTBEAT_LOST))
    # The watchdog of a drive that never ran stopped nothing: start-up goes on.
    assert not rig.second.emcy_latched and rig.policy.stop_reason is None
    assert rig.policy.enable_wanted
    assert rig.second.last_emcy.code == HEARTBEAT_LOST                # shown, all the same
    assert rig.policy.target() is Target.OPERATION_ENABLED


def test_master_loss_emcy_succeeds_latching_once_a_drive_was_enabled(rig):
    rig.ready()
    rig.policy.enable_wanted = True
    rig.report(rig.first, State.OPERATION_ENABLED)                   # node 1 ran
    rig.policy.emcy_received(emcy(2, HEARTBEAT_LOST))
    assert rig.second.emcy_latched and not rig.policy.enable_wanted
    assert rig.policy.stop_reason == ('node 0x02: EMCY 0x8130 life guard or heartbeat error '
                                      '(error register 0x11)')


def test_other_emcy_succeeds_latching_before_any_drive_was_enabled(rig):
    rig.ready()
    rig.policy.emcy_received(emcy(1, OVER_CURRENT, 0x03))
    assert rig.first.emcy_latched
    assert rig.policy.stop_reason == ('node 0x01: EMCY 0x2310 continuous over-current '
                                      '(error register 0x03)')


def test_error_reset_emcy_fails_to_hide_a_latched_fault(rig):
    rig.ready()
    rig.policy.emcy_received(emcy(1, OVER_CURRENT, 0x03))
    rig.policy.emcy_received(emcy(1, 0x0000, 0x00))
    assert rig.first.emcy_latched and rig.first.last_emcy.code == OVER_CURRENT
    rig.policy.emcy_received(emcy(2, 0x0000, 0x00))                  # nothing latched there
    assert rig.second.last_emcy.code == 0x0000 and not rig.second.emcy_latched


def test_request_enable_fails_naming_each_blocker(rig):
    rig.first.state, rig.first.problem = LinkState.UNCONFIGURED, None
    rig.second.state = LinkState.CONFIGURING                         # a lost one, retried
    rig.second.problem = rig.second.lost_reason = 'no heartbeat for 0.36 s'
    accepted, message = rig.policy.request_enable(True)
    assert not accepted
    assert message == ('cannot enable: node 0x01 waiting for configuration; '
                       'node 0x02 lost: no heartbeat for 0.36 s')
    rig.ready()
    rig.first.statusword = statusword_for(State.FAULT)
    rig.second.emcy_latched, rig.second.last_emcy = True, emcy(2, OVER_CURRENT)
    assert rig.policy.request_enable(True) == (
        False, 'cannot enable: node 0x01 in FAULT (call reset_faults); '
               'node 0x02 EMCY 0x2310 not reset (call reset_faults)')
    assert not rig.policy.enable_wanted


def test_request_enable_fails_for_an_unwatched_drive_unless_allowed():
    for required in (True, False):
        rig = Rig(require_master_watch=required)
        rig.ready()
        make_operational(rig.second, 1.0, State.SWITCH_ON_DISABLED,
                         drive_setup(master_watch=MasterWatch.NONE))
        accepted, message = rig.policy.request_enable(True)
        assert accepted is not required
        assert message == (f'cannot enable: node 0x02 {UNWATCHED}' if required
                           else 'enabling node 0x01, node 0x02')


def test_request_enable_succeeds_forgetting_the_stop_reason(rig):
    rig.ready()
    rig.policy.fault('node 0x01 reports FAULT')
    assert rig.policy.request_enable(True) == (True, 'enabling node 0x01, node 0x02')
    assert rig.policy.enable_wanted and rig.policy.stop_reason is None
    assert rig.policy.request_enable(False) == (
        True, 'disabling: quick stop, then switch on disabled')
    assert not rig.policy.enable_wanted


def test_reset_faults_succeeds_resetting_acknowledging_and_retrying(rig):
    rig.ready()
    rig.first.statusword = statusword_for(State.FAULT)
    rig.first.emcy_latched, rig.first.last_emcy = True, emcy(1, OVER_CURRENT)
    rig.second.state, rig.second.next_attempt = LinkState.INCOMPATIBLE, float('inf')
    assert rig.policy.reset_faults() == (True, 'fault reset: node 0x01; '
                                               'configuring node 0x02 again')
    assert not rig.first.emcy_latched and rig.first.stepper.fault_reset_pending
    assert rig.second.state is LinkState.UNCONFIGURED and rig.second.next_attempt < 1e9
    assert rig.table.rescheduled.is_set()                            # the supervisor wakes
    rig.first.statusword = statusword_for(State.SWITCH_ON_DISABLED)
    assert rig.policy.reset_faults() == (True, 'no drive in fault')


def test_reset_faults_fails_without_a_bus(rig):
    rig.ready()
    rig.first.emcy_latched = True
    rig.table.connected = False
    assert rig.policy.reset_faults() == (False, 'bus not connected')
    assert rig.first.emcy_latched


def test_shut_down_succeeds_zeroing_every_setpoint(rig):
    rig.first.velocity_setpoint, rig.second.torque_setpoint = 5.0, 0.1
    rig.policy.shut_down()
    assert all(d.velocity_setpoint == d.torque_setpoint == 0.0 for d in rig.table.drives)
    assert rig.policy.shutting_down


def test_request_enable_fails_once_shutting_down(rig):
    rig.ready()
    with rig.table.lock:
        rig.policy.shut_down()
    assert rig.policy.request_enable(True) == (False, 'cannot enable: shutting down')
    assert not rig.policy.enable_wanted


# -- issue 25: the stop paths, rule by rule -------------------------------------------------
def running(rig: Rig, now: float = 1.0) -> None:
    """Both drives enabled, wanted there, and held there by their steppers."""
    rig.ready(State.OPERATION_ENABLED)
    rig.policy.enable_wanted = True
    for drive in rig.table.drives:
        drive.stepper.target = Target.OPERATION_ENABLED
        drive.stepper.step(State.OPERATION_ENABLED, True, now)


def test_state_reported_succeeds_stopping_a_drive_that_leaves_enabled_by_itself(rig):
    running(rig)
    rig.report(rig.first, State.QUICK_STOP_ACTIVE)
    assert rig.policy.stop_reason.startswith(
        'node 0x01 left OPERATION ENABLED by itself for QUICK STOP ACTIVE')
    assert rig.policy.held and rig.policy.target() is Target.SWITCH_ON_DISABLED


def test_state_reported_fails_to_blame_a_drive_for_a_stop_the_master_asked_for(rig):
    running(rig)
    for drive in rig.table.drives:
        drive.stepper.target = Target.SWITCH_ON_DISABLED
        drive.stepper.step(State.OPERATION_ENABLED, False, 1.01)   # quick stop sent
    rig.report(rig.first, State.QUICK_STOP_ACTIVE)
    assert rig.policy.stop_reason is None and not rig.policy.held


def test_target_fails_to_enable_an_unwatched_drive_on_any_path():
    for changes in ({'enable_on_start': True}, {'auto_enable': True}):
        rig = Rig(**changes)
        rig.ready()
        make_operational(rig.first, 1.0, State.SWITCH_ON_DISABLED,
                         drive_setup(master_watch=MasterWatch.NONE))
        assert rig.policy.enable_wanted
        assert rig.policy.target() is Target.SWITCH_ON_DISABLED, changes


def test_commands_succeed_only_with_setpoints_newer_than_the_enable(rig):
    rig.ready(State.OPERATION_ENABLED)
    rig.first.velocity_setpoint, rig.first.velocity_time = 9.4, 1.0      # before the enable
    rig.first.torque_setpoint, rig.first.torque_time = 0.12, 1.0
    rig.policy.enable_wanted = True
    target = rig.policy.target()
    assert rig.policy.commands(rig.first, target, 1.3) == (0.0, 0.0)    # enabled at 1.3
    rig.first.velocity_setpoint, rig.first.velocity_time = 5.0, 1.31
    assert rig.policy.commands(rig.first, target, 1.31) == (5.0, 0.0)


def test_commands_fail_to_move_one_roller_while_the_other_is_not_enabled(rig):
    rig.ready(State.OPERATION_ENABLED)
    rig.policy.enable_wanted = True
    target = rig.policy.target()
    rig.policy.commands(rig.first, target, 1.0)                       # enabled at 1.0
    rig.first.velocity_setpoint, rig.first.velocity_time = 5.0, 1.1
    rig.second.statusword = statusword_for(State.SWITCHED_ON)          # still on its way
    assert rig.policy.commands(rig.first, target, 1.1) == (0.0, 0.0)
    rig.second.statusword = statusword_for(State.OPERATION_ENABLED)
    assert rig.policy.commands(rig.first, target, 1.11) == (5.0, 0.0)


def test_commands_fail_to_pass_a_torque_for_a_refused_velocity(rig):
    rig.ready(State.OPERATION_ENABLED)
    rig.policy.enable_wanted = True
    target = rig.policy.target()
    rig.policy.commands(rig.first, target, 1.0)
    drive = rig.first
    drive.velocity_refused = True
    drive.torque_setpoint, drive.torque_time = 0.24, 1.2
    assert rig.policy.commands(drive, target, 1.2) == (0.0, 0.0)
    # Accepted again at 1.3: the torque of 1.2 was for the refused motion; one of 1.31 is not.
    drive.velocity_refused, drive.torque_fresh_from = False, 1.3
    drive.velocity_setpoint, drive.velocity_time = 2.0, 1.3
    assert rig.policy.commands(drive, target, 1.3) == (2.0, 0.0)
    drive.torque_time = 1.31
    assert rig.policy.commands(drive, target, 1.31) == (2.0, 0.24)


def test_auto_enable_fails_to_release_a_stop_without_a_fresh_setpoint():
    rig = Rig(auto_enable=True)
    rig.ready(State.SWITCH_ON_DISABLED)
    rig.policy.fault('node 0x02 rebooted')
    rig.policy.note_cycle()
    assert rig.policy.held                                             # nobody commands
    rig.first.setpoint_since_stop = rig.second.setpoint_since_stop = True
    rig.policy.note_cycle()
    assert not rig.policy.held and rig.policy.target() is Target.OPERATION_ENABLED
