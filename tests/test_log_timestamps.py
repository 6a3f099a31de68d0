"""The method check pairs each frame of the driver's CAN log with its copy on the bus.

No bus and no ROS: the two sequences are built here, shaped like the check's run
(benchmarks/log_timestamps.py). Every 10 ms control cycle sends RPDO1 to two drives and an
empty SYNC; the setpoint alternates between two speeds every 20 ms, so the RPDO1 bytes
repeat every 40 ms and the SYNC's every cycle. Beside it the supervisor sends SDOs, each
with its own bytes. The driver stamps a frame once the bus has taken it and logs it then;
unless said otherwise, 30 µs later.
"""

from __future__ import annotations

import can
import pytest

from benchmarks.can_log import Frame
from benchmarks.log_timestamps import log_offsets

CYCLE = 0.010
CYCLES = 50
LAG = 30e-6
START = 1_700_000_000.0     # a wall-clock time, as both stamps are
SYNC, RPDO1, SDO = 0x80, (0x201, 0x202), 0x601


def near(seconds: float):
    """Equal to ``seconds`` within 1 µs: a float near START keeps a quarter of one."""
    return pytest.approx(seconds, abs=1e-6)


def bus() -> list[can.Message]:
    """Return the frames in bus order: RPDO1s and SYNC, then, 4 ms into the cycle, one SDO."""
    frames = []
    for cycle in range(CYCLES):
        start = START + cycle * CYCLE
        speed = bytes([0x0F, 0x00, 5 + cycle // 2 % 2, 0, 0, 0])
        frames += [can.Message(timestamp=start + 0.0001 * i, arbitration_id=cob_id, data=speed)
                   for i, cob_id in enumerate(RPDO1)]
        frames.append(can.Message(timestamp=start + 0.0002, arbitration_id=SYNC, data=b''))
        frames.append(can.Message(timestamp=start + 0.004, arbitration_id=SDO,
                                  data=bytes([0x40, cycle, 0x60, 0, 0, 0, 0, 0])))
    return frames


def log(frames: list[can.Message], stamps: list[float] | None = None) -> list[Frame]:
    """Log ``frames`` stamped ``LAG`` after their bus time, or at ``stamps``.

    In the order of the stamps, so a frame stamped late is logged after frames the bus
    carried later.
    """
    if stamps is None:
        stamps = [msg.timestamp + LAG for msg in frames]
    return sorted((Frame(stamp, msg.arbitration_id, bytes(msg.data), True, False, False)
                   for msg, stamp in zip(frames, stamps)), key=lambda frame: frame.timestamp)


def first(frames: list[can.Message], cob_id: int, cycle: int) -> int:
    """Return the index of the first frame of ``cob_id`` in ``cycle``."""
    return next(i for i, msg in enumerate(frames) if msg.arbitration_id == cob_id
                and msg.timestamp >= START + cycle * CYCLE)


def test_a_frame_logged_out_of_bus_order_leaves_the_other_frames_paired():
    # Cycle 3: the control thread sent SYNC and lost the CPU for 5 ms before stamping it;
    # meanwhile the supervisor sent and logged an SDO. An in-order match then took the
    # next cycle's SYNC for this one, and every frame after it for an identical one up to
    # 40 ms later ("p50 −40 ms" in a loaded test run).
    on_bus = bus()
    sync = first(on_bus, SYNC, 3)
    stamps = [msg.timestamp + LAG for msg in on_bus]
    stamps[sync] += 0.005
    offsets = log_offsets(log(on_bus, stamps), on_bus)
    assert len(offsets) == len(on_bus)
    assert max(offsets) == near(LAG + 0.005)
    assert sorted(offsets)[-2] == near(LAG) == min(offsets)


def test_a_stamp_later_than_the_next_identical_send_is_measured_as_late():
    # On a loaded machine the driver stamped a frame up to 28 ms after sending it, more than
    # the 10 ms between two SYNCs. The control thread was the one waiting, so its next cycle
    # went out just after the stamp: the SYNC nearest the stamp is that cycle's, not its own.
    delay = 0.028
    on_bus = bus()
    late = first(on_bus, SYNC, 5)
    stamp = on_bus[late].timestamp + LAG + delay
    shift = stamp + 0.0001 - (START + 6 * CYCLE)
    on_bus[late + 1:] = [can.Message(timestamp=msg.timestamp + shift, data=msg.data,
                                     arbitration_id=msg.arbitration_id)
                         for msg in on_bus[late + 1:]]
    stamps = [msg.timestamp + LAG for msg in on_bus]
    stamps[late] = stamp
    offsets = log_offsets(log(on_bus, stamps), on_bus)
    assert len(offsets) == len(on_bus)
    assert max(offsets) == near(LAG + delay)
    assert sorted(offsets)[-2] == near(LAG) == min(offsets)


@pytest.mark.parametrize('missing', ['from the bus', 'from the log'])
def test_a_frame_missing_on_one_side_is_left_out_and_the_rest_stay_paired(missing):
    # A frame without its counterpart must take no identical one sent earlier or later.
    on_bus = bus()
    logged = log(on_bus)
    gone = first(on_bus, RPDO1[0], 8)
    if missing == 'from the bus':
        del on_bus[gone]
    else:
        del logged[gone]
    offsets = log_offsets(logged, on_bus)
    assert len(offsets) == len(bus()) - 1
    assert min(offsets) == near(LAG) == max(offsets)
