"""driver_node's intake of roller_setpoints and the feedforward: checked, then commanded.

The feedforward is two topics of dynamics_node's, both stamped with their setpoint's stamp:
``feedforward_torque`` (the torque of the line to that setpoint) and
``feedforward_hold_torque`` (the torque that holds its speed), of which the controller makes
the torque of the line each SYNC really takes
(:mod:`~omniball_driver.controller.line_torques`). Without the second, the newest line
torque goes out, as it did before.

Each JointState message is taken by the one rule of every node
(:func:`~omniball_common.joint_message.joint_values`); what it refuses, and a speed no node
could have been allowed, commands zero and is counted for /diagnostics.
"""

from __future__ import annotations

import math
import time
from enum import Enum

from sensor_msgs.msg import JointState

from omniball_common.joint_message import JOINT_NAMES, JointMessageFault, joint_values, quote
from omniball_driver.controller.speed_limit import REFUSED_ABOVE
from omniball_dynamics.ros.dynamics_messages import stamp_nanoseconds

#: A refused setpoint or torque is logged at most once in this long per topic and reason
#: (each one is counted in /diagnostics) [s].
REFUSAL_LOG_PERIOD = 1.0


class Rejected(Enum):
    """Why a setpoint or torque message is refused (each counted in /diagnostics).

    A refused setpoint zeroes the velocity and torque commands, and no torque offset goes
    out until a setpoint is accepted again; a refused (line or hold) torque zeroes the
    torque offsets only (a bad feedforward need not stop the robot). MALFORMED is any shape
    that :func:`~omniball_common.joint_message.joint_values` refuses (the log line names
    it).
    """

    NON_FINITE = 'non-finite'
    TOO_FAST = 'beyond any max_roller_speed'
    MALFORMED = 'malformed'


class SetpointIntake:
    """The subscription callbacks of driver_node's setpoints and torques.

    Mixed into :class:`~omniball_driver.ros.driver_node.DriverEndpoints`, whose
    ``setup_driver`` declares what these read and count: the parameters and units, the
    controller, whether setpoints are taken, the refusal and clamp counters, the speed limit.
    """

    def _refuse(self, topic: str, reason: Rejected, detail: str, msg: JointState,
                values) -> None:
        self._rejected[(topic, reason)] += 1
        now = time.monotonic()
        if now - self._refusal_logged.get((topic, reason), -math.inf) >= REFUSAL_LOG_PERIOD:
            self._refusal_logged[(topic, reason)] = now
            self.get_logger().warn(
                f'{topic} refused ({reason.value}{detail}): names {quote(msg.name)}, values '
                f'{quote(values)}; commanding zero')
        if topic == 'setpoints':
            self.controller.refuse_setpoints()
        else:
            self.controller.set_torque_offsets([0.0] * len(JOINT_NAMES))

    def _take(self, topic: str, msg: JointState, values) -> tuple[float, ...] | None:
        """Return the message's values in joint order, or None after refusing it.

        Refusing follows the one rule of every node: both joints, each once, exact names,
        finite values.
        """
        taken = joint_values(msg.name, values, JOINT_NAMES)
        if isinstance(taken, JointMessageFault):
            reason = Rejected.MALFORMED if taken.malformed else Rejected.NON_FINITE
            detail = f': {taken.value}' if taken.malformed else ''
            self._refuse(topic, reason, detail, msg, values)
            return None
        return taken

    def _on_setpoints(self, msg: JointState) -> None:
        if not self.taking_setpoints or self._closed:
            return
        speeds = self._take('setpoints', msg, msg.velocity)
        if speeds is None:
            return
        # Above this node's max_roller_speed, both rollers are scaled down together (the
        # direction kept); only a speed no node could have been allowed is refused.
        limit = self._params['max_roller_speed']
        limited = self._speed_limit.apply(speeds, limit)
        if limited is None:
            self._refuse('setpoints', Rejected.TOO_FAST, f' {REFUSED_ABOVE:g} rad/s', msg,
                         msg.velocity)
            return
        if limited.announce:
            self.get_logger().warn(limited.message(speeds, limit))
        self.controller.set_velocity_setpoints(list(limited.speeds),
                                               stamp=stamp_of(msg))

    def _on_torques(self, msg: JointState) -> None:
        if not self.taking_setpoints or self._closed:
            return
        torques = self._take('torques', msg, msg.effort)
        if torques is None:
            return
        limit = self._units.max_roller_torque()
        if any(abs(torque) > limit for torque in torques):
            # Clamped in the conversion: a feedforward beyond the drives' peak is a model
            # error, not a reason to stop; said once (a hard acceleration can reach it each
            # time, and a WARN per ramp would bury the others), counted each time.
            self._torque_clamped += 1
            if self._torque_clamped == 1:
                self.get_logger().warn(
                    f'feedforward torque {quote(list(torques))} N·m beyond the drives\' '
                    f'peak {limit:.3g} N·m: clamped (a model or parameter error; said once, '
                    'each one counted in /diagnostics as torques clamped)')
        self.controller.set_torque_offsets(list(torques), stamp=stamp_of(msg))

    def _on_hold_torques(self, msg: JointState) -> None:
        if not self.taking_setpoints or self._closed:
            return
        torques = self._take('hold torques', msg, msg.effort)
        if torques is not None:
            self.controller.set_hold_torques(list(torques), stamp_of(msg))


def stamp_of(msg: JointState) -> int | None:
    """Return the message's stamp [ns], the name of its setpoint.

    None if it has none (zero), or one no clock gives: dynamics_node refuses that setpoint,
    so no feedforward comes for it.
    """
    return stamp_nanoseconds(msg.header.stamp) or None
