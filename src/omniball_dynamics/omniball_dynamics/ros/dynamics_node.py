"""dynamics_node: roller motion → odometry; roller setpoints → feedforward torque.

Subscribes ``joint_states`` (measured roller positions and velocities, matched by joint
name), ``roller_setpoints`` (desired roller speeds) and, with ``use_imu``, ``imu``: its
yaw steers the heading, and its accelerations, fused with the rollers' velocity, measure
slip (:mod:`omniball_dynamics.slip_detector`). While the ball slips the odometry integrates
the fused velocity instead of the rollers', and the traction status says so (WARN).
Publishes ``odom`` (nav_msgs/Odometry, ``odom_frame`` → ``base_frame``) at ``odom_rate``;
on every setpoint ``feedforward_hold_torque`` (sensor_msgs/JointState effort [N·m]: the
torque that holds the setpoint's speed), then ``feedforward_torque`` (likewise: the torque
of the drives' line to it), both with the setpoint's stamp, and ``traction_margin``
(std_msgs/Float64); the odom → base_link transform on /tf when tf2_ros is importable and
``publish_tf`` is set, and /diagnostics once a second. Service
``~/reset_odometry`` (std_srvs/Trigger) and topic ``~/set_pose``
(geometry_msgs/PoseWithCovarianceStamped) move the odometry. Names are relative, so
``__ns`` and remapping apply.

Every message is checked before it is used, and a refused one is counted by source and
reason (/diagnostics lists the counts) and named in a WARN, at most one a second per
source, reason and kind of malformed message, that quotes a bounded part of it. No field of
a message, however hostile, can raise in a callback: stamps before 1970 or with nanosec
≥ 10⁹ are refused, joint messages follow :mod:`omniball_common.joint_message`, and every
number has the bound of :mod:`omniball_dynamics.sample_checks`. The imu topic is taken in
by :mod:`omniball_dynamics.ros.imu_intake`, the refusals are counted and named by
:mod:`omniball_dynamics.ros.rejection_log`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import PoseWithCovarianceStamped, TransformStamped
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from omniball_common.joint_message import JOINT_NAMES, JointMessageFault, joint_values, quote
from omniball_common.ros import diagnostics
from omniball_common.ros.intra_process import IntraProcessPublisher, IntraProcessSubscription
from omniball_common.ros.parameters import DeclaredParameters
from omniball_common.ros.process import SHUTDOWN_ACK_TIMEOUT, run_nodes
from omniball_dynamics.feedforward import SetpointFeedforward
from omniball_dynamics.odometry import RollerOdometry
from omniball_dynamics.odometry_types import FusedMotion, OdometryNoise
from omniball_dynamics.platform_model import PlatformModel, PlatformParameters
from omniball_dynamics.ros.dynamics_diagnostics import (new_window, odometry_status,
                                                        traction_status)
from omniball_dynamics.ros.dynamics_messages import planar_covariance, quaternion_yaw, seconds
from omniball_dynamics.ros.dynamics_parameters import DYNAMICS_PARAMETERS, cross_check
from omniball_dynamics.ros.imu_intake import ImuIntake
from omniball_dynamics.ros.rejection_log import RejectionLog
from omniball_dynamics.sample_checks import InvalidPose, SampleRejection
from omniball_dynamics.slip_detector import SlipConfig, SlipDetector
from omniball_kinematics.roller_kinematics import RollerKinematics

try:   # Full Jazzy has tf2_ros; the PyPI rclpy used here does not.
    from tf2_ros import TransformBroadcaster
except ImportError:
    TransformBroadcaster = None


class DynamicsNode(Node):
    """Odometry, feedforward torque and traction margin of the spherical-wheel platform."""

    def __init__(self, **kwargs) -> None:
        super().__init__('dynamics_node', **kwargs)
        self._params = DeclaredParameters(self, DYNAMICS_PARAMETERS, cross_check,
                                          on_change=self._reconfigure)
        kinematics, model, noise = self._build()
        self._odometry = RollerOdometry(kinematics, self._params['max_measured_roller_speed'],
                                        noise)
        self._feedforward = SetpointFeedforward(model,
                                                self._params['feedforward_accel_time_constant'],
                                                self._params['feedforward_ramp_period'])
        self._detector = SlipDetector(SlipConfig.from_values(self._params.values))
        self._kinematics = kinematics
        self._clamped = 0
        self._last_joint_time: float | None = None
        self._window = new_window()
        # The window is replaced every diagnostics period: the log looks it up each time.
        self._rejections = RejectionLog(self.get_logger(), lambda: self._window)
        self._imu = ImuIntake(self, self._params, self._odometry, self._detector,
                              self._rejections)
        self._margin = math.nan
        self._torque = (0.0, 0.0)
        self._last_tf_stamp = -1

        intra_process = self._params['use_intra_process_comms']
        self._odom_publisher = IntraProcessPublisher(self, Odometry, 'odom',
                                                     QoSProfile(depth=10), intra_process)
        self._torque_publisher = IntraProcessPublisher(self, JointState, 'feedforward_torque',
                                                       QoSProfile(depth=10), intra_process)
        self._hold_publisher = IntraProcessPublisher(self, JointState,
                                                     'feedforward_hold_torque',
                                                     QoSProfile(depth=10), intra_process)
        self._margin_publisher = self.create_publisher(Float64, 'traction_margin',
                                                       QoSProfile(depth=10))
        self._diagnostics = diagnostics.DiagnosticsPublisher(self)
        self._broadcaster = None
        self._tf_status = 'disabled'
        self._tf_missing_logged = False
        self._setup_tf()

        IntraProcessSubscription(self, JointState, 'joint_states', self._on_joint_states,
                                 QoSProfile(depth=10), intra_process)
        IntraProcessSubscription(self, JointState, 'roller_setpoints', self._on_setpoints,
                                 QoSProfile(depth=10), intra_process)
        self._imu.setup()
        self.create_subscription(PoseWithCovarianceStamped, '~/set_pose', self._on_set_pose,
                                 QoSProfile(depth=10))
        self.create_service(Trigger, '~/reset_odometry', self._on_reset)
        self._odom_timer = self.create_timer(1.0 / self._params['odom_rate'], self._on_tick)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(
            f'odometry {self._params["odom_frame"]} → {self._params["base_frame"]} on '
            f'{self.resolve_topic_name("odom")} at {self._params["odom_rate"]} Hz; heading '
            f'{"from " + self.resolve_topic_name("imu") if self._params["use_imu"] else "held"}'
            f'; feedforward on {self.resolve_topic_name("feedforward_torque")} and '
            f'{self.resolve_topic_name("feedforward_hold_torque")}')

    # -- configuration -------------------------------------------------------------------
    def _build(self) -> tuple[RollerKinematics, PlatformModel, OdometryNoise]:
        p = self._params
        kinematics = RollerKinematics(p['roller_radius'], p['roller_angle'])
        model = PlatformModel(kinematics, PlatformParameters.from_values(p.values))
        noise = OdometryNoise(position_variance_per_metre=p['position_variance_per_metre'],
                              heading_variance_per_metre=p['heading_variance_per_metre'])
        return kinematics, model, noise

    def _reconfigure(self, changed: set[str]) -> None:
        kinematics, model, noise = self._build()
        self._kinematics = kinematics
        self._odometry.configure(kinematics, self._params['max_measured_roller_speed'], noise)
        self._feedforward.configure(model, self._params['feedforward_accel_time_constant'],
                                    self._params['feedforward_ramp_period'])
        self._detector.configure(SlipConfig.from_values(self._params.values))
        if 'odom_rate' in changed:
            self.destroy_timer(self._odom_timer)
            self._odom_timer = self.create_timer(1.0 / self._params['odom_rate'],
                                                 self._on_tick)
        if 'use_imu' in changed:
            self._imu.setup()
        if 'publish_tf' in changed:
            self._setup_tf()

    def _setup_tf(self) -> None:
        if not self._params['publish_tf']:
            self._tf_status = 'disabled'
        elif TransformBroadcaster is None:
            self._tf_status = 'tf2_ros not importable'
            if not self._tf_missing_logged:
                self._tf_missing_logged = True
                self.get_logger().warn(
                    'publish_tf is set but tf2_ros is not importable (rclpy from PyPI has no '
                    f'tf2_ros): no {self._params["odom_frame"]} → {self._params["base_frame"]} '
                    f'on /tf; the same pose is on {self.resolve_topic_name("odom")}')
        else:
            if self._broadcaster is None:
                self._broadcaster = TransformBroadcaster(self)
            self._tf_status = 'publishing'

    # -- measured motion -----------------------------------------------------------------
    def _on_joint_states(self, msg: JointState) -> None:
        # Other joints may share the topic; the rollers must each be there exactly once.
        positions = joint_values(msg.name, msg.position, JOINT_NAMES, other_joints=True)
        if positions is JointMessageFault.MISSING_JOINT and \
                any(name in JOINT_NAMES for name in msg.name):
            # One roller only: the driver leaves out a drive that is lost or not configured
            # yet (every start, for a moment) and says why itself; nothing to integrate.
            self._window['partial joint_states'] += 1
            return
        if isinstance(positions, JointMessageFault):
            self._rejections.refuse_joint_message('joint_states', positions, msg, 'position')
            return
        velocities = None
        if len(msg.velocity):   # optional: the twist then comes from the positions
            velocities = joint_values(msg.name, msg.velocity, JOINT_NAMES, other_joints=True)
            if isinstance(velocities, JointMessageFault):
                self._rejections.refuse_joint_message('joint_states', velocities, msg,
                                                      'velocity')
                return
        now_ns = self.get_clock().now().nanoseconds
        stamp_ns = self._rejections.stamp('joint_states', msg.header.stamp, now_ns)
        if stamp_ns is None:
            return
        # The detector's word on the samples so far: while it refuses the rollers (the ball
        # slips, or they disagree with the imu beyond the gate and slip is not yet sure),
        # the fused velocity is integrated, from the next sample on.
        slip = self._detector.status
        fused = (FusedMotion(slip.velocity, float(np.max(np.diag(slip.velocity_covariance))))
                 if slip.rollers_refused else None)
        reason = self._odometry.update(stamp_ns, positions, velocities, now_ns, fused)
        if reason is not None:
            self._rejections.refuse_sample('joint_states', reason, stamp_ns, now_ns,
                                           f'positions {quote(positions)}, velocities '
                                           f'{quote(velocities or ())} at {seconds(stamp_ns)}')
            return
        self._last_joint_time = time.monotonic()
        self._window['joints'] += 1
        if self._params['use_imu'] and velocities is not None:
            self._detector.update_rollers(
                stamp_ns, self._kinematics.body_velocity_scalar(*velocities))
            self._imu.note_slip_state()

    # -- odometry output -----------------------------------------------------------------
    def _on_tick(self) -> None:
        self._imu.hold_heading_if_silent()
        self._publish_odometry()

    def _publish_odometry(self) -> None:
        state = self._odometry.state
        stamp_ns = state.stamp_ns or self.get_clock().now().nanoseconds
        stamp = Time(nanoseconds=stamp_ns).to_msg()
        # New messages each time: nodes of this process are handed these very objects.
        msg = Odometry()
        msg.header.stamp = stamp
        msg.header.frame_id = self._params['odom_frame']
        msg.child_frame_id = self._params['base_frame']
        pose = msg.pose.pose
        pose.position.x, pose.position.y = state.x, state.y
        pose.orientation.z = math.sin(0.5 * state.theta)
        pose.orientation.w = math.cos(0.5 * state.theta)
        msg.pose.covariance = planar_covariance(state.pose_covariance)
        msg.twist.twist.linear.x, msg.twist.twist.linear.y = state.vx, state.vy
        msg.twist.twist.angular.z = state.yaw_rate
        msg.twist.covariance = planar_covariance(state.twist_covariance)
        self._odom_publisher.publish(msg)
        self._window['odom'] += 1
        # One transform per new sample: tf2 warns about repeated stamps.
        if (self._broadcaster is not None and self._params['publish_tf'] and
                stamp_ns != self._last_tf_stamp):
            self._last_tf_stamp = stamp_ns
            transform = TransformStamped()
            transform.header = msg.header
            transform.child_frame_id = msg.child_frame_id
            transform.transform.translation.x = state.x
            transform.transform.translation.y = state.y
            transform.transform.rotation = pose.orientation
            self._broadcaster.sendTransform(transform)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._odometry.reset()
        response.success = True
        response.message = f'odometry reset to the origin of {self._params["odom_frame"]}'
        self.get_logger().info(response.message)
        return response

    def _on_set_pose(self, msg: PoseWithCovarianceStamped) -> None:
        frame = msg.header.frame_id
        if frame and frame != self._params['odom_frame']:
            self._rejections.refuse('set_pose', 'wrong_frame',
                                    f'pose in {quote(frame)}, not in '
                                    f'{self._params["odom_frame"]!r} (no tf lookup here)')
            return
        pose = msg.pose.pose
        yaw = quaternion_yaw(pose.orientation)
        if yaw is None or not math.isfinite(yaw):
            self._rejections.refuse('set_pose', 'bad_orientation',
                                    'orientation is not a unit quaternion')
            return
        full = np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6)
        planar = full[np.ix_((0, 1, 5), (0, 1, 5))]
        try:
            self._odometry.set_pose(pose.position.x, pose.position.y, yaw, planar)
        except InvalidPose as error:
            self._rejections.refuse('set_pose', error.reason, str(error))
            return
        self.get_logger().info(f'odometry set to x={pose.position.x:.3f} m, '
                               f'y={pose.position.y:.3f} m, yaw={yaw:.3f} rad')

    # -- feedforward ---------------------------------------------------------------------
    def _on_setpoints(self, msg: JointState) -> None:
        speeds = joint_values(msg.name, msg.velocity, JOINT_NAMES)
        if isinstance(speeds, JointMessageFault):
            self._rejections.refuse_joint_message('roller_setpoints', speeds, msg, 'velocity')
            return
        now_ns = self.get_clock().now().nanoseconds
        stamp_ns = self._rejections.stamp('roller_setpoints', msg.header.stamp, now_ns)
        if stamp_ns is None:
            return
        limit = self._params['max_measured_roller_speed']
        if max(abs(w) for w in speeds) > limit:
            # The drives cannot follow it (the driver refuses it): its step would only be
            # turned into a full-scale torque kick.
            result = SampleRejection.IMPOSSIBLE_SPEED
        else:
            result = self._feedforward.update(stamp_ns, speeds, self._odometry.heading,
                                              now_ns)
        if isinstance(result, SampleRejection):
            self._rejections.refuse_sample('roller_setpoints', result, stamp_ns, now_ns,
                                           f'velocity {quote(speeds)} rad/s (limit {limit:g}) '
                                           f'at {seconds(stamp_ns)}')
            return
        self._clamped += result.clamped
        self._torque = (float(result.torque[0]), float(result.torque[1]))
        self._margin = result.traction.margin
        self._window['setpoints'] += 1
        self._window['min_margin'] = min(self._window['min_margin'], self._margin)
        self._publish_feedforward(Time(nanoseconds=stamp_ns).to_msg(), result.hold_torque,
                                  self._torque)
        self._margin_publisher.publish(Float64(data=self._margin))

    def _publish_feedforward(self, stamp: TimeMsg, hold: Sequence[float],
                             torque: Sequence[float]) -> None:
        """Publish one setpoint's hold torque, then its line torque, with the same stamp.

        The hold first: a reader that composes its offset when the line torque arrives then
        already has the hold of the same setpoint.
        """
        for publisher, effort in ((self._hold_publisher, hold),
                                  (self._torque_publisher, torque)):
            msg = JointState(name=list(JOINT_NAMES))
            msg.header.stamp = stamp
            msg.effort = [float(e) for e in effort]
            publisher.publish(msg)

    def stop_safely(self) -> None:
        """Last word on shutdown: zero feedforward, so no drive keeps a stale torque offset.

        Waits (bounded) until the readers have both: the process ends right after, and a
        sample not yet delivered then is lost with the publisher.
        """
        self._publish_feedforward(self.get_clock().now().to_msg(), (0.0, 0.0), (0.0, 0.0))
        # One budget for both, so the shutdown is bounded as with a single topic.
        deadline = time.monotonic() + SHUTDOWN_ACK_TIMEOUT
        for publisher in (self._hold_publisher, self._torque_publisher):
            remaining = max(deadline - time.monotonic(), 0.0)
            publisher.wait_for_all_acked(Duration(seconds=remaining))

    # -- diagnostics ---------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        window = self._window
        elapsed = max(now - window['start'], 1e-9)
        name = self.get_fully_qualified_name()
        joints_silent_for = (None if self._last_joint_time is None
                             else now - self._last_joint_time)
        self._diagnostics.publish([
            odometry_status(name, window, elapsed, self._odometry, joints_silent_for,
                            self._params['use_imu'], self._tf_status, self._rejections.counts),
            traction_status(name, window, elapsed, self._margin, self._torque, self._clamped,
                            self._rejections.counts['roller_setpoints'],
                            self._detector.status if self._params['use_imu'] else None,
                            self._imu.silences)])
        self._window = new_window()


def main(args: list[str] | None = None) -> None:
    run_nodes([DynamicsNode], args)


if __name__ == '__main__':
    main()
