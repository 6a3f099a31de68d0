"""Bus health on its own: frames counted and judged, bus-off and failures, reconnects."""

from __future__ import annotations

import time

import can
import pytest
from controller_fakes import GENERIC, PolicyRig, drive_setup, make_operational

from omniball_common.cia402 import POSITION_ACTUAL, TORQUE_ACTUAL, State
from omniball_driver.controller.bus_health import CAN_ERR_BUSOFF, BusHealth
from omniball_driver.controller.status import LinkState

#: Controller problem (linux/can/error.h CAN_ERR_CRTL): an error frame that is not bus-off.
CAN_ERR_CRTL = 0x04


class Rig(PolicyRig):
    def __init__(self, **changes: object) -> None:
        super().__init__(**changes)
        self.health = BusHealth(self.table, self.settings, self.policy)

    def status(self):
        with self.table.lock:
            return self.health.status(time.monotonic())


@pytest.fixture
def rig():
    return Rig()


def frame(can_id: int, length: int, **options: object) -> can.Message:
    return can.Message(arbitration_id=can_id, data=bytes(length), is_extended_id=False,
                       **options)


def test_frames_succeed_ignored_and_counted_by_reason(rig):
    for msg in (frame(0x181, 6), frame(0x701, 1),                      # expected
                frame(0x181, 3), frame(0x082, 4),                      # wrong length
                frame(0x123, 8),                                       # nobody's id
                can.Message(arbitration_id=0x282, is_remote_frame=True, dlc=6,
                            is_extended_id=False),
                can.Message(arbitration_id=0x1ABCDE, data=bytes(8), is_extended_id=True)):
        rig.health.frame_seen(msg)
    status = rig.status()
    assert status.rejected_frames == {'unknown id': 1, 'wrong length': 2, 'remote frame': 1,
                                      'extended id': 1}
    assert status.last_rejected == 'extended id 0x001ABCDE'
    assert status.connected and rig.policy.stop_reason is None


def test_frames_succeed_judged_by_the_tpdos_each_drive_was_configured_with(rig):
    position_only = GENERIC.tpdo2.without(TORQUE_ACTUAL)           # 0x6064: 4 bytes
    with rig.table.lock:
        rig.health.expect(1, drive_setup(tpdo2=position_only))
        rig.health.expect(2, drive_setup(tpdo2=None))
    assert position_only.indices() == (POSITION_ACTUAL,)
    for msg in (frame(0x281, 4), frame(0x281, 6), frame(0x282, 6)):
        rig.health.frame_seen(msg)
    assert rig.status().rejected_frames['wrong length'] == 1      # 0x281 with 6 bytes
    assert rig.status().rejected_frames['unknown id'] == 1        # node 2 sends no TPDO2


def test_sent_frames_succeed_counted_in_the_load_not_judged(rig):
    # 100 eight-byte frames of 135 bits each in the last second at 1 Mbit/s: 1.35 %.
    for _ in range(100):
        rig.health.frame_seen(frame(0x123, 8, is_rx=False))
    status = rig.status()
    assert status.load_percent == pytest.approx(1.35)
    assert status.rejected_frames['unknown id'] == 0


def test_error_frame_succeeds_counted_without_failing_the_bus(rig):
    rig.health.frame_seen(can.Message(is_error_frame=True, arbitration_id=CAN_ERR_CRTL))
    status = rig.status()
    assert status.error_frames == 1 and status.connected


def test_bus_off_succeeds_failing_the_bus_and_every_drive_with_it(rig):
    first, second = rig.table.drives
    make_operational(first, 1.0, State.OPERATION_ENABLED)
    second.state = LinkState.LOST                                 # keeps what it was
    rig.health.frame_seen(can.Message(is_error_frame=True, arbitration_id=CAN_ERR_BUSOFF))
    status = rig.status()
    assert not status.connected and status.error_frames == 1
    assert status.last_error == 'bus-off (error frame)'
    assert first.state is LinkState.UNCONFIGURED and first.problem == 'bus failed'
    assert first.statusword is None and second.state is LinkState.LOST
    assert rig.journal == [('suspend', 1), ('suspend', 2)]        # nothing more sent
    assert rig.policy.stop_reason == 'CAN bus failed: bus-off (error frame)'
    assert rig.table.rescheduled.is_set()                         # the supervisor reopens it


def test_failed_succeeds_once_per_failure_and_not_while_shutting_down(rig):
    rig.health.receive_failed(OSError('Network is down'))
    rig.health.failed('send failed: Transmit buffer full')        # the same failure
    assert rig.status().last_error == 'receive failed: Network is down'
    with rig.table.lock:
        rig.health.opened()
        rig.policy.shut_down()
    rig.health.failed('send failed: Transmit buffer full')
    assert rig.status().connected                                 # stopping: not a failure


def test_opened_succeeds_counting_each_bus_after_the_first_as_a_reconnect(rig):
    with rig.table.lock:
        rig.health.opened()
    assert rig.status().reconnects == 0
    rig.health.failed('bus-off (error frame)')
    rig.health.reopen_failed(OSError('No such device'))
    assert rig.status().last_error == 'No such device'
    with rig.table.lock:
        rig.health.opened()
    status = rig.status()
    assert status.connected and status.reconnects == 1


def test_can_log_succeeds_counting_every_frame(tmp_path):
    rig = Rig(can_log_file=str(tmp_path / 'bus.log'))
    rig.health.frame_seen(frame(0x181, 6))
    rig.health.frame_seen(frame(0x201, 6, is_rx=False))
    rig.health.close()
    assert rig.status().frames_logged == 2
    assert len(list(can.LogReader(str(tmp_path / 'bus.log')))) == 2
