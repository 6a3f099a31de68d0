"""The NMT states of the emulated drive, by the names canopen gives them (``NmtBase.state``).

Shared by every part of the emulated drive; the command specifiers and the state codes a
heartbeat carries are CiA 301's (:mod:`omniball_common.cia301`).
"""

from __future__ import annotations

OPERATIONAL = 'OPERATIONAL'
PRE_OPERATIONAL = 'PRE-OPERATIONAL'
STOPPED = 'STOPPED'
#: What an emulated drive reports while unpowered (no canopen node exists then).
OFF = 'OFF'
