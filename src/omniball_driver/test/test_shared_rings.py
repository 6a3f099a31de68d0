"""The control process's shared rings, without a second process."""

from __future__ import annotations

import math
import os
import struct

import pytest

from omniball_driver.control_process.shared_rings import (SLOTS, SetpointKind, SharedRing,
                                                          SharedRings)
from omniball_driver.controller.status import Feedback, JointFeedback


@pytest.fixture
def rings():
    """Yield a writer's and a reader's view of one memfd, as the two processes have them."""
    writer = SharedRings.create(2)
    reader = SharedRings.attach(os.dup(writer.fd), 2)
    yield writer, reader
    reader.close()
    writer.close()


def test_records_arrive_once_each_in_the_order_written(rings):
    writer, reader = rings
    assert reader.setpoints.take() == []
    writer.put_setpoints(SetpointKind.VELOCITY, [1.5, -2.0], 10.0, 1_700_000_000_123_456_789)
    writer.put_setpoints(SetpointKind.TORQUE, [None, 0.25], 10.5)
    taken = [SharedRings.setpoint_values(r) for r in reader.setpoints.take()]
    assert taken == [(SetpointKind.VELOCITY, [1.5, -2.0], 10.0, 1_700_000_000_123_456_789),
                     (SetpointKind.TORQUE, [None, 0.25], 10.5, None)]
    assert reader.setpoints.take() == []


def test_a_reader_a_ring_behind_keeps_the_newest_and_counts_the_rest(rings):
    writer, reader = rings
    written = SLOTS + 10
    for index in range(written):
        writer.put_setpoints(SetpointKind.VELOCITY, [float(index), 0.0], float(index))
    taken = [SharedRings.setpoint_values(r)[2] for r in reader.setpoints.take()]
    # The ring holds the last SLOTS records; the 10 before them were overwritten.
    assert taken == [float(index) for index in range(10, written)]
    assert reader.setpoints.lost == 10
    writer.put_setpoints(SetpointKind.VELOCITY, [0.0, 0.0], 99.0)
    assert [SharedRings.setpoint_values(r)[2] for r in reader.setpoints.take()] == [99.0]


def test_a_slot_being_written_is_not_taken():
    record = struct.Struct('<d')
    memory = bytearray(SharedRing.size(record))
    writer, reader = SharedRing(memory, 0, record), SharedRing(memory, 0, record)
    writer.put(1.0)
    # The writer stopped half-way through record 1: its sequence number is odd.
    struct.pack_into('<Q', memory, 1 * (8 + record.size), 2 * 1 + 1)
    assert reader.take() == [(1.0,)]
    assert reader.take() == []


def test_feedback_keeps_each_joint_and_a_missing_one(rings):
    writer, reader = rings
    sent = Feedback(41, (JointFeedback(1, 0.5, -3.25, math.nan), None), 123.456)
    writer.put_feedback(sent)
    (record,) = reader.feedback.take()
    got = SharedRings.feedback_of(record)
    assert (got.sync, got.sync_time, got.joints[1]) == (41, 123.456, None)
    joint = got.joints[0]
    assert (joint.node_id, joint.position, joint.velocity) == (1, 0.5, -3.25)
    assert math.isnan(joint.effort)


def test_the_memory_has_no_name_to_leave_behind():
    before = set(os.listdir('/dev/shm'))
    memory = SharedRings.create(2)
    assert os.readlink(f'/proc/self/fd/{memory.fd}').startswith('/memfd:')
    memory.close()
    assert set(os.listdir('/dev/shm')) == before
