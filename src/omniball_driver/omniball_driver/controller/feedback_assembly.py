"""One :class:`Feedback` per SYNC, assembled from the TPDOs the drives send on it.

Each SYNC the control loop sends is counted (:meth:`FeedbackAssembly.next_sync`); each
operational drive answers with TPDO1 (statusword, 0x606C) and, if it has one, TPDO2 (0x6064
and/or 0x6077). The set is complete, and delivered at once, when every operational drive's
TPDO1 and TPDO2 came for the current SYNC; a set still incomplete when the next SYNC goes
out is delivered then with what came (the joints of drives that sent nothing are None).
A drive without 0x6064 gets its position integrated from 0x606C over the SYNC periods.
Values are converted with each drive's own units (its rated torque is its own 0x6076).

Threads: the TPDO callbacks run on the bus notifier, :meth:`next_sync` on the control loop
with the table's lock held; the lock guards the SYNC count and the last set too. The
delivery callback runs on either thread, outside the lock.
"""

from __future__ import annotations

import math
import time
from typing import Callable

from omniball_common.cia402 import POSITION_ACTUAL, TORQUE_ACTUAL
from omniball_driver.controller.drive_table import DriveRecord, DriveTable
from omniball_driver.controller.status import Feedback, JointFeedback, LinkState
from omniball_driver.controller.stop_policy import StopPolicy
from omniball_driver.drive.link import PositionFeedback, VelocityFeedback


class FeedbackAssembly:
    """The TPDO sets, SYNC by SYNC.

    :param table: the drives, and the lock.
    :param policy: told of every new statusword.
    :param on_feedback: called once per SYNC with its set (from a bus thread: it must
        return quickly, e.g. by triggering an executor guard condition).
    """

    def __init__(self, table: DriveTable, policy: StopPolicy,
                 on_feedback: Callable[[Feedback], None] | None = None) -> None:
        self._table = table
        self._policy = policy
        self._on_feedback = on_feedback
        #: The SYNCs sent so far, and when the current one went out (monotonic) [s].
        self.sync = 0
        self.sync_time = 0.0
        self._delivered_sync = 0
        self._last: Feedback | None = None

    @property
    def last(self) -> Feedback:
        """The last set delivered; before any, a set of no joints (lock held)."""
        if self._last is None:
            return Feedback(0, (None,) * len(self._table.drives))
        return self._last

    def next_sync(self, now: float) -> Feedback | None:
        """Count the SYNC about to go out at ``now`` (lock held).

        Returns the set of the SYNC it ends, if that never completed and anything came for it,
        to be delivered.
        """
        partial = None
        if self._delivered_sync != self.sync and any(
                self.sync in (d.velocity_sync, d.position_sync) for d in self._table.drives):
            partial = self._snapshot()
        self.sync += 1
        self.sync_time = now
        return partial

    def deliver(self, feedback: Feedback | None) -> None:
        """Hand a set to the callback (lock not held); None is nothing to hand."""
        if feedback is not None and self._on_feedback is not None:
            self._on_feedback(feedback)

    # -- TPDOs (bus notifier thread) ------------------------------------------------------
    def velocity_received(self, node_id: int, frame: VelocityFeedback) -> None:
        """TPDO1 of one drive: statusword and velocity actual."""
        with self._table.lock:
            drive = self._table.by_id(node_id)
            if drive.state is not LinkState.OPERATIONAL:
                return
            previous = drive.cia402_state
            drive.statusword = frame.statusword
            drive.velocity = frame.velocity
            drive.velocity_sync = self.sync
            setup = drive.setup
            if not setup.heartbeat and not setup.guard_time:
                # Its TPDOs are all the heartbeat watch hears of it.
                drive.heard(time.monotonic())
            if not setup.carries(POSITION_ACTUAL):
                self._integrate_position(drive)
            self._policy.state_reported(drive, previous)
            complete = self._take_complete()
            self._table.changed.notify_all()
        self.deliver(complete)

    def position_received(self, node_id: int, frame: PositionFeedback) -> None:
        """TPDO2 of one drive: position actual and/or torque actual."""
        with self._table.lock:
            drive = self._table.by_id(node_id)
            if drive.state is not LinkState.OPERATIONAL:
                return
            if frame.position is not None:
                drive.position = drive.unwrapper.update(frame.position)
            drive.torque = frame.torque
            drive.position_sync = self.sync
            complete = self._take_complete()
        self.deliver(complete)

    def _integrate_position(self, drive: DriveRecord) -> None:
        """Advance a drive's position by its velocity actual over the SYNC period just ended.

        The drive is one without 0x6064 (lock held). It starts at zero; after the drive was
        out of contact it goes on from where it stood, as an unwrapped 0x6064 does.
        """
        if drive.integrated_at is None:
            drive.position = drive.position if drive.position is not None else 0.0
        else:
            drive.position += drive.velocity * (self.sync_time - drive.integrated_at)
        drive.integrated_at = self.sync_time

    def _take_complete(self) -> Feedback | None:
        """Return the current SYNC's set once each operational drive sent its TPDOs (lock held)."""
        if self._delivered_sync == self.sync:
            return None
        running = self._table.operational()
        if not running or any(d.velocity_sync != self.sync or (
                d.setup.tpdo2 is not None and d.position_sync != self.sync) for d in running):
            return None
        return self._snapshot()

    def _snapshot(self) -> Feedback:
        """Return the current SYNC's set as it stands, which counts as delivered (lock held)."""
        self._delivered_sync = self.sync
        joints = []
        for drive in self._table.drives:
            fresh = self.sync in (drive.velocity_sync, drive.position_sync)
            if drive.state is not LinkState.OPERATIONAL or not fresh or drive.position is None:
                joints.append(None)
                continue
            units = drive.units
            # Unknown, not zero (REP 103), for a drive whose TPDOs carry no 0x6077.
            measured = drive.torque is not None and drive.setup.carries(TORQUE_ACTUAL)
            effort = units.roller_torque(drive.torque) if measured else math.nan
            joints.append(JointFeedback(drive.node_id, units.roller_angle(drive.position),
                                        units.roller_speed(drive.velocity), effort))
        self._last = Feedback(self.sync, tuple(joints), self.sync_time)
        return self._last
