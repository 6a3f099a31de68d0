"""The NMT vocabulary of CiA 301 §7.2.8.3.1.

Command specifiers, and the states by the names canopen gives them (``NmtBase.state``), shared
by every part of the emulated drive.
"""

from __future__ import annotations

NMT_START = 0x01
NMT_STOP = 0x02
NMT_ENTER_PRE_OPERATIONAL = 0x80
NMT_RESET_NODE = 0x81
NMT_RESET_COMMUNICATION = 0x82
NMT_COMMANDS = frozenset({NMT_START, NMT_STOP, NMT_ENTER_PRE_OPERATIONAL, NMT_RESET_NODE,
                          NMT_RESET_COMMUNICATION})

OPERATIONAL = 'OPERATIONAL'
PRE_OPERATIONAL = 'PRE-OPERATIONAL'
STOPPED = 'STOPPED'
#: What an emulated drive reports while unpowered (no canopen node exists then).
OFF = 'OFF'
