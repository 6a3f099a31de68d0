"""Fixtures of the omniball_sim unit tests.

A python-can ``virtual`` bus in this process with a canopen Network on it, a drive's object
dictionary booted on it from a shipped EDS, and a guard that fails a test leaving a thread
running.
"""

from __future__ import annotations

import struct
import threading
import time
import uuid
from dataclasses import dataclass

import can
import canopen
import pytest
from canopen import objectdictionary

from omniball_common.cia301 import PRODUCER_HEARTBEAT_TIME
from omniball_sim.firmware.eds_files import eds_path, load_drive_dictionary
from omniball_sim.firmware.object_dictionary import DriveObjects

#: How long the threads a test started may take to end after it [s]: canopen's heartbeat
#: task ends within one period (100 ms in the shipped EDS).
THREAD_GRACE = 5.0


@dataclass
class VirtualBus:
    """A network for the code under test and the bus of the other end.

    The bus of the other end receives every frame the network sends (the virtual interface
    does not echo to the sender).
    """

    network: canopen.Network
    other_end: can.BusABC

    def sent(self) -> list[tuple[int, bytes]]:
        """(CAN id, data) of each frame sent since the last call, in order."""
        frames = []
        while (message := self.other_end.recv(0.0)) is not None:
            frames.append((message.arbitration_id, bytes(message.data)))
        return frames


@pytest.fixture
def bus():
    channel = f'omniball-sim-unit-{uuid.uuid4().hex[:8]}'
    own = can.Bus(interface='virtual', channel=channel)
    other_end = can.Bus(interface='virtual', channel=channel)
    yield VirtualBus(canopen.Network(own), other_end)
    own.shutdown()
    other_end.shutdown()


def nothing_live(index: int, subindex: int, od: objectdictionary.ODVariable) -> None:
    """Serve as read callback for tests without live objects: every value comes from the store."""
    return None


@pytest.fixture
def make_objects(bus):
    """Return a maker of the objects of drive 1 from a shipped EDS, booted.

    ``make_objects(eds='generic', read_live=nothing_live, nmt_state=None)``; every node made
    leaves the network after the test.

    canopen's node starts INITIALISING; with ``nmt_state`` it enters that state, its producer
    heartbeat 0x1017 set to 0 first so that no heartbeat task starts and the bus carries
    only what the code under test sends.
    """
    made = []

    def make(eds: str = 'generic', read_live=nothing_live,
             nmt_state: str | None = None) -> DriveObjects:
        objects = DriveObjects(1, load_drive_dictionary(eds_path(eds), 1), bus.network)
        objects.boot(keep_application=False, read_live=read_live)
        made.append(objects)
        if nmt_state is not None:
            objects.store(PRODUCER_HEARTBEAT_TIME, 0, struct.pack('<H', 0))
            objects.take_written()
            objects.node.nmt.state = nmt_state
        return objects

    yield make
    for objects in made:
        objects.shut_down()


@pytest.fixture(autouse=True)
def no_leftover_threads():
    """Fail a test that leaves a thread of its own running (a heartbeat task, a bus)."""
    before = set(threading.enumerate())
    yield
    deadline = time.monotonic() + THREAD_GRACE
    while True:
        left = [t for t in threading.enumerate() if t not in before and t.is_alive()]
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.01)
    assert not left, f'threads left running: {[t.name for t in left]}'
