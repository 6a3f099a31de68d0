"""The stamps of driver_node's joint_states: the ROS time of the SYNC each set was sampled at.

Kept apart from the node so that the clock arithmetic can be tested on scripted clocks,
without a bus or an executor.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

#: A ROS-time read bracketed by monotonic reads further apart than this was interrupted
#: (the thread descheduled between them): it does not set the clock offset [s].
TIGHT_READ = 0.5e-3
#: Attempts at a tight read before the first offset is taken from the tightest.
FIRST_READ_TRIES = 5
#: ROS time going back by more than this is a jump (the system clock set back, a
#: simulation restarted), which the stamps follow [s]; less is an offset re-measured a
#: little lower, or /clock paused, and the stamps go on increasing.
CLOCK_JUMP_BACK = 1.0


class SyncStamps:
    """joint_states stamps: the ROS time of the SYNC at which the drives sampled each set.

    The controller times a SYNC on the monotonic clock; ROS time (the system clock, or
    /clock under use_sim_time) is that plus an offset. Reading the two clocks one after the
    other and subtracting puts whatever delay falls between the reads into the stamp: a
    thread descheduled there stamps a set before the one published ahead of it. So the
    offset is measured from a ROS-time read between two monotonic reads, and kept only from
    reads close together (:data:`TIGHT_READ`); a stamp is the SYNC's monotonic time plus
    the offset. A stamp that would not come after the last one (the offset re-measured
    lower, /clock advancing in steps or paused) is 1 ns after it, so each stamp strictly
    increases with its SYNC; only a jump of ROS time back by over :data:`CLOCK_JUMP_BACK`
    takes the stamps back with it, as it does every node's clock. A set of an earlier SYNC
    than one already stamped gets no stamp: published, it would go out of order.

    Thread-safe: sets come from the bus notifier and from the control thread.

    :param ros_now: ROS time [ns].
    :param monotonic: the controller's clock [s].
    """

    def __init__(self, ros_now: Callable[[], int],
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        self._ros_now = ros_now
        self._monotonic = monotonic
        self._offset: int | None = None
        self._last: int | None = None
        self._last_sync = -1
        self._lock = threading.Lock()

    def stamp(self, sync: int, sync_time: float) -> int | None:
        """Return the stamp [ns of ROS time] of the set of SYNC number ``sync``.

        The set was sent at ``sync_time`` (monotonic) [s]; None for one older than the last
        stamped.
        """
        with self._lock:
            if sync <= self._last_sync:
                return None
            self._last_sync = sync
            self._measure()
            stamp = max(0, round(sync_time * 1e9) + self._offset)
            if self._last is not None and self._last - 1e9 * CLOCK_JUMP_BACK <= stamp \
                    <= self._last:
                stamp = self._last + 1
            self._last = stamp
            return stamp

    def _measure(self) -> None:
        """Re-measure the offset from a tight read; the first from the tightest of a few."""
        tries = FIRST_READ_TRIES if self._offset is None else 1
        best: tuple[float, int] | None = None
        for _ in range(tries):
            before = self._monotonic()
            ros = self._ros_now()
            after = self._monotonic()
            spread = after - before
            if best is None or spread < best[0]:
                best = (spread, ros - round((before + after) * 0.5e9))
            if spread <= TIGHT_READ:
                break
        if self._offset is None or best[0] <= TIGHT_READ:
            self._offset = best[1]
