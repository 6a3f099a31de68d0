"""The omniball_local CAN interface between two real processes (python-can only, no ROS)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
import uuid

import can
import pytest

from omniball_driver.bus.unix_socket_bus import channel_folder

#: Bound of every wait for a frame [s]; a frame that comes costs nothing of it.
TIMEOUT = 10.0
READY, QUIT = 0x700, 0x7FF

#: The other process: says it is there, then answers each frame with its identifier + 1
#: (same flags and data) until it gets QUIT.
ECHO = f"""
import can, sys
bus = can.Bus(interface='omniball_local', channel=sys.argv[1])
bus.send(can.Message(arbitration_id={READY}, is_extended_id=False))
while True:
    msg = bus.recv()
    if msg.arbitration_id == {QUIT}:
        break
    bus.send(can.Message(arbitration_id=msg.arbitration_id + 1, data=msg.data,
                         dlc=msg.dlc, is_extended_id=msg.is_extended_id,
                         is_remote_frame=msg.is_remote_frame))
bus.shutdown()
"""


@pytest.fixture
def channel():
    return f'test-{uuid.uuid4().hex[:8]}'


@pytest.fixture
def bus(channel):
    bus = can.Bus(interface='omniball_local', channel=channel)
    yield bus
    bus.shutdown()


@pytest.fixture
def echo(bus, channel):
    process = subprocess.Popen([sys.executable, '-c', ECHO, channel])
    try:
        assert _receive(bus, READY).arbitration_id == READY
        yield process
    finally:
        if process.poll() is None:
            process.kill()
        process.wait(timeout=TIMEOUT)


def _receive(bus: can.BusABC, can_id: int) -> can.Message:
    deadline = time.monotonic() + TIMEOUT
    while (left := deadline - time.monotonic()) > 0:
        msg = bus.recv(left)
        if msg is not None and msg.arbitration_id == can_id:
            return msg
    raise AssertionError(f'no frame 0x{can_id:X} within {TIMEOUT} s')


def test_frames_succeed_crossing_to_another_process_and_back_intact(bus, echo):
    sent = [can.Message(arbitration_id=0x181, data=bytes([1, 2, 3, 4, 5, 6]),
                        is_extended_id=False),
            can.Message(arbitration_id=0x1ABCDE0, data=bytes(range(8)), is_extended_id=True),
            can.Message(arbitration_id=0x701, is_remote_frame=True, dlc=1,
                        is_extended_id=False)]
    for msg in sent:
        before = time.time()
        bus.send(msg)
        answer = _receive(bus, msg.arbitration_id + 1)
        # Stamped when the echo sent it: after this send, before this read returned.
        assert before <= answer.timestamp <= time.time()
        assert (answer.is_extended_id, answer.is_remote_frame, answer.dlc) == \
            (msg.is_extended_id, msg.is_remote_frame, msg.dlc)
        assert bytes(answer.data) == (b'' if msg.is_remote_frame else bytes(msg.data))
    bus.send(can.Message(arbitration_id=QUIT, is_extended_id=False))
    assert echo.wait(timeout=TIMEOUT) == 0


def test_a_receiver_killed_fails_to_stay_on_the_channel(bus, echo, channel):
    echo.send_signal(signal.SIGKILL)
    echo.wait(timeout=TIMEOUT)
    folder = channel_folder(channel)
    assert len(list(folder.glob('*.sock'))) == 2       # its socket file outlived it
    bus.send(can.Message(arbitration_id=0x80, is_extended_id=False))
    assert list(folder.glob('*.sock')) == [bus.socket_path]


def test_a_receiver_that_stops_reading_fails_to_hold_up_the_sender(bus, echo):
    echo.send_signal(signal.SIGSTOP)
    try:
        # Far more than a datagram queue holds: the sender goes on, the stopped one loses them.
        for number in range(20000):
            bus.send(can.Message(arbitration_id=0x300, data=number.to_bytes(4, 'little'),
                                 is_extended_id=False))
        assert bus.dropped > 0
    finally:
        echo.send_signal(signal.SIGCONT)


def test_bad_channels_and_fd_frames_fail_with_the_reason(bus):
    with pytest.raises(can.CanInitializationError, match='letters, digits'):
        can.Bus(interface='omniball_local', channel='../elsewhere')
    with pytest.raises(can.CanOperationError, match='classic CAN frames only'):
        bus.send(can.Message(arbitration_id=0x100, data=bytes(12), is_fd=True))
