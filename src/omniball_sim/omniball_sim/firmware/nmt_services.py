"""NMT and the watch between master and drive.

Boot-up, the heartbeat producer 0x1017 and consumers 0x1016, node guarding and life guarding
0x100C / 0x100D.

canopen's :class:`~canopen.nmt.NmtSlave` keeps the NMT state and produces the heartbeat;
this module starts it as a boot does (the boot-up frame, then PRE-OPERATIONAL with the
heartbeat of 0x1017), keeps the threads of its heartbeat tasks so that they can be joined,
and adds what it lacks:

- heartbeat consumers, one per non-zero entry of 0x1016 (producer id, time [ms]): armed by
  the producer's first heartbeat, lost when none follows within the time;
- node guarding answers and life guarding (:mod:`omniball_sim.firmware.node_guarding`), only while
  the producer heartbeat 0x1017 is 0 or absent: CiA 301 makes the two exclusive.

A lost heartbeat and a life guard event both mean a lost master, reported as EMCY 0x8130;
it is cleared once neither watch still misses the master.

Not thread-safe by itself, like the rest of the drive: its owner serialises every call.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import Callable

import canopen
from canopen.nmt import NmtBase

from omniball_common import cia301
from omniball_common.cia402 import EMCY_HEARTBEAT
from omniball_sim.firmware.frame_faults import FrameFault, RejectedFrames
from omniball_sim.firmware.node_guarding import NodeGuarding
from omniball_sim.firmware.object_dictionary import DriveObjects

logger = logging.getLogger(__name__)

#: A guard request is a remote frame of DLC 1 (CiA 301); canopen's master sends DLC 0.
GUARD_REQUEST_MAX_DLC = 1
#: A heartbeat carries one byte, the producer's NMT state.
HEARTBEAT_LENGTH = 1
#: Objects whose write configures the heartbeat consumers or the guarding again.
CONFIGURATION_OBJECTS = frozenset({cia301.CONSUMER_HEARTBEAT_TIME,
                                   cia301.PRODUCER_HEARTBEAT_TIME, cia301.GUARD_TIME,
                                   cia301.LIFE_TIME_FACTOR})


@dataclass
class HeartbeatConsumer:
    """One entry of 0x1016: a producer this drive watches."""

    producer_id: int
    timeout: float
    last_seen: float | None = None
    timed_out: bool = False


class NmtServices:
    """NMT start-up, heartbeat and guarding of one drive.

    :param objects: the drive's objects: its node's NMT slave, 0x1016, 0x1017, 0x100C,
        0x100D.
    :param network: where guarding answers go.
    :param rejected: where ignored frames are counted.
    :param master_lost: called with EMCY 0x8130 when a watch misses the master.
    :param master_heard: called with EMCY 0x8130 when neither watch misses it any more.
    """

    def __init__(self, objects: DriveObjects, network: canopen.Network,
                 rejected: RejectedFrames, master_lost: Callable[[int], None],
                 master_heard: Callable[[int], None]) -> None:
        self._objects = objects
        self._network = network
        self._rejected = rejected
        self._master_lost = master_lost
        self._master_heard = master_heard
        self._guarding = NodeGuarding()
        self._consumers: dict[int, HeartbeatConsumer] = {}
        #: Heartbeat threads of stopped tasks; joined by :meth:`join_threads`.
        self._retired_threads: list[threading.Thread] = []

    @property
    def node_id(self) -> int:
        return self._objects.node_id

    # -- start-up and shut-down -----------------------------------------------------------
    def restart_guarding(self) -> None:
        """Boot-up and reset communication restart the toggle and disarm life guarding."""
        self._guarding = NodeGuarding()

    def announce_boot(self) -> None:
        """Boot: INITIALISING → boot-up frame → PRE-OPERATIONAL, with the heartbeat of 0x1017."""
        nmt = self._objects.node.nmt
        nmt.send_command(cia301.NMT_RESET_NODE)          # state 0: sends the boot-up frame
        if self._objects.has(cia301.PRODUCER_HEARTBEAT_TIME):
            nmt.send_command(cia301.NMT_ENTER_PRE_OPERATIONAL)  # starts the heartbeat
        else:
            # canopen's NmtSlave reads 0x1017 on this transition; a drive without it has
            # no heartbeat to start, so only the state changes.
            NmtBase.send_command(nmt, cia301.NMT_ENTER_PRE_OPERATIONAL)

    def change_state(self, command: int) -> None:
        """NMT start, stop or enter pre-operational (the resets are boots, the owner's).

        canopen's slave changes state and its heartbeat carries the new one.
        """
        self._objects.node.nmt.send_command(command)

    def stop_heartbeat(self) -> None:
        """Stop the heartbeat of the current node, if any (power lost, or a boot)."""
        node = self._objects.node
        if node is None:
            return
        self._retire_heartbeat(node)
        node.nmt.stop_heartbeat()

    def prepare_for_access(self, index: int) -> None:
        """Prepare for an SDO request for ``index`` that is about to be served.

        canopen replaces the heartbeat task on a write of 0x1017, so keep the thread of the
        current one.
        """
        if index == cia301.PRODUCER_HEARTBEAT_TIME:
            self._retire_heartbeat(self._objects.node)

    def join_threads(self) -> None:
        """Wait for the heartbeat threads of stopped tasks (each ends within one period)."""
        threads, self._retired_threads = self._retired_threads, []
        for thread in set(threads):
            thread.join()

    def _retire_heartbeat(self, node: canopen.LocalNode) -> None:
        alive = [thread for thread in self._retired_threads if thread.is_alive()]
        self._retired_threads = alive + _heartbeat_threads(node)

    # -- configuration --------------------------------------------------------------------
    def configure(self, fresh: bool = False) -> None:
        """Heartbeat consumers and guarding from the objects.

        Unless ``fresh``, a consumer whose producer and time are unchanged keeps watching.
        """
        objects = self._objects
        old_consumers = {} if fresh else self._consumers
        self._consumers = {}
        for subindex in range(1, objects.value_or(0, cia301.CONSUMER_HEARTBEAT_TIME) + 1):
            entry = objects.value(cia301.CONSUMER_HEARTBEAT_TIME, subindex)
            producer, time_ms = (entry >> 16) & 0x7F, entry & 0xFFFF
            if producer and time_ms:
                consumer = HeartbeatConsumer(producer, time_ms / 1000.0)
                old_consumer = old_consumers.get(producer)
                if old_consumer is not None and old_consumer.timeout == consumer.timeout:
                    consumer = old_consumer
                self._consumers[producer] = consumer
        # Guarding and the heartbeat exclude each other (CiA 301): no life guarding while
        # 0x1017 is set.
        life_time_factor = 0 if self._produces_heartbeat() else \
            objects.value_or(0, cia301.LIFE_TIME_FACTOR)
        self._guarding.configure(objects.value_or(0, cia301.GUARD_TIME), life_time_factor)

    @property
    def heartbeat_ids(self) -> frozenset[int]:
        """CAN ids of the heartbeats this drive consumes."""
        return frozenset(cia301.HEARTBEAT_BASE + producer for producer in self._consumers)

    def consumes(self, can_id: int) -> bool:
        """Whether ``can_id`` is the heartbeat of a producer this drive watches."""
        return can_id - cia301.HEARTBEAT_BASE in self._consumers

    def _produces_heartbeat(self) -> bool:
        return self._objects.value_or(0, cia301.PRODUCER_HEARTBEAT_TIME) != 0

    # -- frames ---------------------------------------------------------------------------
    def on_heartbeat(self, can_id: int, data: bytes, now: float) -> None:
        """Handle a frame on one of :attr:`heartbeat_ids`."""
        if len(data) != HEARTBEAT_LENGTH:
            self._rejected[FrameFault.WRONG_LENGTH.value] += 1
            return
        consumer = self._consumers[can_id - cia301.HEARTBEAT_BASE]
        consumer.last_seen = now
        if consumer.timed_out:
            consumer.timed_out = False
            self._master_watch_recovered()

    def on_guard_request(self, dlc: int, now: float) -> None:
        """Handle a remote frame on 0x700 + node id.

        Answer it (node guarding) unless the drive produces a heartbeat, which CiA 301 makes
        exclusive of guarding.
        """
        if dlc > GUARD_REQUEST_MAX_DLC:
            self._rejected[FrameFault.WRONG_LENGTH.value] += 1
            return
        if self._produces_heartbeat():
            return
        was_lost = self._guarding.lost
        response = self._guarding.answer(self._objects.nmt_state, now)
        self._network.send_message(cia301.HEARTBEAT_BASE + self.node_id, bytes([response]))
        if was_lost:
            logger.info('drive 0x%02X: guarded again', self.node_id)
            self._master_watch_recovered()

    # -- time -----------------------------------------------------------------------------
    def service(self, now: float) -> None:
        """Judge the heartbeat consumers and the life guarding at ``now``."""
        for consumer in self._consumers.values():
            if consumer.last_seen is not None and not consumer.timed_out and \
                    now - consumer.last_seen > consumer.timeout:
                consumer.timed_out = True
                logger.warning('drive 0x%02X: heartbeat of node 0x%02X lost', self.node_id,
                               consumer.producer_id)
                self._master_lost(EMCY_HEARTBEAT)
        if self._guarding.check(now):
            logger.warning('drive 0x%02X: no guard request for %.0f ms (life guard event)',
                           self.node_id, self._guarding.life_time * 1000.0)
            self._master_lost(EMCY_HEARTBEAT)

    def skip_unobserved(self, seconds: float, now: float) -> None:
        """Skip ``seconds`` up to ``now`` in which the drive did not run.

        That time does not count towards the heartbeat consumers and the life guarding.
        """
        for consumer in self._consumers.values():
            if consumer.last_seen is not None:
                consumer.last_seen = min(now, consumer.last_seen + seconds)
        self._guarding.skip_unobserved(seconds, now)

    def _master_watch_recovered(self) -> None:
        """Handle a heartbeat consumer or the life guarding hearing the master again.

        EMCY 0x8130 is cleared once neither is still missing it (both report that one code).
        """
        if self._guarding.lost or any(consumer.timed_out
                                      for consumer in self._consumers.values()):
            return
        self._master_heard(EMCY_HEARTBEAT)


def _heartbeat_threads(node: canopen.LocalNode) -> list[threading.Thread]:
    """Return the python-can thread behind canopen's heartbeat task, so that it can be joined.

    canopen keeps the task private (NmtSlave._send_task → PeriodicMessageTask._task); with
    the virtual and most other interfaces python-can runs it on a thread that exits within
    one heartbeat period after stop().
    """
    task = getattr(node.nmt, '_send_task', None)
    thread = getattr(getattr(task, '_task', None), 'thread', None)
    return [thread] if isinstance(thread, threading.Thread) else []
