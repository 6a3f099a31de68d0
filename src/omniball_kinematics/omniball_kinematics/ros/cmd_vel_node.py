"""cmd_vel_node: Twist or TwistStamped on cmd_vel → limited roller speed setpoints.

Subscribes ``cmd_vel``; publishes ``roller_setpoints`` (sensor_msgs/JointState, velocity in
rad/s at each roller) on every accepted command (at most one per
:data:`SETPOINT_INHIBIT_TIME`), at ``publish_rate`` while no command came for
:data:`TICK_HOLD_OFF` periods of it, and /diagnostics once a second. A tick between
commands would send the same speeds again at a moment of its own: the drives, which
interpolate from one SYNC's target to the next, and the feedforward, which takes the
acceleration from successive setpoints, would see a pause in a steady ramp.
All names are relative, so ``__ns`` and remapping apply.

The watchdog stops the rollers when no command arrives for ``cmd_vel_timeout``, and tells a
lost stream from one that ended. A *stream* is the run of commands each of which came
within ``cmd_vel_timeout`` of the one before; it is *lost* when it had been arriving for at
least ``cmd_vel_timeout`` (first to last command) and then fell silent while moving: a
sender that had kept the rollers going for that long and stopped without a zero has
failed or been cut off, a WARN. A stream shorter than that (a single command, as
``ros2 topic pub --once`` or one key press of teleop_twist_keyboard sends; a short burst)
*ended*: the stop it gets is what it asked for, an INFO. A stream that ends with a zero
command needs no stop, and is not logged.

How run-time changes that would weaken a stop are handled, parameter by parameter, is in
:mod:`omniball_kinematics.ros.cmd_vel_parameters`.
"""

from __future__ import annotations

import math
import time

from geometry_msgs.msg import Twist, TwistStamped
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

from omniball_common.joint_message import JOINT_NAMES, quote
from omniball_common.ros import diagnostics
from omniball_common.ros.intra_process import IntraProcessPublisher
from omniball_common.ros.parameters import DeclaredParameters
from omniball_common.ros.process import SHUTDOWN_ACK_TIMEOUT, run_nodes
from omniball_kinematics.command_limiter import (CommandLimiter, CommandLimits, RejectReason,
                                                 check_command)
from omniball_kinematics.roller_kinematics import RollerKinematics
from omniball_kinematics.ros.cmd_vel_messages import (FIXED_TYPES, MESSAGE_CLASSES, TWIST_TYPE,
                                                      stamp_refusal)
from omniball_kinematics.ros.cmd_vel_parameters import CMD_VEL_PARAMETERS, cross_check

#: |angular.z| below this is numerical noise from a planner, not a request to turn.
YAW_RATE_DEADBAND = 1e-6
#: A command this soon [s] after the last command that made a setpoint goes out with the
#: next tick or command: a sender faster than 200 Hz (a 1 kHz teleop) would otherwise drive
#: the whole chain (feedforward, driver, CAN) at its rate, and in one process starve the
#: control loop. A tick in between does not count, so a planner's command (10-50 Hz) always
#: goes out at once, whenever it arrives.
SETPOINT_INHIBIT_TIME = 0.005
#: A tick sends a setpoint only after this many of its periods without a command's: a
#: stream at publish_rate, whose commands come a period apart give or take their jitter,
#: gets none in between.
TICK_HOLD_OFF = 1.5


class CmdVelNode(Node):
    """Inverse kinematics, limits and watchdog between cmd_vel and the roller setpoints."""

    def __init__(self, **kwargs) -> None:
        super().__init__('cmd_vel_node', **kwargs)
        self._params = DeclaredParameters(self, CMD_VEL_PARAMETERS, cross_check,
                                          on_change=self._reconfigure)
        self._limiter = CommandLimiter(*self._geometry_and_limits())
        self._target = (0.0, 0.0, 0.0)
        now = time.monotonic()
        self._last_command_time = now
        self._last_step_time = now
        self._last_command_step = now - SETPOINT_INHIBIT_TIME
        self._timed_out = True
        #: When the current stream's first command came, and how many it has had.
        self._stream_start = now
        self._stream_commands = 0
        self._counts = {reason: 0 for reason in RejectReason}
        self._accepted = 0
        self._saturated = 0
        self._timeouts = 0
        self._ended = 0
        self._yaw_ignored = 0
        #: Publishers warned about for zero-stamped commands, by endpoint GID.
        self._unstamped: dict[bytes, str] = {}
        #: Publishers on the topic of a type this node does not take, by endpoint GID: each
        #: is warned about once, while it is there.
        self._ignored_publishers: set[bytes] = set()
        self._report = {'accepted': 0, 'time': now, 'events': set()}
        self._output = (0.0, 0.0)

        self._setpoint_publisher = IntraProcessPublisher(
            self, JointState, 'roller_setpoints', QoSProfile(depth=10),
            self._params['use_intra_process_comms'])
        self._diagnostics = diagnostics.DiagnosticsPublisher(self)
        self._subscription = None
        self._subscribed_type = ''
        self._topic = self.resolve_topic_name('cmd_vel')
        self._follow_type()
        self._type_timer = self.create_timer(0.5, self._follow_type)
        self._publish_timer = self.create_timer(1.0 / self._params['publish_rate'], self._on_tick)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(
            f'listening on {self._topic} ({self._params["cmd_vel_type"]}), publishing '
            f'{self.resolve_topic_name("roller_setpoints")} at {self._params["publish_rate"]} Hz')
        if self._params['cmd_vel_timeout'] == 0.0:
            self._warn_watchdog_off()

    # -- configuration -------------------------------------------------------------------
    def _geometry_and_limits(self) -> tuple[RollerKinematics, CommandLimits]:
        p = self._params
        return (RollerKinematics(p['roller_radius'], p['roller_angle']),
                CommandLimits(p['max_linear_speed'], p['max_linear_accel'],
                              p['max_roller_speed'], p['max_yaw_rate'], p['max_yaw_accel']))

    def _reconfigure(self, changed: set[str]) -> None:
        self._limiter.set_limits(*self._geometry_and_limits())
        if 'yaw_joint' in changed:
            # Another joint (or none) takes angular.z: it starts from rest, not from the
            # rate the previous one had.
            self._limiter.reset_yaw()
        if 'cmd_vel_timeout' in changed and self._params['cmd_vel_timeout'] == 0.0:
            self._warn_watchdog_off()
        if 'publish_rate' in changed:
            self.destroy_timer(self._publish_timer)
            self._publish_timer = self.create_timer(1.0 / self._params['publish_rate'],
                                                    self._on_tick)
        if 'cmd_vel_type' in changed:
            self._follow_type()

    def _wanted_type(self) -> str:
        """Return the message type to subscribe with.

        Fixed by parameter, or that of the publishers.
        """
        choice = self._params['cmd_vel_type']
        if choice in FIXED_TYPES:
            return FIXED_TYPES[choice]
        published = {info.topic_type for info in self.get_publishers_info_by_topic(self._topic)}
        published &= set(MESSAGE_CLASSES)
        if self._subscribed_type in published or not published:
            return self._subscribed_type or TWIST_TYPE
        return sorted(published)[0]

    def _follow_type(self) -> None:
        wanted = self._wanted_type()
        if wanted != self._subscribed_type:
            self._subscribe(wanted)
        self._warn_ignored_publishers()

    def _warn_ignored_publishers(self) -> None:
        """One WARN for each new publisher on the topic whose type this node does not take.

        One topic has one subscription here, of one type, and DDS silently matches none of the
        other type's messages to it.
        """
        ignored = {bytes(info.endpoint_gid): (f'{info.node_namespace.rstrip("/")}/'
                                              f'{info.node_name}', info.topic_type)
                   for info in self.get_publishers_info_by_topic(self._topic)
                   if info.topic_type != self._subscribed_type}
        new = {gid: who for gid, who in ignored.items() if gid not in self._ignored_publishers}
        self._ignored_publishers = set(ignored)
        if not new:
            return
        self._report['events'].add('publisher of another type ignored')
        choice = self._params['cmd_vel_type']
        if choice in FIXED_TYPES:
            why = f'cmd_vel_type is {choice}'
        else:
            why = (f'cmd_vel_type auto follows one type, and {self._subscribed_type} was on '
                   'the topic first; set cmd_vel_type to choose')
        for topic_type in sorted({topic_type for _, topic_type in new.values()}):
            names = sorted(name for name, kind in new.values() if kind == topic_type)
            self.get_logger().warn(
                f'{topic_type} on {self._topic} from {quote(names)} is ignored: '
                f'this node takes {self._subscribed_type} there ({why})')

    def _subscribe(self, wanted: str) -> None:
        if self._subscription is not None:
            self.destroy_subscription(self._subscription)
        callback = self._on_twist if wanted == TWIST_TYPE else self._on_twist_stamped
        self._subscription = self.create_subscription(MESSAGE_CLASSES[wanted], 'cmd_vel',
                                                      callback, QoSProfile(depth=10))
        if self._subscribed_type:
            self.get_logger().info(f'{self._topic}: now subscribed as {wanted}')
        self._subscribed_type = wanted

    # -- commands ------------------------------------------------------------------------
    def _on_twist(self, msg: Twist) -> None:
        self._command(msg.linear.x, msg.linear.y, msg.angular.z)

    def _on_twist_stamped(self, msg: TwistStamped) -> None:
        sec, nanosec = msg.header.stamp.sec, msg.header.stamp.nanosec
        refusal = stamp_refusal(sec, nanosec, self.get_clock().now().nanoseconds,
                                self._params['cmd_vel_timeout'])
        if refusal is not None:
            self._reject(*refusal)
            return
        if sec == 0 and nanosec == 0:
            self._warn_unstamped()
        twist = msg.twist
        self._command(twist.linear.x, twist.linear.y, twist.angular.z)

    def _warn_unstamped(self) -> None:
        """Warn, once per publisher, that a zero stamp is taken as now.

        A zero stamp (``ros2 topic pub`` without ``header: auto``) is taken as now, as
        diff_drive_controller does; one WARN per publisher. rclpy does not say which
        publisher sent a message, so each publisher on the topic is warned about once, when
        a zero-stamped command arrives while it is there.
        """
        publishers = {bytes(info.endpoint_gid): f'{info.node_namespace.rstrip("/")}/'
                      f'{info.node_name}' for info in
                      self.get_publishers_info_by_topic(self._subscription.topic_name)}
        new = {gid: name for gid, name in publishers.items() if gid not in self._unstamped}
        if publishers and not new:
            return
        self._unstamped.update(new or {b'': 'unknown'})
        self.get_logger().warn(
            f'TwistStamped on {self._subscription.topic_name} with a zero stamp (from '
            f'{quote(sorted(new.values())) if new else "a publisher that left"}): taken as '
            'sent now, so its age is not checked (publish with header.stamp set, e.g. `ros2 topic '
            'pub` with header: auto)')

    def _reject(self, reason: RejectReason, detail: str) -> None:
        """Count, warn and stop.

        ``detail`` quotes numbers only, as repr gives them (at most 24 characters a float),
        never a ``.3f`` of a 300-digit value or a message's text.
        """
        self._counts[reason] += 1
        self._report['events'].add(f'rejected {reason.value}')
        self.get_logger().warn(f'cmd_vel rejected ({reason.value}): {detail}; stopping',
                               throttle_duration_sec=1.0)
        # A refused command must not leave the previous one running: decelerate to rest.
        self._target = (0.0, 0.0, 0.0)
        self._step()

    def _warn_watchdog_off(self) -> None:
        speed = f'{math.hypot(self._limiter.vx, self._limiter.vy):.2f}'
        self.get_logger().warn(
            f'cmd_vel_timeout 0: the watchdog is off. If {self._topic} goes silent, the '
            f'rollers keep the last command (now {speed} m/s) until another arrives, with no '
            'bound on the time; TwistStamped age is not checked. Only this node stopping is '
            'still caught, by the driver\'s setpoint_timeout')

    def _command(self, vx: float, vy: float, wz: float) -> None:
        limits = self._limiter.limits
        reason = check_command(vx, vy, wz, limits, yaw_axis=bool(self._params['yaw_joint']))
        if reason is not None:
            self._reject(reason, f'linear=({vx}, {vy}) angular.z={wz}')
            return
        if abs(wz) > YAW_RATE_DEADBAND and not self._params['yaw_joint']:
            self._yaw_ignored += 1
            self._report['events'].add('angular.z ignored')
            self.get_logger().warn(
                f'angular.z={wz:.4g} rad/s ignored: the ball drive cannot turn the platform '
                '(set yaw_joint to forward it to a yaw axis)', throttle_duration_sec=5.0)
        self._accepted += 1
        self._report['accepted'] += 1
        now = time.monotonic()
        timeout = self._params['cmd_vel_timeout']
        # A gap past the timeout that the tick has not seen yet starts a new stream too.
        if self._timed_out or (timeout > 0.0 and now - self._last_command_time > timeout):
            self._stream_start = now
            self._stream_commands = 0
        self._stream_commands += 1
        self._last_command_time = now
        self._timed_out = False
        self._target = (vx, vy, wz)
        if now - self._last_command_step >= SETPOINT_INHIBIT_TIME:
            self._last_command_step = now
            self._step()

    # -- output --------------------------------------------------------------------------
    def _on_tick(self) -> None:
        timeout = self._params['cmd_vel_timeout']
        silent_for = time.monotonic() - self._last_command_time
        if timeout > 0.0 and not self._timed_out and silent_for > timeout:
            self._timed_out = True
            # After an explicit zero the rollers are already stopping: nothing to report.
            if any(self._target):
                self._target = (0.0, 0.0, 0.0)
                self._report_silence(silent_for, timeout)
        if time.monotonic() - self._last_command_step >= \
                TICK_HOLD_OFF / self._params['publish_rate']:
            self._step()

    def _report_silence(self, silent_for: float, timeout: float) -> None:
        """Report the stop for silence.

        A WARN for a lost stream, an INFO for one that ended (the module's docstring says which
        is which).
        """
        lasted = self._last_command_time - self._stream_start
        stream = (f'{self._stream_commands} command{"s" if self._stream_commands > 1 else ""} '
                  f'over {lasted:.2f} s')
        if lasted >= timeout:
            self._timeouts += 1
            self._report['events'].add('watchdog')
            self.get_logger().warn(f'no cmd_vel for {silent_for:.2f} s: stopping the rollers '
                                   f'(the stream had {stream})')
        else:
            self._ended += 1
            self.get_logger().info(
                f'cmd_vel ended ({stream}, shorter than cmd_vel_timeout {timeout} s): '
                'stopping the rollers; to drive on, keep publishing (hold the teleop key)')

    def _step(self) -> None:
        now = time.monotonic()
        # After an executor stall, do not let one step jump by more than two periods allow.
        dt = min(now - self._last_step_time, 2.0 / self._params['publish_rate'])
        self._last_step_time = now
        yaw_target = self._target[2] if self._params['yaw_joint'] else 0.0
        limited = self._limiter.step(self._target[0], self._target[1], dt, yaw_target)
        if limited.saturated:
            self._saturated += 1
        self._output = (limited.w1, limited.w2)
        self._publish(limited.w1, limited.w2, limited.wz)

    def _publish(self, w1: float, w2: float, yaw_rate: float) -> None:
        # A new message each time: the driver and dynamics nodes of this process are handed
        # this very object.
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        yaw_joint = self._params['yaw_joint']
        if yaw_joint:
            msg.name = [*JOINT_NAMES, yaw_joint]
            msg.velocity = [w1, w2, yaw_rate]
        else:
            msg.name = list(JOINT_NAMES)
            msg.velocity = [w1, w2]
        self._setpoint_publisher.publish(msg)

    def stop_safely(self) -> None:
        """Last word on shutdown: zero roller speeds, delivered before the node goes."""
        self._target = (0.0, 0.0, 0.0)
        self._limiter.reset()
        self._publish(0.0, 0.0, 0.0)
        self._setpoint_publisher.wait_for_all_acked(Duration(seconds=SHUTDOWN_ACK_TIMEOUT))

    # -- diagnostics ---------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        window = now - self._report['time']
        rate = self._report['accepted'] / window if window > 0 else 0.0
        events = self._report['events']
        if events:
            level, message = diagnostics.WARN, ', '.join(sorted(events))
        elif self._timed_out:
            level, message = diagnostics.OK, 'idle: rollers held at zero'
        else:
            level, message = diagnostics.OK, 'following cmd_vel'
        values = {
            'cmd_vel type': self._subscribed_type,
            'command rate [Hz]': rate,
            'commands accepted': self._accepted,
            'watchdog timeouts': self._timeouts,
            'short commands ended by the watchdog': self._ended,
            'saturated outputs': self._saturated,
            'angular.z ignored': self._yaw_ignored,
            'publishers of another type ignored': len(self._ignored_publishers),
            'watchdog timeout [s]': self._params['cmd_vel_timeout'] or 'off',
            'roller_1 setpoint [rad/s]': self._output[0],
            'roller_2 setpoint [rad/s]': self._output[1],
        }
        values.update({f'rejected {reason.value}': count
                       for reason, count in self._counts.items()})
        self._diagnostics.publish([diagnostics.status(
            f'{self.get_fully_qualified_name()}: cmd_vel', level, message, values)])
        self._report = {'accepted': 0, 'time': now, 'events': set()}


def main(args: list[str] | None = None) -> None:
    run_nodes([CmdVelNode], args)


if __name__ == '__main__':
    main()
