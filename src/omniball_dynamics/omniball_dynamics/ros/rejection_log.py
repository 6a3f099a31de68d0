"""The messages dynamics_node refused: counted by source and reason, each kind named in a WARN.

A flood of bad messages is counted in full (/diagnostics lists the counts), while the log
names each kind of fault at most once a second, quoting a bounded part of the message, so
that a hostile sender can neither hide a fault nor fill the log.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from typing import Callable

from builtin_interfaces.msg import Time as TimeMsg
from rclpy.impl.rcutils_logger import RcutilsLogger
from sensor_msgs.msg import JointState

from omniball_common.joint_message import JOINT_NAMES, QUOTE_LIMIT, JointMessageFault, cut, quote
from omniball_dynamics.ros.dynamics_diagnostics import BAD_STAMP, MALFORMED
from omniball_dynamics.ros.dynamics_messages import stamp_nanoseconds
from omniball_dynamics.sample_checks import (FUTURE_STAMP_TOLERANCE_NS, NANOSECONDS,
                                             STAMP_REANCHOR_TIMEOUT_NS, SampleRejection)

#: At most one WARN per source and reason in this time [s]: a flood of bad messages is
#: counted in full, and each kind of fault is still named.
REJECTION_WARN_INTERVAL = 1.0
#: The inputs refused messages are counted for.
SOURCES = ('joint_states', 'imu', 'roller_setpoints', 'set_pose')


class RejectionLog:
    """Counts of the refused messages by source and reason, and the WARNs that name them.

    :param logger: the node's logger.
    :param window: returns the counters of the current diagnostics period, which the node
        replaces each period: a refusal counts there too.
    """

    def __init__(self, logger: RcutilsLogger, window: Callable[[], dict[str, float]]) -> None:
        self._logger = logger
        self._window = window
        #: Refused messages so far, by source (:data:`SOURCES`) and reason.
        self.counts: dict[str, Counter[str]] = {source: Counter() for source in SOURCES}
        self._warned_at: dict[tuple[str, str, str], float] = {}

    def stamp(self, source: str, stamp: TimeMsg, now_ns: int) -> int | None:
        """Return a message's stamp [ns], an unset (zero) one meaning now.

        None (refused, counted) for one that is no time.
        """
        nanoseconds = stamp_nanoseconds(stamp)
        if nanoseconds is None:
            self.refuse(source, BAD_STAMP, f'stamp sec={stamp.sec}, nanosec={stamp.nanosec} '
                        'is no time (sec ≥ 0 and nanosec < 10⁹ needed)')
            return None
        return nanoseconds or now_ns

    def refuse(self, source: str, reason: str, detail: str, variant: str = '') -> None:
        """Count a refused message of ``source`` by ``reason`` and name it in a WARN.

        The WARN comes at most one a second for each ``reason`` and ``variant`` (a kind of
        malformed message).
        """
        self.counts[source][reason] += 1
        self._window()['setpoint rejections' if source == 'roller_setpoints'
                       else 'odometry rejections'] += 1
        now = time.monotonic()
        key = (source, reason, variant)
        if now - self._warned_at.get(key, -math.inf) >= REJECTION_WARN_INTERVAL:
            self._warned_at[key] = now
            what = source if source == 'set_pose' else f'{source} sample'
            self._logger.warn(f'{what} rejected ({reason}): '
                              f'{cut(detail, 2 * QUOTE_LIMIT)} '
                              f'({self.counts[source][reason]} so far)')

    def refuse_joint_message(self, source: str, fault: JointMessageFault, msg: JointState,
                             field: str) -> None:
        """Refuse a joint message that breaks joint_message's rule, quoting its ``field``."""
        self.refuse(source, MALFORMED if fault.malformed else SampleRejection.NON_FINITE.value,
                    f'{fault.value}: names {quote(msg.name, QUOTE_LIMIT // 2)}, {field} '
                    f'{quote(getattr(msg, field), QUOTE_LIMIT // 2)}; needs '
                    f'{", ".join(JOINT_NAMES)}', fault.value)

    def refuse_sample(self, source: str, reason: SampleRejection, stamp_ns: int,
                      now_ns: int, detail: str) -> None:
        """Report a sample the odometry or the feedforward refused; an ERROR if it re-anchored."""
        lead = (stamp_ns - now_ns) * NANOSECONDS
        if reason is SampleRejection.REANCHORED:
            self.counts[source][reason.value] += 1
            self._window()['setpoints reanchored' if source == 'roller_setpoints'
                           else 'odometry reanchored'] += 1
            self._logger.error(
                f'{source}: every sample refused for its stamp for '
                f'{STAMP_REANCHOR_TIMEOUT_NS * NANOSECONDS:g} s; taking the stream again from '
                f'this one, stamped {lead:+.3f} s from this node\'s clock, without moving '
                'across the gap: check the clocks of its sender and of this node')
            return
        if reason is SampleRejection.FUTURE_STAMP:
            detail = (f'stamped {lead:.3f} s ahead of this node\'s clock (more than '
                      f'{FUTURE_STAMP_TOLERANCE_NS * NANOSECONDS:g} s)')
        self.refuse(source, reason.value, detail)
