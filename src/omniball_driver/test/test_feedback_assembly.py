"""Feedback sets from TPDOs, SYNC by SYNC, with positions by hand in increments."""

from __future__ import annotations

import math

import pytest
from controller_fakes import (GENERIC, INCREMENTS_PER_RADIAN, PolicyRig, drive_setup,
                              make_operational)

from omniball_common.cia402 import POSITION_ACTUAL, State, statusword_for
from omniball_driver.controller.feedback_assembly import FeedbackAssembly
from omniball_driver.controller.status import Feedback, LinkState
from omniball_driver.drive.link import PositionFeedback, VelocityFeedback

ENABLED = statusword_for(State.OPERATION_ENABLED)
#: TPDO2 with 0x6077 alone: the position is integrated from 0x606C.
TORQUE_ONLY = drive_setup(tpdo2=GENERIC.tpdo2.without(POSITION_ACTUAL))


class Rig(PolicyRig):
    def __init__(self) -> None:
        super().__init__()
        self.delivered: list[Feedback] = []
        self.assembly = FeedbackAssembly(self.table, self.policy, self.delivered.append)

    def velocity(self, node_id: int, velocity: int, statusword: int = ENABLED) -> None:
        self.assembly.velocity_received(node_id, VelocityFeedback(statusword, velocity))

    def position(self, node_id: int, position: int | None, torque: int | None = 0) -> None:
        self.assembly.position_received(node_id, PositionFeedback(position, torque))

    def sync(self, now: float) -> Feedback | None:
        with self.table.lock:
            return self.assembly.next_sync(now)


@pytest.fixture
def rig():
    return Rig()


def test_set_succeeds_complete_only_with_every_tpdo_of_the_current_sync(rig):
    for drive in rig.table.drives:
        make_operational(drive, 0.0)
    assert rig.sync(1.0) is None                         # nothing came for SYNC 0
    rig.velocity(1, 26076)
    rig.position(1, 2608)
    rig.velocity(2, -13038)
    assert rig.delivered == []                           # node 2's TPDO2 still missing
    rig.position(2, -1304, torque=250)
    [feedback] = rig.delivered
    assert feedback.sync == 1 and feedback.sync_time == 1.0
    first, second = feedback.joints
    # 26076 / 2607.5946 = 10.00002 rad/s; 2608 increments = 1.00016 rad.
    assert first.velocity == pytest.approx(10.00002, abs=1e-5)
    assert first.position == pytest.approx(2608 / INCREMENTS_PER_RADIAN)
    assert second.velocity == pytest.approx(-5.00001, abs=1e-5)
    # 250 ‰ of 0.48 N·m at the roller: 0.12 N·m.
    assert second.effort == pytest.approx(0.12)
    rig.position(2, -1304)                               # a repeat delivers nothing
    assert len(rig.delivered) == 1
    with rig.table.lock:
        assert rig.assembly.last is feedback


def test_set_succeeds_without_waiting_for_a_tpdo2_the_drive_lacks(rig):
    make_operational(rig.first, 0.0, setup=drive_setup(tpdo2=None))
    make_operational(rig.second, 0.0)
    rig.sync(1.0)
    rig.velocity(2, 0)
    rig.position(2, 0)
    assert rig.delivered == []
    rig.velocity(1, 0)                                   # its TPDO1 is all it sends
    assert len(rig.delivered) == 1
    assert rig.delivered[0].joints[0].position == 0.0    # integrated, from zero


def test_effort_succeeds_unknown_for_a_drive_without_tpdo2(rig):
    make_operational(rig.first, 0.0, setup=drive_setup(tpdo2=None))
    rig.sync(1.0)
    rig.velocity(1, 0)
    # JointFeedback: NaN where the drive does not measure it (its 'effort' feature says so).
    assert math.isnan(rig.delivered[0].joints[0].effort)


def test_set_succeeds_without_waiting_for_a_drive_not_operational(rig):
    make_operational(rig.first, 0.0)
    rig.second.state = LinkState.LOST
    rig.sync(1.0)
    rig.velocity(2, 500)                                 # from a lost drive: ignored
    rig.velocity(1, 0)
    rig.position(1, 0)
    assert [f.joints[1] for f in rig.delivered] == [None]
    assert rig.second.velocity == 0


def test_next_sync_succeeds_handing_over_an_incomplete_set(rig):
    for drive in rig.table.drives:
        make_operational(drive, 0.0)
    rig.sync(1.0)
    assert rig.sync(1.01) is None                        # nothing came for SYNC 1
    rig.velocity(1, 2608)
    rig.position(1, 100)
    partial = rig.sync(1.02)                             # node 2 never answered SYNC 2
    assert partial.sync == 2 and partial.sync_time == 1.01
    assert partial.joints[0].position == pytest.approx(100 / INCREMENTS_PER_RADIAN)
    assert partial.joints[1] is None
    assert rig.delivered == []                           # the control loop delivers it


def test_position_succeeds_integrated_from_velocity_over_each_sync_period(rig):
    make_operational(rig.first, 0.0, setup=TORQUE_ONLY)
    rig.second.state = LinkState.LOST
    rig.sync(1.00)
    rig.velocity(1, 2608)                                # 1.00016 rad/s (2607.59 rounded)
    assert rig.first.position == 0.0                     # it starts at zero
    rig.sync(1.01)
    rig.velocity(1, 2608)
    # 2608 increments/s over the 10 ms SYNC period: 26.08 increments.
    assert rig.first.position == pytest.approx(26.08)
    rig.sync(1.025)                                      # a late cycle: 15 ms
    rig.velocity(1, -1000)
    assert rig.first.position == pytest.approx(26.08 - 15.0)
    rig.position(1, None, torque=-20)                    # its TPDO2: torque alone
    joint = rig.delivered[-1].joints[0]
    assert joint.position == pytest.approx(11.08 / INCREMENTS_PER_RADIAN)
    assert joint.effort == pytest.approx(-20 * 0.48 / 1000)


def test_position_succeeds_integrating_on_after_the_drive_was_out_of_contact(rig):
    make_operational(rig.first, 0.0, setup=TORQUE_ONLY)
    rig.sync(1.00)
    rig.velocity(1, 2608)
    rig.sync(1.01)
    rig.velocity(1, 2608)
    make_operational(rig.first, 2.0, setup=TORQUE_ONLY)  # rebooted, configured again
    rig.sync(2.00)
    rig.velocity(1, 2608)
    assert rig.first.position == pytest.approx(26.08)   # no jump back to zero


def test_units_succeed_per_drive_with_its_own_rated_torque(rig):
    make_operational(rig.first, 0.0)
    make_operational(rig.second, 0.0, setup=drive_setup(rated_torque_mnm=240))
    rig.sync(1.0)
    for node_id in (1, 2):
        rig.velocity(node_id, 0)
        rig.position(node_id, 0, torque=250)
    first, second = rig.delivered[0].joints
    # 250 ‰ of 4 × 0.12 N·m and of 4 × 0.24 N·m.
    assert first.effort == pytest.approx(0.12) and second.effort == pytest.approx(0.24)


def test_tpdo1_succeeds_keeping_alive_a_drive_without_heartbeat_or_guarding(rig):
    make_operational(rig.first, 0.0, setup=drive_setup(heartbeat=False, guard_time=0.0))
    make_operational(rig.second, 0.0)
    rig.velocity(1, 0)
    rig.velocity(2, 0)
    assert rig.first.last_heartbeat > 0.0                # its TPDOs are all there is of it
    assert rig.second.last_heartbeat == 0.0              # its heartbeat speaks for it


def test_tpdo1_succeeds_telling_the_policy_of_a_fault(rig):
    make_operational(rig.first, 0.0)
    rig.velocity(1, 0, statusword=statusword_for(State.FAULT))
    assert rig.first.cia402_state is State.FAULT
    assert rig.policy.stop_reason == 'node 0x01 reports FAULT'


def test_last_succeeds_empty_before_any_set(rig):
    with rig.table.lock:
        assert rig.assembly.last == Feedback(0, (None, None))
