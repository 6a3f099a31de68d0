"""Where a frame on the robot's bus goes: to the drives, or into the rejected count.

NMT and SYNC are broadcast and checked here; everything else goes to the drive that listens
to its id, which checks it, remote frames on 0x700 + node id (node guarding) included. Ids
no powered drive consumes, other remote frames and error frames are counted here, by
:class:`~omniball_sim.firmware.frame_faults.FrameFault` value.
"""

from __future__ import annotations

from collections import Counter
from typing import Mapping

import can

from omniball_common import cia301
from omniball_sim.firmware.emulated_drive import EmulatedDrive
from omniball_sim.firmware.frame_faults import FrameFault
from omniball_sim.firmware.pdo_engine import SYNC_MAX_LENGTH

NMT_FRAME_LENGTH = 2


def route_frame(msg: can.Message, drives: Mapping[int, EmulatedDrive],
                rejected: Counter[str], now: float) -> None:
    """Hand ``msg`` to the ``drives`` (by node id) it is for, or count it in ``rejected``."""
    if msg.is_error_frame:
        rejected[FrameFault.ERROR_FRAME.value] += 1
        return
    if msg.is_remote_frame:
        guarded = drives.get(msg.arbitration_id - cia301.HEARTBEAT_BASE)
        if guarded is None or msg.is_extended_id or \
                not guarded.on_guard_request(msg.dlc, now):
            rejected[FrameFault.REMOTE_FRAME.value] += 1
        return
    if msg.is_extended_id:
        rejected[FrameFault.EXTENDED_ID.value] += 1
        return
    can_id = msg.arbitration_id
    data = bytes(msg.data)
    if can_id == cia301.NMT_COB_ID:
        if len(data) != NMT_FRAME_LENGTH:
            rejected[FrameFault.WRONG_LENGTH.value] += 1
        elif data[0] not in cia301.NMT_COMMANDS:
            rejected[FrameFault.INVALID_CONTENT.value] += 1
        else:
            for drive in drives.values():
                drive.on_nmt(data[0], data[1])
        return
    # A SYNC longer than its counter byte is no SYNC: no drive may act on it.
    if len(data) > SYNC_MAX_LENGTH and \
            any(can_id == drive.sync_cob_id for drive in drives.values()):
        rejected[FrameFault.WRONG_LENGTH.value] += 1
        return
    consumed = False
    for drive in drives.values():
        if can_id in drive.listen_ids:
            consumed = True
            drive.on_frame(can_id, data, now)
    if not consumed:
        rejected[FrameFault.UNKNOWN_ID.value] += 1
