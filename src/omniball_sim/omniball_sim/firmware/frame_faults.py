"""Why an emulated drive ignored a received frame: the reasons it counts bad frames under.

Every part of the drive that takes frames (:mod:`omniball_sim.firmware.sdo_server`,
:mod:`omniball_sim.firmware.pdo_engine`, :mod:`omniball_sim.firmware.nmt_services`) and the robot
that routes them (:mod:`omniball_sim.robot.virtual_robot`) count into one :class:`RejectedFrames`
by these values; :mod:`omniball_sim.robot.malformed_frames` names the one each bad frame is counted
under.
"""

from __future__ import annotations

from collections import Counter
from enum import Enum


class FrameFault(Enum):
    """Why a received frame was ignored."""

    UNKNOWN_ID = 'unknown id'
    WRONG_LENGTH = 'wrong length'
    INVALID_CONTENT = 'invalid content'
    REMOTE_FRAME = 'remote frame'
    ERROR_FRAME = 'error frame'
    EXTENDED_ID = 'extended id'


#: Ignored frames by reason (:class:`FrameFault` values).
RejectedFrames = Counter[str]
