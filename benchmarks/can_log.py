"""The driver's CAN log (``can_log_file``, candump ``.log`` format) as frames to analyse.

The driver logs every frame it sends from the one path all of them take
(``ObservedNetwork.send_message``), stamped with the wall clock right after the bus took
it, and every frame it receives with the bus's own timestamp. On the virtual bus a frame
is on the bus the moment ``send`` returns (it is queued to every other bus at once), so a
transmitted frame's logged time is its bus time; :mod:`benchmarks.log_timestamps`
measures how far the two are apart.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import can

from omniball_common import cia301
from omniball_driver.bus.statistics import frame_bits

_RPDO1 = struct.Struct('<Hi')   # controlword, target velocity 0x60FF (DESIGN §4)


@dataclass(frozen=True)
class Frame:
    timestamp: float
    can_id: int
    data: bytes
    transmitted: bool
    extended: bool
    remote: bool

    @property
    def bits(self) -> int:
        """Worst-case length on the wire, bit stuffing included."""
        return frame_bits(0 if self.remote else len(self.data), self.extended)


@dataclass(frozen=True)
class Rpdo1:
    """One RPDO1 the driver sent.

    ``cyclic`` when it is the control cycle's (followed by that cycle's SYNC), not one sent at
    once for a new setpoint.
    """

    timestamp: float
    controlword: int
    target_velocity: int
    cyclic: bool


def read_frames(path: Path) -> list[Frame]:
    """Every frame of the log, in the order it was written."""
    frames = []
    with can.LogReader(str(path)) as reader:
        for msg in reader:
            if msg.is_error_frame:
                continue
            frames.append(Frame(msg.timestamp, msg.arbitration_id, bytes(msg.data),
                                not msg.is_rx, msg.is_extended_id, msg.is_remote_frame))
    return frames


def sync_times(frames: list[Frame]) -> list[float]:
    """Return the times of the SYNC frames the driver sent."""
    return [f.timestamp for f in frames if f.transmitted and f.can_id == cia301.SYNC_COB_ID]


def rpdo1_frames(frames: list[Frame], node_id: int) -> list[Rpdo1]:
    """Return the RPDO1 frames sent to ``node_id``, each marked cyclic or immediate.

    The control thread is the only sender of PDOs and SYNC; in its cycle it sends RPDO1
    (and RPDO2) to every drive and then SYNC, so the last RPDO1 before each SYNC is that
    cycle's; every other RPDO1 went out at once for a new setpoint.
    """
    cob_id = cia301.RPDO1_BASE + node_id
    found: list[list] = []
    last_since_sync: int | None = None
    for frame in frames:
        if not frame.transmitted:
            continue
        if frame.can_id == cob_id and len(frame.data) == _RPDO1.size:
            controlword, target = _RPDO1.unpack(frame.data)
            found.append([frame.timestamp, controlword, target, False])
            last_since_sync = len(found) - 1
        elif frame.can_id == cia301.SYNC_COB_ID and last_since_sync is not None:
            found[last_since_sync][3] = True
            last_since_sync = None
    return [Rpdo1(*entry) for entry in found]


def bus_load_percent(frames: list[Frame], start: float, end: float, bitrate: int) -> float:
    """Bits of every frame (both directions) in [start, end) as % of the bit rate."""
    bits = sum(f.bits for f in frames if start <= f.timestamp < end)
    return 100.0 * bits / (bitrate * (end - start))
