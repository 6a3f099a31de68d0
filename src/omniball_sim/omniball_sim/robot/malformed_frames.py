"""Catalogues of malformed CAN frames, for fault-injection tests of either side of the bus.

Each frame is something a robust CANopen node must ignore (and count) without changing
state: a wrong length for the COB-ID it uses, an id nobody uses, a remote or error frame,
an extended id on an 11-bit network, or garbage content. The ``expected`` reason of each
entry is the :class:`omniball_sim.firmware.frame_faults.FrameFault` value the emulated drives count
it under, which a master may or may not classify the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import can

from omniball_common import cia301
from omniball_sim.firmware.frame_faults import FrameFault

#: An 11-bit id no predefined-connection-set service uses (between LSS and heartbeat).
UNUSED_ID = 0x6AB


@dataclass(frozen=True)
class MalformedFrame:
    """A bad frame, what it imitates, and the reason the emulated drives count it under."""

    what: str
    message: can.Message
    expected: FrameFault


def _frame(can_id: int, data: bytes = b'', **flags: object) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False, **flags)


def frames_towards_drives(node_ids: tuple[int, ...]) -> list[MalformedFrame]:
    """Return what a broken master could send the drives: each must be ignored and counted once."""
    frames = [
        MalformedFrame('NMT with one byte', _frame(cia301.NMT_COB_ID, b'\x01'),
                       FrameFault.WRONG_LENGTH),
        MalformedFrame('NMT with an unknown command', _frame(cia301.NMT_COB_ID, b'\x07\x00'),
                       FrameFault.INVALID_CONTENT),
        MalformedFrame('SYNC with three bytes', _frame(cia301.SYNC_COB_ID, bytes(3)),
                       FrameFault.WRONG_LENGTH),
        MalformedFrame('unused id', _frame(UNUSED_ID, bytes(8)), FrameFault.UNKNOWN_ID),
        MalformedFrame('extended id', can.Message(arbitration_id=0x18FF0000 | node_ids[0],
                                                  data=bytes(8), is_extended_id=True),
                       FrameFault.EXTENDED_ID),
    ]
    for node_id in node_ids:
        frames += [
            MalformedFrame(f'RPDO1 of node {node_id} with 2 bytes',
                           _frame(cia301.RPDO1_BASE + node_id, b'\x0f\x00'),
                           FrameFault.WRONG_LENGTH),
            MalformedFrame(f'RPDO2 of node {node_id} with 8 bytes',
                           _frame(cia301.RPDO2_BASE + node_id, bytes(8)),
                           FrameFault.WRONG_LENGTH),
            MalformedFrame(f'SDO request to node {node_id} with 3 bytes',
                           _frame(cia301.SDO_RX_BASE + node_id, b'\x40\x00\x10'),
                           FrameFault.WRONG_LENGTH),
            MalformedFrame(f'SDO request to node {node_id} with a reserved command',
                           _frame(cia301.SDO_RX_BASE + node_id, b'\xe0' + bytes(7)),
                           FrameFault.INVALID_CONTENT),
            MalformedFrame(f'remote request for TPDO1 of node {node_id}',
                           _frame(cia301.TPDO1_BASE + node_id, is_remote_frame=True, dlc=6),
                           FrameFault.REMOTE_FRAME),
        ]
    return frames


def frames_towards_master(node_ids: tuple[int, ...]) -> list[MalformedFrame]:
    """Return what a broken drive (or a noisy bus) could send the master."""
    frames = [
        MalformedFrame('unused id', _frame(UNUSED_ID, bytes(8)), FrameFault.UNKNOWN_ID),
        MalformedFrame('extended id', can.Message(arbitration_id=0x18FF0000 | node_ids[0],
                                                  data=bytes(8), is_extended_id=True),
                       FrameFault.EXTENDED_ID),
        MalformedFrame('error frame', can.Message(is_error_frame=True), FrameFault.ERROR_FRAME),
    ]
    for node_id in node_ids:
        frames += [
            MalformedFrame(f'TPDO1 of node {node_id} with 3 bytes',
                           _frame(cia301.TPDO1_BASE + node_id, b'\x37\x06\x00'),
                           FrameFault.WRONG_LENGTH),
            MalformedFrame(f'TPDO2 of node {node_id} with 8 bytes',
                           _frame(cia301.TPDO2_BASE + node_id, bytes(8)),
                           FrameFault.WRONG_LENGTH),
            MalformedFrame(f'heartbeat of node {node_id} with no data',
                           _frame(cia301.HEARTBEAT_BASE + node_id),
                           FrameFault.WRONG_LENGTH),
            MalformedFrame(f'heartbeat of node {node_id} with 2 bytes',
                           _frame(cia301.HEARTBEAT_BASE + node_id, b'\x05\x05'),
                           FrameFault.WRONG_LENGTH),
            MalformedFrame(f'EMCY of node {node_id} with 3 bytes',
                           _frame(cia301.EMCY_BASE + node_id, b'\x10\x23\x01'),
                           FrameFault.WRONG_LENGTH),
            MalformedFrame(f'SDO response of node {node_id} with 4 bytes',
                           _frame(cia301.SDO_TX_BASE + node_id, b'\x43\x00\x10\x00'),
                           FrameFault.WRONG_LENGTH),
            MalformedFrame(f'remote frame on the heartbeat of node {node_id}',
                           _frame(cia301.HEARTBEAT_BASE + node_id, is_remote_frame=True,
                                  dlc=1),
                           FrameFault.REMOTE_FRAME),
        ]
    return frames
