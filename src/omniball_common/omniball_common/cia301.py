"""CiA 301, CANopen's communication profile, as the numbers both sides of the bus use.

The master (omniball_driver) and the emulated drives (omniball_sim) take every object
index, COB-ID, NMT code and SDO abort code they share from here, so the two cannot
disagree on the protocol; :mod:`omniball_common.cia402` holds the drive profile. No ROS,
no CAN I/O here.
"""

from __future__ import annotations

# Objects of the communication profile (CiA 301 §7.5.2); DESIGN §4.
DEVICE_TYPE = 0x1000
ERROR_REGISTER = 0x1001
SYNC_COB_ID_OBJECT = 0x1005
GUARD_TIME = 0x100C
LIFE_TIME_FACTOR = 0x100D
CONSUMER_HEARTBEAT_TIME = 0x1016
PRODUCER_HEARTBEAT_TIME = 0x1017
IDENTITY = 0x1018
#: PDOs 1-4 of the predefined connection set: communication and mapping records.
RPDO_COMMUNICATION = (0x1400, 0x1401, 0x1402, 0x1403)
RPDO_MAPPING = (0x1600, 0x1601, 0x1602, 0x1603)
TPDO_COMMUNICATION = (0x1800, 0x1801, 0x1802, 0x1803)
TPDO_MAPPING = (0x1A00, 0x1A01, 0x1A02, 0x1A03)
#: Offset from a PDO's mapping record to its communication record (0x1600 → 0x1400).
MAPPING_TO_COMMUNICATION = RPDO_MAPPING[0] - RPDO_COMMUNICATION[0]

#: COB-ID bits of a PDO communication record (§7.5.2.35): not valid, no RTR, 29-bit id.
PDO_INVALID = 1 << 31
RTR_NOT_ALLOWED = 1 << 30
COB_ID_EXTENDED = 1 << 29
COB_ID_MASK = 0x7FF
#: A PDO carries at most 8 bytes, and maps at most 8 objects (one per byte).
MAX_PDO_BITS = 64
MAX_MAPPED_OBJECTS = 8
#: Transmission types: on every SYNC, and event-driven (asynchronous).
TRANSMISSION_EVERY_SYNC = 1
TRANSMISSION_ASYNCHRONOUS = 255
#: Highest synchronous transmission type (an RPDO of 0-240 takes effect at the next SYNC).
LAST_SYNCHRONOUS_TRANSMISSION = 240

# Predefined connection set: function codes, plus the node id where the name says BASE.
NMT_COB_ID = 0x000
SYNC_COB_ID = 0x080
EMCY_BASE = 0x080
TPDO1_BASE = 0x180
RPDO1_BASE = 0x200
TPDO2_BASE = 0x280
RPDO2_BASE = 0x300
SDO_TX_BASE = 0x580
SDO_RX_BASE = 0x600
HEARTBEAT_BASE = 0x700

#: NMT command specifiers (§7.2.8.3.1).
NMT_START = 0x01
NMT_STOP = 0x02
NMT_ENTER_PRE_OPERATIONAL = 0x80
NMT_RESET_NODE = 0x81
NMT_RESET_COMMUNICATION = 0x82
NMT_COMMANDS = frozenset({NMT_START, NMT_STOP, NMT_ENTER_PRE_OPERATIONAL, NMT_RESET_NODE,
                          NMT_RESET_COMMUNICATION})
#: NMT states as a heartbeat or a node guard response carries them (§7.2.8.3.2).
NMT_BOOT_UP = 0x00
NMT_STOPPED = 0x04
NMT_OPERATIONAL = 0x05
NMT_PRE_OPERATIONAL = 0x7F
#: A node guard response holds the state in bits 0-6 and a toggle bit in bit 7.
NMT_STATE_MASK = 0x7F
GUARD_TOGGLE_BIT = 0x80

#: SDO abort codes (Table 22) that either side sends or reads.
SDO_ABORT_UNKNOWN_COMMAND = 0x05040001
SDO_ABORT_WRITE_ONLY = 0x06010001
SDO_ABORT_READ_ONLY = 0x06010002
SDO_ABORT_NO_OBJECT = 0x06020000
SDO_ABORT_CANNOT_MAP = 0x06040041
SDO_ABORT_PDO_LENGTH = 0x06040042
SDO_ABORT_LENGTH_TOO_HIGH = 0x06070012
SDO_ABORT_LENGTH_TOO_LOW = 0x06070013
SDO_ABORT_NO_SUBINDEX = 0x06090011
SDO_ABORT_VALUE_RANGE = 0x06090030
SDO_ABORT_VALUE_TOO_HIGH = 0x06090031
SDO_ABORT_VALUE_TOO_LOW = 0x06090032
SDO_ABORT_GENERAL_ERROR = 0x08000000
SDO_ABORT_DEVICE_STATE = 0x08000022
#: "This drive does not have that object": the object, or the sub-index.
SDO_ABSENT_OBJECT_ABORTS = frozenset({SDO_ABORT_NO_OBJECT, SDO_ABORT_NO_SUBINDEX})


def pdo_records(receive: bool, number: int) -> tuple[int, int]:
    """Return the communication and mapping record indices of RPDO or TPDO ``number`` (1-4)."""
    return ((RPDO_COMMUNICATION if receive else TPDO_COMMUNICATION)[number - 1],
            (RPDO_MAPPING if receive else TPDO_MAPPING)[number - 1])
