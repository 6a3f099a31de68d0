"""Rings in memory both processes map: setpoints to the control process, feedback from it.

Each ring has one writer and one reader, and no lock: a slot carries a sequence number,
odd while its writer fills it, ``2n + 2`` once record ``n`` is in. The reader copies a
slot and takes it only if the number read before and after is the one it expects, so a
writer never waits for its reader, and a reader that fell a whole ring behind skips to the
oldest record still there and counts the ones it lost (for setpoints only the newest
counts anyway). Either side stopped at any instant leaves nothing the other must undo.

The memory is a ``memfd`` (Linux): it has no name in any file system, is handed to the
control process as a descriptor, and is freed by the kernel once both processes have
closed it, so a process that is killed leaves no segment behind.
"""

from __future__ import annotations

import math
import mmap
import os
import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Sequence

from omniball_driver.bus.embedded_simulator import GroundTruth
from omniball_driver.controller.status import Feedback, JointFeedback

_SEQUENCE = struct.Struct('<Q')
#: Slots per ring: at 1 kHz of setpoints a reader 60 ms late loses none.
SLOTS = 64


class SharedRing:
    """One single-writer, single-reader ring of fixed-size records.

    :param buffer: the shared memory.
    :param offset: where the ring starts in it.
    :param record: the layout of one record.
    :param slots: how many records it holds.
    """

    def __init__(self, buffer: mmap.mmap, offset: int, record: struct.Struct,
                 slots: int = SLOTS) -> None:
        self._buffer = buffer
        self._offset = offset
        self._record = record
        self._slots = slots
        self._slot_size = _SEQUENCE.size + record.size
        self._next = 0
        #: Records the reader found overwritten before it read them.
        self.lost = 0

    @staticmethod
    def size(record: struct.Struct, slots: int = SLOTS) -> int:
        return slots * (_SEQUENCE.size + record.size)

    def _slot(self, index: int) -> int:
        return self._offset + (index % self._slots) * self._slot_size

    def put(self, *values: object) -> None:
        """Write the next record (the writer's side)."""
        index, self._next = self._next, self._next + 1
        slot = self._slot(index)
        _SEQUENCE.pack_into(self._buffer, slot, 2 * index + 1)
        self._record.pack_into(self._buffer, slot + _SEQUENCE.size, *values)
        _SEQUENCE.pack_into(self._buffer, slot, 2 * index + 2)

    def take(self) -> list[tuple]:
        """Return the records written since the last call, oldest first (the reader's side)."""
        records = []
        while True:
            index = self._next
            slot = self._slot(index)
            (before,) = _SEQUENCE.unpack_from(self._buffer, slot)
            expected = 2 * index + 2
            if before < expected:
                return records          # not written yet, or being written
            if before == expected:
                values = self._record.unpack_from(self._buffer, slot + _SEQUENCE.size)
                (after,) = _SEQUENCE.unpack_from(self._buffer, slot)
                if after == expected:
                    records.append(values)
                    self._next += 1
                    continue
                before = after
            # Overwritten: the writer is a ring ahead. The oldest record still held is the
            # one after the newest's predecessors a ring back.
            newest = (before - 1) // 2
            skip_to = max(index + 1, newest - self._slots + 1)
            self.lost += skip_to - index
            self._next = skip_to


class SetpointKind(IntEnum):
    """What one setpoint record says: velocities, (line or hold) torques, or a refusal."""

    VELOCITY = 0
    TORQUE = 1
    REFUSED = 2
    HOLD_TORQUE = 3


def _setpoint_record(joints: int) -> struct.Struct:
    # kind, mask of the joints given, the ROS side's monotonic time, the setpoint's stamp
    # (0: none), one value per joint.
    return struct.Struct('<BBdq' + 'd' * joints)


#: The embedded simulator's ground truth at a SYNC: time, pose, twist, roller speeds,
#: slipping, ball stuck, traction margin (GroundTruth's fields in order).
_TRUTH_RECORD = struct.Struct('<7d2d??d')


def _feedback_record(joints: int) -> struct.Struct:
    # SYNC count, SYNC time, then per joint: present, node id, position, velocity, effort.
    return struct.Struct('<Qd' + 'BBddd' * joints)


@dataclass
class SharedRings:
    """The rings of one control process, over one memfd: setpoints, feedback, ground truth.

    :param fd: the memfd (the control process is handed it; close both sides to free it).
    """

    fd: int
    joints: int
    setpoints: SharedRing
    feedback: SharedRing
    truth: SharedRing
    _memory: mmap.mmap

    @classmethod
    def create(cls, joints: int) -> SharedRings:
        """Make the memory for ``joints`` drives (the ROS side)."""
        fd = os.memfd_create('omniball-control', os.MFD_CLOEXEC)
        os.ftruncate(fd, cls._size(joints))
        return cls.attach(fd, joints)

    @classmethod
    def attach(cls, fd: int, joints: int) -> SharedRings:
        """Map a memfd made by :meth:`create` (the control process)."""
        memory = mmap.mmap(fd, cls._size(joints))
        setpoint, feedback = _setpoint_record(joints), _feedback_record(joints)
        truth_at = SharedRing.size(setpoint) + SharedRing.size(feedback)
        return cls(fd, joints, SharedRing(memory, 0, setpoint),
                   SharedRing(memory, SharedRing.size(setpoint), feedback),
                   SharedRing(memory, truth_at, _TRUTH_RECORD), memory)

    @staticmethod
    def _size(joints: int) -> int:
        return (SharedRing.size(_setpoint_record(joints))
                + SharedRing.size(_feedback_record(joints)) + SharedRing.size(_TRUTH_RECORD))

    def close(self) -> None:
        """Unmap and close this side's descriptor."""
        self._memory.close()
        os.close(self.fd)

    # -- setpoints ------------------------------------------------------------------------
    def put_setpoints(self, kind: int, values: Sequence[float | None], now: float,
                      stamp: int | None = None) -> None:
        mask = sum(1 << joint for joint, value in enumerate(values) if value is not None)
        self.setpoints.put(kind, mask, now, stamp or 0,
                           *(0.0 if value is None else value for value in values))

    @staticmethod
    def setpoint_values(record: tuple
                        ) -> tuple[SetpointKind, list[float | None], float, int | None]:
        """Return (kind, values with None where not given, time, stamp) of a record."""
        kind, mask, now, stamp, *values = record
        given = [value if mask & (1 << joint) else None for joint, value in enumerate(values)]
        return SetpointKind(kind), given, now, stamp or None

    # -- feedback -------------------------------------------------------------------------
    def put_feedback(self, feedback: Feedback) -> None:
        fields: list[object] = [feedback.sync, feedback.sync_time]
        for joint in feedback.joints:
            if joint is None:
                fields += [0, 0, math.nan, math.nan, math.nan]
            else:
                fields += [1, joint.node_id, joint.position, joint.velocity, joint.effort]
        self.feedback.put(*fields)

    @staticmethod
    def feedback_of(record: tuple) -> Feedback:
        sync, sync_time, *fields = record
        joints = []
        for start in range(0, len(fields), 5):
            present, node_id, position, velocity, effort = fields[start:start + 5]
            joints.append(JointFeedback(node_id, position, velocity, effort) if present
                          else None)
        return Feedback(sync, tuple(joints), sync_time)

    # -- ground truth ---------------------------------------------------------------------
    def put_truth(self, truth: GroundTruth) -> None:
        self.truth.put(truth.time, truth.x, truth.y, truth.yaw, truth.vx, truth.vy,
                       truth.yaw_rate, *truth.roller_speeds, truth.slipping, truth.ball_stuck,
                       truth.traction_margin)

    @staticmethod
    def truth_of(record: tuple) -> GroundTruth:
        time, x, y, yaw, vx, vy, yaw_rate, roller_1, roller_2, slipping, stuck, margin = record
        return GroundTruth(time, x, y, yaw, vx, vy, yaw_rate, (roller_1, roller_2), slipping,
                           stuck, margin)
