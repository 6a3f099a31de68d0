"""Which received frames the driver expects, and why it ignores the others.

A master on the predefined connection set (CiA 301) receives from each drive only its EMCY,
TPDO1, TPDO2, SDO responses and heartbeat (or node guard response), each with a fixed
length; the TPDOs' lengths are those of the drive's mapping. Anything else (another id, a
wrong DLC, a remote request, an extended id) is ignored and counted by category.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Sequence

import can

from omniball_common import cia301
from omniball_driver.drive.capabilities import PdoLayout


class Problem(Enum):
    """Why a received frame is ignored."""

    UNKNOWN_ID = 'unknown id'
    WRONG_LENGTH = 'wrong length'
    REMOTE_FRAME = 'remote frame'
    EXTENDED_ID = 'extended id'


@dataclass(frozen=True)
class Rejection:
    problem: Problem
    detail: str


#: (name, COB-ID base, payload length) of the frames every drive sends to the master.
_DRIVE_FRAMES = (
    ('EMCY', cia301.EMCY_BASE, 8),
    ('SDO response', cia301.SDO_TX_BASE, 8),
    ('heartbeat', cia301.HEARTBEAT_BASE, 1),
)
#: Until a drive is configured, its TPDOs are taken to be the generic CiA 402 ones.
_DEFAULT_TPDO_SIZES = (('TPDO1', cia301.TPDO1_BASE, 6), ('TPDO2', cia301.TPDO2_BASE, 6))


class FrameCheck:
    """Checks received frames against the frames the configured drives send.

    :param node_ids: the drives on the bus.
    """

    def __init__(self, node_ids: Sequence[int]) -> None:
        self._expected: dict[int, tuple[str, int, int]] = {}
        for node_id in node_ids:
            for name, base, length in _DRIVE_FRAMES + _DEFAULT_TPDO_SIZES:
                self._expected[base + node_id] = (name, node_id, length)

    def expect(self, node_id: int, *tpdos: PdoLayout | None) -> None:
        """Expect the TPDOs a drive was configured to send; one left out (None) is not expected."""
        for name, base, _ in _DEFAULT_TPDO_SIZES:
            self._expected.pop(base + node_id, None)
        for layout in tpdos:
            if layout is not None:
                self._expected[layout.cob_id(node_id)] = (layout.name, node_id, layout.size)

    def rejection(self, msg: can.Message) -> Rejection | None:
        """Why ``msg`` (a received data or remote frame) is ignored, or None if expected."""
        if msg.is_extended_id:
            return Rejection(Problem.EXTENDED_ID, f'extended id 0x{msg.arbitration_id:08X}')
        expected = self._expected.get(msg.arbitration_id)
        if expected is None:
            return Rejection(Problem.UNKNOWN_ID, f'unknown id 0x{msg.arbitration_id:03X}')
        name, node_id, length = expected
        if msg.is_remote_frame:
            return Rejection(Problem.REMOTE_FRAME,
                             f'remote request for {name} of node 0x{node_id:02X}')
        if len(msg.data) != length:
            return Rejection(Problem.WRONG_LENGTH, f'{name} of node 0x{node_id:02X} with '
                             f'{len(msg.data)} bytes (expects {length})')
        return None
