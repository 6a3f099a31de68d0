"""The SDO server front of one emulated drive: which requests reach canopen's server.

A firmware's SDO server judges a request at once; canopen's :class:`~canopen.sdo.SdoServer`
judges a segmented download only at its last segment and raises on some requests. This front
serves nothing in NMT STOPPED (CiA 301: no SDO there), ignores and counts a frame that is
not 8 bytes long, aborts an unknown command specifier (0x05040001), aborts what
:meth:`~omniball_sim.firmware.sdo_rules.SdoRules.check_request` refuses with its code, and answers
a request canopen's server cannot serve (a segment with no transfer open) with a general
error abort (0x08000000) instead of letting the exception reach the bus reader.

Not thread-safe by itself, like the rest of the drive: its owner serialises every call.
"""

from __future__ import annotations

import logging
import struct
from typing import Callable

import canopen
from canopen.sdo import SdoAbortedError

from omniball_common import cia301
from omniball_sim.firmware.frame_faults import FrameFault, RejectedFrames
from omniball_sim.firmware.nmt_protocol import STOPPED
from omniball_sim.firmware.object_dictionary import DriveObjects

logger = logging.getLogger(__name__)

#: SDO client command specifiers this server understands (bits 5-7 of byte 0).
SDO_CLIENT_COMMANDS = frozenset({0x00, 0x20, 0x40, 0x60, 0x80, 0xA0, 0xC0})
COMMAND_SPECIFIER_MASK = 0xE0
SDO_FRAME_LENGTH = 8
#: Server command specifier of an abort transfer (CiA 301).
ABORT_TRANSFER = 0x80


def addressed_index(request: bytes) -> int:
    """Return the index in bytes 1-2 of an SDO frame (initiate requests and aborts)."""
    return int.from_bytes(request[1:3], 'little')


class SdoServer:
    """SDO requests to one drive, on COB-ID 0x600 + node id.

    :param objects: the drive's objects: its node's SDO server, the access rules.
    :param network: where answers and aborts go.
    :param rejected: where ignored frames are counted.
    :param before_serving: called with the index a request addresses just before canopen
        serves it.
    """

    def __init__(self, objects: DriveObjects, network: canopen.Network,
                 rejected: RejectedFrames, before_serving: Callable[[int], None]) -> None:
        self._objects = objects
        self._network = network
        self._rejected = rejected
        self._before_serving = before_serving
        self.rx_cob_id = cia301.SDO_RX_BASE + objects.node_id
        self._tx_cob_id = cia301.SDO_TX_BASE + objects.node_id

    def on_request(self, data: bytes) -> None:
        """Handle a frame on :attr:`rx_cob_id`.

        What it stores is left to act on
        (:meth:`~omniball_sim.firmware.object_dictionary.DriveObjects.take_written`).
        """
        objects = self._objects
        if objects.nmt_state == STOPPED:
            return
        if len(data) != SDO_FRAME_LENGTH:
            self._rejected[FrameFault.WRONG_LENGTH.value] += 1
            return
        if data[0] & COMMAND_SPECIFIER_MASK not in SDO_CLIENT_COMMANDS:
            self._rejected[FrameFault.INVALID_CONTENT.value] += 1
            self._send_abort(data, cia301.SDO_ABORT_UNKNOWN_COMMAND)
            return
        try:
            objects.rules.check_request(data)
        except SdoAbortedError as abort:
            self._send_abort(data, abort.code)
            return
        self._before_serving(addressed_index(data))
        try:
            objects.node.sdo.on_request(self.rx_cob_id, bytearray(data), 0.0)
        except Exception:  # noqa: BLE001 - a bad request must never stop the drive
            # canopen's server cannot answer a segment request without a transfer open.
            logger.debug('drive 0x%02X: SDO request %s refused', objects.node_id, data.hex())
            self._rejected[FrameFault.INVALID_CONTENT.value] += 1
            self._send_abort(data, cia301.SDO_ABORT_GENERAL_ERROR)

    def _send_abort(self, request: bytes, code: int) -> None:
        response = struct.pack('<BHBL', ABORT_TRANSFER, addressed_index(request), request[3],
                               code)
        self._network.send_message(self._tx_cob_id, response)
