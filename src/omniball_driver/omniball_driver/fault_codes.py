"""Decoding what a drive says went wrong: EMCY frames and SDO abort codes.

EMCY codes are described from the CiA 301 / 402 table in ``omniball_common.cia402``
(shared with the emulated drives); SDO abort codes from canopen's own table.
"""

from __future__ import annotations

from dataclasses import dataclass

from canopen.sdo.exceptions import SdoAbortedError

from omniball_common.cia402 import EMCY_HEARTBEAT, EMCY_RPDO_TIMEOUT, describe_emcy

MASTER_LOSS_CODES = frozenset({EMCY_HEARTBEAT, EMCY_RPDO_TIMEOUT})


@dataclass(frozen=True)
class EmcyReport:
    """One emergency message of one drive.

    :param node_id: the drive that sent it.
    :param code: the EMCY error code (0x0000: error reset).
    :param error_register: the drive's error register 0x1001 at the time.
    :param vendor_data: the five manufacturer-specific bytes.
    """

    node_id: int
    code: int
    error_register: int
    vendor_data: bytes

    @property
    def description(self) -> str:
        return describe_emcy(self.code)

    @property
    def is_master_loss(self) -> bool:
        """The drive stopped hearing the master (heartbeat or RPDO deadline)."""
        return self.code in MASTER_LOSS_CODES

    @property
    def is_error_reset(self) -> bool:
        """The drive reports that its errors are cleared (CiA 301: code 0x00xx)."""
        return self.code & 0xFF00 == 0

    def __str__(self) -> str:
        return (f'node 0x{self.node_id:02X}: EMCY 0x{self.code:04X} {self.description} '
                f'(error register 0x{self.error_register:02X})')


def describe_sdo_abort(code: int) -> str:
    """Text for an SDO abort code (CiA 301 Table 22)."""
    text = SdoAbortedError.CODES.get(code)
    return f'0x{code:08X} {text}' if text else f'0x{code:08X} (unknown abort code)'
