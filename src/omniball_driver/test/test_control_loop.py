"""The control loop's cycle and its sends between cycles, at hand-picked instants.

The cycle is called directly (no thread); links and network are fakes noting each frame,
in order, in one journal.
"""

from __future__ import annotations

import threading
import time

import can
import pytest
from controller_fakes import FakeNetwork, PolicyRig, drive_setup, make_operational

from omniball_common.cia402 import State
from omniball_driver.controller.bus_health import BusHealth
from omniball_driver.controller.control_loop import ControlLoop
from omniball_driver.controller.feedback_assembly import FeedbackAssembly
from omniball_driver.controller.status import LinkState
from omniball_driver.controller.watchdogs import Watchdogs
from omniball_driver.drive.link import PositionFeedback, VelocityFeedback

QUICK_STOP, DISABLE_VOLTAGE, ENABLE_OPERATION = 0x02, 0x00, 0x0F
MASTER_HEARTBEAT = ('frame', 0x77F, b'\x05')          # node 0x7F, NMT OPERATIONAL
#: Bound of every wait for another thread [s].
WAIT = 5.0


class Rig(PolicyRig):
    def __init__(self, **changes: object) -> None:
        super().__init__(**changes)
        self.network = FakeNetwork(self.journal)
        self.watchdogs = Watchdogs(self.table, self.settings, self.policy)
        self.feedback = FeedbackAssembly(self.table, self.policy)
        self.health = BusHealth(self.table, self.settings, self.policy)
        self.loop = ControlLoop(self.table, self.settings, self.network, self.policy,
                                self.watchdogs, self.feedback, self.health)

    def running(self, now: float) -> None:
        """Both drives configured at ``now``, in OPERATION ENABLED, and wanted there."""
        for drive in self.table.drives:
            make_operational(drive, now, State.OPERATION_ENABLED)
        self.policy.enable_wanted = True

    def sent(self) -> list[tuple]:
        """Return the journal since the last call."""
        sent, self.journal[:] = list(self.journal), []
        return sent


@pytest.fixture
def rig():
    return Rig()


def test_cycle_succeeds_sending_rpdos_then_sync_then_the_master_heartbeat(rig):
    for drive in rig.table.drives:
        make_operational(drive, 1.0)                  # no statusword yet
    rig.loop.cycle(1.0)
    # Quick stop until a statusword tells the state; zero velocity, zero torque offset.
    assert rig.sent() == [('RPDO', 1, (QUICK_STOP, 0), 0), ('RPDO', 2, (QUICK_STOP, 0), 0),
                          ('SYNC',), MASTER_HEARTBEAT,
                          ('guard request', 1), ('guard request', 2)]
    assert rig.feedback.sync == 1 and rig.feedback.sync_time == 1.0


def test_cycle_succeeds_sending_the_master_heartbeat_at_its_own_period(rig):
    for drive in rig.table.drives:
        make_operational(drive, 1.0)
    heard = []
    for now in (1.0, 1.05, 1.099, 1.1, 1.15):         # heartbeat_period 0.1 s
        rig.loop.cycle(now)
        heard.append(MASTER_HEARTBEAT in rig.sent())
    assert heard == [True, False, False, True, False]


def test_cycle_succeeds_commanding_setpoints_in_increments_only_while_running(rig):
    rig.running(1.0)
    rig.loop.set_setpoints([10.0, -5.0], torque=False, now=0.99)
    rig.loop.set_setpoints([0.12, None], torque=True, now=0.99)
    rig.sent()                                        # sent at once too (tests below)
    rig.loop.cycle(1.0)
    # 10 rad/s × 2607.5946 = 26075.95 → 26076; −5 → −13037.97 → −13038;
    # 0.12 N·m / 0.48 N·m = 250 ‰.
    assert rig.sent()[:2] == [('RPDO', 1, (ENABLE_OPERATION, 26076), 250),
                              ('RPDO', 2, (ENABLE_OPERATION, -13038), 0)]
    assert rig.first.velocity_command == 10.0
    rig.policy.request_enable(False)
    rig.loop.cycle(1.01)
    # Asked to disable: quick stop first, and zero velocity while it brakes.
    assert rig.sent()[:2] == [('RPDO', 1, (QUICK_STOP, 0), 0), ('RPDO', 2, (QUICK_STOP, 0), 0)]
    assert rig.first.velocity_command == 0.0 and rig.first.velocity_setpoint == 10.0


def test_cycle_succeeds_leaving_out_rpdo2_without_feedforward(rig):
    make_operational(rig.first, 1.0, State.SWITCH_ON_DISABLED, drive_setup(rpdo2=None))
    rig.second.state = LinkState.LOST                 # nothing at all for a lost drive
    rig.loop.cycle(1.0)
    assert rig.sent()[:2] == [('RPDO', 1, (DISABLE_VOLTAGE, 0), None), ('SYNC',)]


def test_cycle_fails_to_send_anything_without_a_bus(rig):
    rig.running(1.0)
    rig.table.connected = False
    rig.loop.cycle(1.0)
    assert rig.sent() == [] and rig.feedback.sync == 0


def test_cycle_succeeds_not_counting_a_stall_of_this_process_as_silence(rig):
    rig.running(0.9)                                  # last heard at 0.9
    rig.loop.cycle(1.0)
    rig.loop.cycle(2.0)
    # 1 s since the last cycle: 1.0 − period 0.01 − tolerance 0.05 = 0.94 s unobserved, so
    # the drives count as heard at 0.9 + 0.94 = 1.84, silent 0.16 s < 0.35 s: not lost.
    assert rig.first.last_heartbeat == pytest.approx(1.84)
    assert all(d.state is LinkState.OPERATIONAL for d in rig.table.drives)
    rig.loop.cycle(2.05)                              # late by less than the tolerance
    assert rig.first.last_heartbeat == pytest.approx(1.84)
    for now in (2.08, 2.11, 2.14, 2.17):              # on time again: 30 ms apart
        rig.loop.cycle(now)
    assert rig.first.state is LinkState.OPERATIONAL   # 2.17 − 1.84 = 0.33 s
    rig.loop.cycle(2.2)                               # 2.2 − 1.84 = 0.36 s > 0.35 s
    assert rig.first.state is LinkState.LOST


def test_cycle_succeeds_failing_the_bus_when_an_rpdo_is_refused(rig):
    rig.running(1.0)
    rig.second.link.transmit_error = can.CanOperationError('Transmit buffer full')
    rig.loop.cycle(1.0)
    assert ('SYNC',) not in rig.sent()                # no SYNC after a lost RPDO
    assert not rig.table.connected
    assert rig.policy.stop_reason == 'CAN bus failed: send failed: Transmit buffer full'


def test_cycle_succeeds_failing_the_bus_when_sync_is_refused(rig):
    rig.running(1.0)
    rig.network.sync.error = can.CanOperationError('Transmit buffer full')
    rig.loop.cycle(1.0)
    assert MASTER_HEARTBEAT not in rig.sent() and not rig.table.connected


def test_new_setpoint_succeeds_going_out_between_cycles_once_it_changes(rig):
    rig.running(1.0)
    rig.loop.set_setpoints([1.0, 1.0], torque=False, now=0.99)
    rig.loop.cycle(1.0)                               # (0x0F, 2608) to both: 1 × 2607.59
    rig.sent()
    rig.loop.set_setpoints([3.0, None], torque=False, now=1.003)
    # 3 × 2607.5946 = 7822.78 → 7823, RPDO1 alone, to node 1 alone, from this very call.
    assert rig.sent() == [('RPDO', 1, (ENABLE_OPERATION, 7823), None)]
    rig.loop.set_setpoints([None, None], torque=False, now=1.004)   # nothing new
    assert rig.sent() == []
    # Node 2 holds 1 rad/s already; 5.5 ms after the last send (inhibit time 5 ms).
    rig.loop.set_setpoints([1.0, 1.0], torque=False, now=1.0085)
    assert rig.sent() == [('RPDO', 1, (ENABLE_OPERATION, 2608), None)]
    assert not rig.second.velocity_pending


def test_new_setpoint_fails_to_go_out_within_the_inhibit_time(rig):
    rig.running(1.0)
    rig.loop.cycle(1.0)
    rig.sent()
    rig.loop.set_setpoints([3.0, 3.0], torque=False, now=1.001)
    rig.loop.set_setpoints([4.0, 4.0], torque=False, now=1.004)   # 3 ms after: held back
    assert [frame[2] for frame in rig.sent()] == [(ENABLE_OPERATION, 7823)] * 2
    assert rig.first.velocity_pending and rig.second.velocity_pending
    # The next cycle carries it (4 × 2607.59 → 10430), or a setpoint 5.5 ms after the last.
    rig.loop.set_setpoints([4.0, 4.0], torque=False, now=1.0065)
    assert [frame[2] for frame in rig.sent()] == [(ENABLE_OPERATION, 10430)] * 2


def test_new_setpoint_succeeds_reaching_the_bus_after_a_refresh_decided_before_it(rig):
    """Check that a setpoint set during the cycle's refresh goes out after that refresh.

    A setpoint set on another thread while the cycle sends its refresh goes out after that
    refresh, not between its frames: else the drive would be left on the older value until
    the next cycle.
    """
    rig.running(1.0)
    rig.loop.set_setpoints([1.0, 1.0], torque=False, now=0.99)
    rig.sent()
    sending, release = threading.Event(), threading.Event()
    link = rig.first.link
    transmit = link.transmit

    def held_transmit(velocity, torque_offset):
        if not sending.is_set():                      # the cycle's first frame waits
            sending.set()
            assert release.wait(WAIT)
        return transmit(velocity, torque_offset)
    link.transmit = held_transmit
    cycle = threading.Thread(target=rig.loop.cycle, args=(1.0,))
    cycle.start()
    assert sending.wait(WAIT), 'the cycle sent nothing'
    setter = threading.Thread(target=rig.loop.set_setpoints, args=([3.0, 3.0], False, 1.0001))
    setter.start()
    deadline = time.monotonic() + WAIT
    while rig.second.velocity_setpoint != 3.0:        # stored: the setter goes on to send
        assert time.monotonic() < deadline, 'the setpoint was never stored'
        time.sleep(0.001)
    setter.join(0.05)                                 # a setter not held would send now
    assert setter.is_alive() and not any(frame[:1] == ('RPDO',) for frame in rig.journal)
    release.set()
    cycle.join(WAIT)
    setter.join(WAIT)
    # 1 × 2607.59 → 2608 (the cycle's, RPDO1 and RPDO2), then 3 × 2607.59 → 7823 (RPDO1).
    rpdos = [frame for frame in rig.sent() if frame[0] == 'RPDO']
    assert rpdos == [('RPDO', 1, (ENABLE_OPERATION, 2608), 0),
                     ('RPDO', 2, (ENABLE_OPERATION, 2608), 0),
                     ('RPDO', 1, (ENABLE_OPERATION, 7823), None),
                     ('RPDO', 2, (ENABLE_OPERATION, 7823), None)]


def test_setpoints_fail_when_not_finite_or_miscounted_changing_nothing(rig):
    with pytest.raises(ValueError, match='non-finite'):
        rig.loop.set_setpoints([float('nan'), 1.0], torque=False)
    with pytest.raises(ValueError, match='expected 2 values, got 1'):
        rig.loop.set_setpoints([1.0], torque=True)
    assert all(d.velocity_setpoint == d.torque_setpoint == 0.0 for d in rig.table.drives)
    assert not any(d.velocity_pending or d.torque_pending for d in rig.table.drives)


def test_cycle_fails_to_excuse_silence_while_frames_come_in(rig):
    rig.running(0.9)                                  # last heard at 0.9
    rig.loop.cycle(1.0)
    for n in range(21):                               # the other drive heard every 50 ms
        rig.health.receive_gaps.record(1.0 + 0.05 * n)
    rig.loop.cycle(2.0)
    # The cycle is 0.94 s late, but frames came at most 50 ms apart, less than a heartbeat
    # period: the process was listening, so nothing is excused: 2.0 − 0.9 = 1.1 s > 0.35 s.
    assert all(d.state is LinkState.LOST for d in rig.table.drives)
    assert rig.first.problem == 'no heartbeat for 1.10 s'


def test_run_succeeds_stopping_the_drives_naming_an_unexpected_exception(rig):
    rig.running(time.monotonic())
    rig.first.link.transmit_error = ZeroDivisionError('a drive table broke')
    rig.loop.start()
    try:
        wait_for_reason = time.monotonic() + WAIT
        while rig.policy.stop_reason is None and time.monotonic() < wait_for_reason:
            time.sleep(0.001)
    finally:
        rig.loop.stop()
    assert rig.policy.stop_reason == (
        "control loop failed: ZeroDivisionError('a drive table broke')")
    assert not rig.policy.enable_wanted and rig.policy.held


def test_cycle_succeeds_handing_over_an_incomplete_set_before_the_next_sync(rig):
    # Issue 20: a set the last SYNC left incomplete, delivered only after the next SYNC,
    # could be overtaken on the bus thread by the set that SYNC completes (out of order).
    for drive in rig.table.drives:
        make_operational(drive, 1.0, State.SWITCH_ON_DISABLED)
    rig.feedback._on_feedback = lambda feedback: rig.journal.append(('set', feedback.sync))
    rig.loop.cycle(1.0)                                # SYNC 1
    rig.feedback.velocity_received(1, VelocityFeedback(0x0240, 0))
    rig.feedback.position_received(1, PositionFeedback(0, 0))   # node 2 never answers
    rig.sent()
    rig.loop.cycle(1.01)
    sent = rig.sent()
    assert ('set', 1) in sent and sent.index(('set', 1)) < sent.index(('SYNC',))


def feedforward(loop: ControlLoop, stamp: int, speed: float, line: float, hold: float,
                now: float) -> None:
    """Give both drives a setpoint of ``stamp``, then its hold and line torques.

    In that order, as dynamics_node publishes them.
    """
    loop.set_setpoints([speed, speed], torque=False, now=now, stamp=stamp)
    loop.set_hold_torques([hold, hold], stamp)
    loop.set_setpoints([line, line], torque=True, now=now, stamp=stamp)


def in_force_at_sync(sent: list[tuple], field: int):
    """Return node 1's RPDO ``field`` (2: RPDO1, 3: torque offset) in force at the SYNC."""
    value = None
    for frame in sent:
        if frame == ('SYNC',):
            return value
        if frame[:2] == ('RPDO', 1) and frame[field] is not None:
            value = frame[field]
    raise AssertionError(f'no SYNC in {sent}')


def offset_at_sync(sent: list[tuple]) -> int:
    """Return node 1's torque offset [‰] in force when the SYNC went out: the one it takes."""
    return in_force_at_sync(sent, 3)


def rpdo1_at_sync(sent: list[tuple]) -> int:
    """Return node 1's target velocity [increments/s] in force when the SYNC went out."""
    return in_force_at_sync(sent, 2)[1]


@pytest.mark.parametrize('interpolating', [True, False], ids=['cyclic_sync', 'profile'])
def test_cycle_succeeds_sending_the_torque_of_the_line_the_sync_really_takes(interpolating):
    rig = Rig()
    for drive in rig.table.drives:
        make_operational(drive, 1.0, State.OPERATION_ENABLED,
                         drive_setup(interpolating=interpolating))
    rig.policy.enable_wanted = True
    rig.loop.cycle(1.0)                               # enabled from here on
    rig.sent()
    feedforward(rig.loop, 1_000, 1.0, line=0.10, hold=0.02, now=1.001)
    rig.loop.cycle(1.01)                              # takes setpoint 1
    # Its line torque as it came: 0.10 / 0.48 N·m = 208.3 → 208 ‰.
    assert offset_at_sync(rig.sent()) == 208
    # No setpoint before the next SYNC: the drive holds 1 rad/s. Interpolating, it gets the
    # hold torque, 0.02 / 0.48 → 42 ‰; stepping, the line torque stays.
    rig.loop.cycle(1.02)
    assert offset_at_sync(rig.sent()) == (42 if interpolating else 208)
    # Two setpoints before the next SYNC. Interpolating, it takes the older, its line from
    # 1 as it came, 0.12 → 250 ‰, and the newer waits for the SYNC after (its line from 2,
    # 0.14 → 292 ‰); stepping, it takes the newest, 0.14 → 292 ‰, at once.
    feedforward(rig.loop, 2_000, 1.2, line=0.12, hold=0.03, now=1.022)
    feedforward(rig.loop, 3_000, 1.4, line=0.14, hold=0.04, now=1.028)
    speed = rig.first.units.target_velocity
    rig.loop.cycle(1.03)
    sent = rig.sent()
    assert rpdo1_at_sync(sent) == speed(1.2 if interpolating else 1.4)
    assert offset_at_sync(sent) == (250 if interpolating else 292)
    # One setpoint more: interpolating, the SYNC takes 3, a period late, and 4 waits in turn;
    # stepping, 4 and its line torque as it came, 0.06 → 125 ‰.
    feedforward(rig.loop, 4_000, 1.5, line=0.06, hold=0.05, now=1.032)
    rig.loop.cycle(1.04)
    sent = rig.sent()
    assert rpdo1_at_sync(sent) == speed(1.4 if interpolating else 1.5)
    assert offset_at_sync(sent) == (292 if interpolating else 125)
    # No setpoint before the next SYNC: interpolating, it catches up with 4 (125 ‰);
    # stepping, the drive holds with the line torque it has.
    rig.loop.cycle(1.05)
    assert offset_at_sync(rig.sent()) == 125
    rig.loop.cycle(1.06)
    assert offset_at_sync(rig.sent()) == (104 if interpolating else 125)   # 0.05 → 104 ‰
    # The stream ends: 0.5 s after the last setpoint the watchdog zeroes it, hold included.
    rig.loop.cycle(1.5325)
    assert offset_at_sync(rig.sent()) == 0 and rig.first.velocity_command == 0.0


def test_cycle_succeeds_sending_the_newest_line_torque_without_hold_torques(rig):
    for drive in rig.table.drives:
        make_operational(drive, 1.0, State.OPERATION_ENABLED, drive_setup(interpolating=True))
    rig.policy.enable_wanted = True
    rig.loop.cycle(1.0)
    rig.loop.set_setpoints([1.0, 1.0], torque=False, now=1.001, stamp=1_000)
    rig.loop.set_setpoints([0.10, 0.10], torque=True, now=1.001, stamp=1_000)
    rig.loop.cycle(1.01)
    rig.sent()
    rig.loop.cycle(1.02)                              # held, but no hold torque known
    assert offset_at_sync(rig.sent()) == 208


def running_at_1_rad_s(hold_torques: bool = True) -> Rig:
    """Return a rig of interpolating drives that took setpoint 1 (1 rad/s, stamp 1000) at 1.01.

    Its line torque 0.10 N·m came with it, and its hold torque 0.02 where ``hold_torques``.
    """
    rig = Rig()
    for drive in rig.table.drives:
        make_operational(drive, 1.0, State.OPERATION_ENABLED, drive_setup(interpolating=True))
    rig.policy.enable_wanted = True
    rig.loop.cycle(1.0)
    if hold_torques:
        feedforward(rig.loop, 1_000, 1.0, line=0.10, hold=0.02, now=1.001)
    else:
        rig.loop.set_setpoints([1.0, 1.0], torque=False, now=1.001, stamp=1_000)
        rig.loop.set_setpoints([0.10, 0.10], torque=True, now=1.001, stamp=1_000)
    rig.loop.cycle(1.01)
    rig.sent()
    return rig


def test_cycle_succeeds_holding_a_target_back_until_the_torque_of_its_line_comes():
    rig = running_at_1_rad_s()
    # Setpoint 2 comes, its feedforward not yet: nothing changes on the bus, and the SYNC
    # keeps 1 rad/s with its hold torque, 0.02 / 0.48 N·m → 42 ‰.
    rig.loop.set_setpoints([1.2, 1.2], torque=False, now=1.015, stamp=2_000)
    assert rig.sent() == []
    rig.loop.cycle(1.02)
    sent = rig.sent()
    assert rpdo1_at_sync(sent) == rig.first.units.target_velocity(1.0)
    assert offset_at_sync(sent) == 42
    # Its torques come: target and line torque go out together, at once.
    rig.loop.set_hold_torques([0.03, 0.03], 2_000)
    rig.loop.set_setpoints([0.12, 0.12], torque=True, now=1.023, stamp=2_000)
    sent = rig.sent()
    assert [frame[:2] for frame in sent] == [('RPDO', 1), ('RPDO', 2)]
    assert sent[0][2][1] == rig.first.units.target_velocity(1.2) and sent[0][3] == 250
    rig.loop.cycle(1.03)                              # 0.12 / 0.48 → 250 ‰ with it
    sent = rig.sent()
    assert rpdo1_at_sync(sent) == rig.first.units.target_velocity(1.2)
    assert offset_at_sync(sent) == 250


def test_cycle_succeeds_holding_a_target_back_for_one_sync_at_most():
    rig = running_at_1_rad_s()
    rig.loop.set_setpoints([1.2, 1.2], torque=False, now=1.015, stamp=2_000)
    rig.loop.cycle(1.02)                              # held back, for its feedforward
    assert rpdo1_at_sync(rig.sent()) == rig.first.units.target_velocity(1.0)
    # None came: the next SYNC takes it anyway, with the newest line torque (0.10 → 208 ‰).
    rig.loop.cycle(1.03)
    sent = rig.sent()
    assert rpdo1_at_sync(sent) == rig.first.units.target_velocity(1.2)
    assert offset_at_sync(sent) == 208


def test_cycle_succeeds_giving_an_interpolating_drive_one_setpoint_a_sync():
    rig = running_at_1_rad_s()
    speed = rig.first.units.target_velocity
    # Setpoint 2 is late: the SYNC at 1.02 holds 1 rad/s, and 2 goes out when it comes.
    rig.loop.cycle(1.02)
    assert rpdo1_at_sync(rig.sent()) == speed(1.0)
    feedforward(rig.loop, 2_000, 1.2, line=0.12, hold=0.03, now=1.021)
    assert rig.sent()[0][2][1] == speed(1.2)
    # Setpoint 3 follows within the period: nothing goes out, the drive keeps 2 as its
    # next target. Each later SYNC takes the setpoint after the one before, each with its
    # own line torque (0.12 → 250 ‰, 0.14 → 292 ‰, 0.06 → 125 ‰), a period late.
    feedforward(rig.loop, 3_000, 1.4, line=0.14, hold=0.04, now=1.028)
    assert rig.sent() == []
    taken = []
    for now, stamp, target, line, hold in ((1.03, 4_000, 1.5, 0.06, 0.05),
                                           (1.04, 5_000, 1.5, 0.05, 0.05), (1.05, None, 0, 0, 0),
                                           (1.06, None, 0, 0, 0)):
        rig.loop.cycle(now)
        sent = rig.sent()
        taken.append((rpdo1_at_sync(sent), offset_at_sync(sent)))
        if stamp is not None:
            feedforward(rig.loop, stamp, target, line=line, hold=hold, now=now + 0.002)
    # 5 (hold 0.05, line 0.05 → 104 ‰) is taken at 1.06, the period without a setpoint
    # having let the stream catch up; the drive then holds it.
    assert taken == [(speed(1.2), 250), (speed(1.4), 292), (speed(1.5), 125),
                     (speed(1.5), 104)]


def test_cycle_succeeds_letting_a_setpoint_wait_one_period_at_most():
    rig = running_at_1_rad_s()
    speed = rig.first.units.target_velocity
    # Three setpoints in one period: the SYNC runs through the first two (0.04 + (0.12 −
    # 0.03) + (0.14 − 0.04) = 0.23 N·m → 479 ‰), and only the newest waits.
    feedforward(rig.loop, 2_000, 1.2, line=0.12, hold=0.03, now=1.012)
    feedforward(rig.loop, 3_000, 1.4, line=0.14, hold=0.04, now=1.014)
    feedforward(rig.loop, 4_000, 1.5, line=0.06, hold=0.05, now=1.016)
    rig.loop.cycle(1.02)
    sent = rig.sent()
    assert (rpdo1_at_sync(sent), offset_at_sync(sent)) == (speed(1.4), 479)
    rig.loop.cycle(1.03)
    sent = rig.sent()
    assert (rpdo1_at_sync(sent), offset_at_sync(sent)) == (speed(1.5), 125)


def test_refusal_succeeds_stopping_a_drive_with_setpoints_waiting():
    rig = running_at_1_rad_s()
    feedforward(rig.loop, 2_000, 1.2, line=0.12, hold=0.03, now=1.012)
    feedforward(rig.loop, 3_000, 1.4, line=0.14, hold=0.04, now=1.014)
    # A refused setpoint: zero at once, and no setpoint that waited comes back after it.
    rig.loop.refuse_setpoints(now=1.015)
    for now in (1.02, 1.03):
        rig.loop.cycle(now)
        sent = rig.sent()
        assert (rpdo1_at_sync(sent), offset_at_sync(sent)) == (0, 0)


def test_cycle_fails_to_hold_a_target_back_without_hold_torques():
    rig = running_at_1_rad_s(hold_torques=False)
    # A feedforward source without hold torques: a new target goes out as it comes.
    rig.loop.set_setpoints([1.2, 1.2], torque=False, now=1.015, stamp=2_000)
    assert rig.sent()[0][2][1] == rig.first.units.target_velocity(1.2)


def test_new_setpoint_succeeds_going_out_at_once_with_the_torque_of_its_line():
    rig = running_at_1_rad_s()
    # Setpoint 2 and its hold torque: nothing goes out (the drive still draws the line to
    # setpoint 1, with its 208 ‰); then its line torque: both at once, together.
    rig.loop.set_setpoints([1.2, 1.2], torque=False, now=1.012, stamp=2_000)
    rig.loop.set_hold_torques([0.03, 0.03], 2_000)
    assert rig.sent() == []
    rig.loop.set_setpoints([0.12, 0.12], torque=True, now=1.0121, stamp=2_000)
    target = rig.first.units.target_velocity(1.2)
    assert rig.sent() == [('RPDO', 1, (0x0F, target), 250), ('RPDO', 2, (0x0F, target), 250)]
