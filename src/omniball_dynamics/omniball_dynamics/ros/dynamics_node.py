"""dynamics_node: roller motion → odometry; roller setpoints → feedforward torque.

Subscribes ``joint_states`` (measured roller positions and velocities, matched by joint
name), ``roller_setpoints`` (desired roller speeds) and, with ``use_imu``, ``imu``: its
yaw steers the heading, and its accelerations, fused with the rollers' velocity, measure
slip (:mod:`omniball_dynamics.slip_detector`). While the ball slips the odometry integrates
the fused velocity instead of the rollers', and the traction status says so (WARN).
Publishes ``odom`` (nav_msgs/Odometry, ``odom_frame`` → ``base_frame``) at ``odom_rate``,
``feedforward_torque`` (sensor_msgs/JointState effort [N·m]) and ``traction_margin``
(std_msgs/Float64) on every setpoint, the odom → base_link transform on /tf when tf2_ros
is importable and ``publish_tf`` is set, and /diagnostics once a second. Service
``~/reset_odometry`` (std_srvs/Trigger) and topic ``~/set_pose``
(geometry_msgs/PoseWithCovarianceStamped) move the odometry. Names are relative, so
``__ns`` and remapping apply.

Every message is checked before it is used, and a refused one is counted by source and
reason (/diagnostics lists the counts) and named in a WARN, at most one a second per
source, reason and kind of malformed message, that quotes a bounded part of it. No field of
a message, however hostile, can raise in a callback: stamps before 1970 or with nanosec
≥ 10⁹ are refused, joint messages follow :mod:`omniball_common.joint_message`, and every
number has the bound of :mod:`omniball_dynamics.odometry`.
"""

from __future__ import annotations

import math
import time
from collections import Counter

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import PoseWithCovarianceStamped, Quaternion, TransformStamped
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from omniball_common.joint_message import JOINT_NAMES, QUOTE_LIMIT, JointMessageFault, cut, joint_values, quote
from omniball_common.ros import diagnostics
from omniball_common.ros.intra_process import IntraProcessPublisher, IntraProcessSubscription
from omniball_common.ros.parameters import DeclaredParameters
from omniball_common.ros.process import SHUTDOWN_ACK_TIMEOUT, run_nodes
from omniball_dynamics.feedforward import SetpointFeedforward
from omniball_dynamics.imu_frame import ImuMounting, base_specific_force, planar_gravity
from omniball_dynamics.odometry import (FUTURE_STAMP_TOLERANCE_NS, MAX_VARIANCE,
                                        NANOSECONDS, STAMP_REANCHOR_TIMEOUT_NS, FusedMotion,
                                        HeadingSource, InvalidPose, OdometryNoise,
                                        RollerOdometry, SampleRejection, yaw_from_quaternion)
from omniball_dynamics.platform_model import PlatformModel, PlatformParameters
from omniball_dynamics.ros.dynamics_diagnostics import (BAD_STAMP, MALFORMED, new_window,
                                                        odometry_status, traction_status)
from omniball_dynamics.ros.dynamics_parameters import DYNAMICS_PARAMETERS, cross_check
from omniball_dynamics.slip_detector import (IMU_SILENT_AFTER, SlipConfig, SlipDetector,
                                             SlipState)
from omniball_kinematics.roller_kinematics import RollerKinematics

try:   # Full Jazzy has tf2_ros; the PyPI rclpy used here does not.
    from tf2_ros import TransformBroadcaster
except ImportError:
    TransformBroadcaster = None

#: Variance reported for what this odometry does not observe (z, roll, pitch and their
#: rates): large, so that a filter fusing /odom gives them no weight. The largest variance
#: an input may carry, so that none claims to know less than "nothing".
UNOBSERVED_VARIANCE = MAX_VARIANCE
#: An IMU silent for this long no longer steers the heading: it is held (and its variance
#: grows with distance) until the IMU speaks again.
IMU_TIMEOUT = 0.5
#: The imu reader: best effort, as sensor data is published, but 50 deep (250 ms at 200 Hz)
#: where rclpy's sensor-data profile keeps 5 (25 ms). An IMU publishes on its own clock
#: whatever this node's executor does; every sample lost while the executor is busy is
#: integrated as the mean of the next one, and a few lost in a row were enough for the slip
#: detector to see slip that was not there.
IMU_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)
#: An orientation quaternion this far from unit norm is not an orientation (an IMU that
#: leaves it zero without setting covariance[0] = -1).
QUATERNION_NORM_TOLERANCE = 0.1
#: At most one WARN per source and reason in this time [s]: a flood of bad messages is
#: counted in full, and each kind of fault is still named.
REJECTION_WARN_INTERVAL = 1.0
#: The inputs refused messages are counted for.
SOURCES = ('joint_states', 'imu', 'roller_setpoints', 'set_pose')


def stamp_nanoseconds(stamp: TimeMsg) -> int | None:
    """Return a header stamp [ns]; None for one no clock gives.

    A clock gives nanosec below 10⁹ (builtin_interfaces/Time) and no time before 1970
    (rclpy's Time); any other stamp would raise in a conversion later.
    """
    if stamp.sec < 0 or not 0 <= stamp.nanosec < 1_000_000_000:
        return None
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def seconds(nanoseconds: int) -> str:
    """Format a stamp for a log line, to the nanosecond (a float of 1.7e9 s keeps only µs)."""
    return f'{nanoseconds // 1_000_000_000}.{nanoseconds % 1_000_000_000:09d} s'


def quaternion_yaw(q: Quaternion) -> float | None:
    """Yaw of a quaternion message; NaN if it is not finite, None if it is no rotation."""
    norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    if not math.isfinite(norm):
        return math.nan
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        return None
    return yaw_from_quaternion(q.x, q.y, q.z, q.w)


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
                                                self._params['feedforward_accel_time_constant'])
        self._detector = SlipDetector(SlipConfig.from_values(self._params.values))
        self._mounting = ImuMounting.from_values(self._params.values)
        self._kinematics = kinematics
        #: The last IMU yaw rate taken and its stamp, for the yaw acceleration.
        self._last_imu_rate: tuple[int, float] | None = None
        self._slip_logged = SlipState.NOT_MEASURED
        self._imu_silences = 0
        self._rejected: dict[str, Counter[str]] = {source: Counter() for source in SOURCES}
        self._warned_at: dict[tuple[str, str, str], float] = {}
        self._clamped = 0
        self._last_joint_time: float | None = None
        self._last_imu_time: float | None = None
        self._window = new_window()
        self._margin = math.nan
        self._torque = (0.0, 0.0)
        self._last_tf_stamp = -1

        intra_process = self._params['use_intra_process_comms']
        self._odom_publisher = IntraProcessPublisher(self, Odometry, 'odom',
                                                     QoSProfile(depth=10), intra_process)
        self._torque_publisher = IntraProcessPublisher(self, JointState, 'feedforward_torque',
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
        self._imu_subscription = None
        self._setup_imu()
        self.create_subscription(PoseWithCovarianceStamped, '~/set_pose', self._on_set_pose,
                                 QoSProfile(depth=10))
        self.create_service(Trigger, '~/reset_odometry', self._on_reset)
        self._odom_timer = self.create_timer(1.0 / self._params['odom_rate'], self._on_tick)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(
            f'odometry {self._params["odom_frame"]} → {self._params["base_frame"]} on '
            f'{self.resolve_topic_name("odom")} at {self._params["odom_rate"]} Hz; heading '
            f'{"from " + self.resolve_topic_name("imu") if self._params["use_imu"] else "held"}'
            f'; feedforward on {self.resolve_topic_name("feedforward_torque")}')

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
        self._feedforward.configure(model, self._params['feedforward_accel_time_constant'])
        self._detector.configure(SlipConfig.from_values(self._params.values))
        if 'odom_rate' in changed:
            self.destroy_timer(self._odom_timer)
            self._odom_timer = self.create_timer(1.0 / self._params['odom_rate'],
                                                 self._on_tick)
        if 'use_imu' in changed:
            self._setup_imu()
        if 'publish_tf' in changed:
            self._setup_tf()

    def _setup_imu(self) -> None:
        if self._params['use_imu'] and self._imu_subscription is None:
            self._imu_subscription = self.create_subscription(Imu, 'imu',
                                                              self._on_imu_messages, IMU_QOS)
        elif not self._params['use_imu'] and self._imu_subscription is not None:
            self.destroy_subscription(self._imu_subscription)
            self._imu_subscription = None
            self._odometry.hold_heading()
            self._detector.cannot_measure('use_imu is false')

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

    def _stamp(self, source: str, stamp: TimeMsg, now_ns: int) -> int | None:
        """Return a message's stamp [ns], an unset (zero) one meaning now.

        None (refused, counted) for one that is no time.
        """
        nanoseconds = stamp_nanoseconds(stamp)
        if nanoseconds is None:
            self._refuse(source, BAD_STAMP, f'stamp sec={stamp.sec}, nanosec={stamp.nanosec} '
                         'is no time (sec ≥ 0 and nanosec < 10⁹ needed)')
            return None
        return nanoseconds or now_ns

    # -- refusals ------------------------------------------------------------------------
    def _refuse(self, source: str, reason: str, detail: str, variant: str = '') -> None:
        """Count a refused message of ``source`` by ``reason`` and name it in a WARN.

        The WARN comes at most one a second for each ``reason`` and ``variant`` (a kind of
        malformed message).
        """
        self._rejected[source][reason] += 1
        self._window['setpoint rejections' if source == 'roller_setpoints'
                     else 'odometry rejections'] += 1
        now = time.monotonic()
        key = (source, reason, variant)
        if now - self._warned_at.get(key, -math.inf) >= REJECTION_WARN_INTERVAL:
            self._warned_at[key] = now
            what = source if source == 'set_pose' else f'{source} sample'
            self.get_logger().warn(f'{what} rejected ({reason}): '
                                   f'{cut(detail, 2 * QUOTE_LIMIT)} '
                                   f'({self._rejected[source][reason]} so far)')

    def _refuse_joint_message(self, source: str, fault: JointMessageFault, msg: JointState,
                              field: str) -> None:
        self._refuse(source, MALFORMED if fault.malformed else SampleRejection.NON_FINITE.value,
                     f'{fault.value}: names {quote(msg.name, QUOTE_LIMIT // 2)}, {field} '
                     f'{quote(getattr(msg, field), QUOTE_LIMIT // 2)}; needs '
                     f'{", ".join(JOINT_NAMES)}', fault.value)

    def _refuse_sample(self, source: str, reason: SampleRejection, stamp_ns: int,
                       now_ns: int, detail: str) -> None:
        """Report a sample the odometry or the feedforward refused; an ERROR if it re-anchored."""
        lead = (stamp_ns - now_ns) * NANOSECONDS
        if reason is SampleRejection.REANCHORED:
            self._rejected[source][reason.value] += 1
            self._window['setpoints reanchored' if source == 'roller_setpoints'
                         else 'odometry reanchored'] += 1
            self.get_logger().error(
                f'{source}: every sample refused for its stamp for '
                f'{STAMP_REANCHOR_TIMEOUT_NS * NANOSECONDS:g} s; taking the stream again from '
                f'this one, stamped {lead:+.3f} s from this node\'s clock, without moving '
                'across the gap: check the clocks of its sender and of this node')
            return
        if reason is SampleRejection.FUTURE_STAMP:
            detail = (f'stamped {lead:.3f} s ahead of this node\'s clock (more than '
                      f'{FUTURE_STAMP_TOLERANCE_NS * NANOSECONDS:g} s)')
        self._refuse(source, reason.value, detail)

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
            self._refuse_joint_message('joint_states', positions, msg, 'position')
            return
        velocities = None
        if len(msg.velocity):   # optional: the twist then comes from the positions
            velocities = joint_values(msg.name, msg.velocity, JOINT_NAMES, other_joints=True)
            if isinstance(velocities, JointMessageFault):
                self._refuse_joint_message('joint_states', velocities, msg, 'velocity')
                return
        now_ns = self.get_clock().now().nanoseconds
        stamp_ns = self._stamp('joint_states', msg.header.stamp, now_ns)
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
            self._refuse_sample('joint_states', reason, stamp_ns, now_ns,
                                f'positions {quote(positions)}, velocities '
                                f'{quote(velocities or ())} at {seconds(stamp_ns)}')
            return
        self._last_joint_time = time.monotonic()
        self._window['joints'] += 1
        if self._params['use_imu'] and velocities is not None:
            self._detector.update_rollers(
                stamp_ns, self._kinematics.body_velocity_scalar(*velocities))
            self._note_slip_state()

    def _on_imu_messages(self, msg: Imu) -> None:
        """Take one IMU message, then every one waiting behind it in the reader.

        rclpy's executor takes one message a subscription per wait: a 200 Hz IMU queues up
        behind 100 Hz joint_states whenever the executor falls behind, and the slip
        detector, which compares a roller sample only with the IMU of its own time (within
        50 ms), then skips the rollers for as long as the IMU lags: a blocked ball went
        unseen in bringup. Draining the reader here keeps the IMU as current as the rollers.
        """
        self._on_imu(msg)
        subscription = self._imu_subscription
        if subscription is None:
            return
        with subscription.handle:
            for _ in range(IMU_QOS.depth):
                taken = subscription.handle.take_message(Imu, False)
                if taken is None:
                    return
                self._on_imu(taken[0])

    def _on_imu(self, msg: Imu) -> None:
        yaw = (quaternion_yaw(msg.orientation) if msg.orientation_covariance[0] != -1.0
               else None)
        rate = msg.angular_velocity.z if msg.angular_velocity_covariance[0] != -1.0 else None
        force, turn = msg.linear_acceleration, msg.angular_velocity
        # REP 145 marks absent accelerations with covariance[0] = -1; a message that leaves
        # them all at exactly 0 carries none either (an accelerometer always reads gravity).
        measures_force = (msg.linear_acceleration_covariance[0] != -1.0 and
                          (force.x, force.y, force.z) != (0.0, 0.0, 0.0))
        if measures_force:
            # Before the heading takes it: a frozen gyro must not steer it either.
            fault = self._detector.check_imu((force.x, force.y, force.z,
                                              turn.x, turn.y, turn.z))
            if fault is not None:
                self._refuse('imu', fault.value, f'{self._detector.status.reason}: '
                             f'linear_acceleration {quote((force.x, force.y, force.z))}, '
                             f'angular_velocity {quote((turn.x, turn.y, turn.z))}')
                self._note_slip_state()
                return
        else:
            self._detector.cannot_measure('imu reports no linear acceleration')
        now_ns = self.get_clock().now().nanoseconds
        stamp_ns = self._stamp('imu', msg.header.stamp, now_ns)
        if stamp_ns is None:
            self._detector.cannot_measure('imu stamp is no time')
            self._note_slip_state()
            return
        yaw_variance = None if yaw is None else msg.orientation_covariance[8]
        rate_variance = None if rate is None else msg.angular_velocity_covariance[8]
        reason = self._odometry.update_imu(stamp_ns, yaw, yaw_variance, rate, rate_variance,
                                           now_ns)
        if reason is not None:
            self._detector.cannot_measure(f'imu sample refused ({reason.value})')
            self._refuse_sample('imu', reason, stamp_ns, now_ns,
                                f'yaw {yaw!r} (variance {yaw_variance!r}), yaw rate {rate!r} '
                                f'(variance {rate_variance!r}) at {seconds(stamp_ns)}')
            self._note_slip_state()
            return
        self._last_imu_time = time.monotonic()
        if measures_force:
            self._fuse_imu(stamp_ns, msg, 0.0 if rate is None else rate)

    def _fuse_imu(self, stamp_ns: int, msg: Imu, rate: float) -> None:
        """Feed the IMU's in-plane specific force at base_link's origin into the slip detector."""
        variance = msg.linear_acceleration_covariance[0]
        variance = variance if math.isfinite(variance) and 0.0 < variance <= MAX_VARIANCE \
            else None
        yaw_acceleration = 0.0
        last = self._last_imu_rate
        if last is not None and 0 < stamp_ns - last[0] <= IMU_SILENT_AFTER / NANOSECONDS:
            dt = (stamp_ns - last[0]) * NANOSECONDS
            yaw_acceleration = (rate - last[1]) / dt
            rate_variance = msg.angular_velocity_covariance[8]
            if variance is not None and math.isfinite(rate_variance) and \
                    0.0 < rate_variance <= MAX_VARIANCE:
                # The lever arm's tangential term differentiates two gyro samples: their
                # noise, 2 σ_ω² / Δt² times r², adds to the force's.
                arm = self._mounting.x ** 2 + self._mounting.y ** 2
                variance += 2.0 * rate_variance / (dt * dt) * arm
        self._last_imu_rate = (stamp_ns, rate)
        force = base_specific_force((msg.linear_acceleration.x, msg.linear_acceleration.y),
                                    rate, yaw_acceleration, self._mounting)
        p = self._params
        gravity = planar_gravity(p['slope_angle'], p['slope_direction'], self._odometry.heading)
        fault = self._detector.update_imu(stamp_ns, force, gravity, variance)
        if fault is not None:
            self._refuse('imu', fault.value, f'{self._detector.status.reason} at '
                         f'{seconds(stamp_ns)}')
        self._note_slip_state()

    def _note_slip_state(self) -> None:
        """Say when the ball starts or stops slipping, and when slip cannot be measured."""
        status = self._detector.status
        if status.state is self._slip_logged:
            return
        previous, self._slip_logged = self._slip_logged, status.state
        log = self.get_logger()
        if status.state is SlipState.SLIPPING:
            log.warn(f'slip: the ball slips at {status.slip_speed:.2f} m/s (rollers and imu '
                     f'disagree by {status.innovation:.1f} sigma); odometry follows the imu')
        elif status.state is SlipState.GRIP and previous is SlipState.SLIPPING:
            log.info(f'grip again after {status.last_duration:.2f} s of slip; odometry '
                     'follows the rollers')
        elif status.state is SlipState.NOT_MEASURED and self._params['use_imu']:
            if 'silent' in status.reason:
                self._imu_silences += 1
            log.warn(f'slip cannot be measured: {status.reason}; odometry follows the rollers',
                     throttle_duration_sec=REJECTION_WARN_INTERVAL)

    # -- odometry output -----------------------------------------------------------------
    def _on_tick(self) -> None:
        if (self._params['use_imu'] and self._last_imu_time is not None and
                self._odometry.heading_source is not HeadingSource.HELD and
                time.monotonic() - self._last_imu_time > IMU_TIMEOUT):
            self._odometry.hold_heading()
            self.get_logger().warn(f'no imu sample taken for {IMU_TIMEOUT} s: holding the '
                                   'heading')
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
            self._refuse('set_pose', 'wrong_frame', f'pose in {quote(frame)}, not in '
                         f'{self._params["odom_frame"]!r} (no tf lookup here)')
            return
        pose = msg.pose.pose
        yaw = quaternion_yaw(pose.orientation)
        if yaw is None or not math.isfinite(yaw):
            self._refuse('set_pose', 'bad_orientation', 'orientation is not a unit quaternion')
            return
        full = np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6)
        planar = full[np.ix_((0, 1, 5), (0, 1, 5))]
        try:
            self._odometry.set_pose(pose.position.x, pose.position.y, yaw, planar)
        except InvalidPose as error:
            self._refuse('set_pose', error.reason, str(error))
            return
        self.get_logger().info(f'odometry set to x={pose.position.x:.3f} m, '
                               f'y={pose.position.y:.3f} m, yaw={yaw:.3f} rad')

    # -- feedforward ---------------------------------------------------------------------
    def _on_setpoints(self, msg: JointState) -> None:
        speeds = joint_values(msg.name, msg.velocity, JOINT_NAMES)
        if isinstance(speeds, JointMessageFault):
            self._refuse_joint_message('roller_setpoints', speeds, msg, 'velocity')
            return
        now_ns = self.get_clock().now().nanoseconds
        stamp_ns = self._stamp('roller_setpoints', msg.header.stamp, now_ns)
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
            self._refuse_sample('roller_setpoints', result, stamp_ns, now_ns,
                                f'velocity {quote(speeds)} rad/s (limit {limit:g}) at '
                                f'{seconds(stamp_ns)}')
            return
        self._clamped += result.clamped
        self._torque = (float(result.torque[0]), float(result.torque[1]))
        self._margin = result.traction.margin
        self._window['setpoints'] += 1
        self._window['min_margin'] = min(self._window['min_margin'], self._margin)
        self._publish_torque(Time(nanoseconds=stamp_ns).to_msg(), self._torque)
        self._margin_publisher.publish(Float64(data=self._margin))

    def _publish_torque(self, stamp: TimeMsg, torque: tuple[float, float]) -> None:
        msg = JointState(name=list(JOINT_NAMES))
        msg.header.stamp = stamp
        msg.effort = list(torque)
        self._torque_publisher.publish(msg)

    def stop_safely(self) -> None:
        """Last word on shutdown: zero feedforward, so no drive keeps a stale torque offset.

        Waits (bounded) until the readers have it: the process ends right after, and a
        sample not yet delivered then is lost with the publisher.
        """
        self._publish_torque(self.get_clock().now().to_msg(), (0.0, 0.0))
        self._torque_publisher.wait_for_all_acked(Duration(seconds=SHUTDOWN_ACK_TIMEOUT))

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
                            self._params['use_imu'], self._tf_status, self._rejected),
            traction_status(name, window, elapsed, self._margin, self._torque, self._clamped,
                            self._rejected['roller_setpoints'],
                            self._detector.status if self._params['use_imu'] else None,
                            self._imu_silences)])
        self._window = new_window()


def planar_covariance(covariance: np.ndarray) -> list[float]:
    """Spread a 3×3 covariance over (x, y, yaw) into ROS's 6×6 row-major list."""
    full = np.zeros((6, 6))
    np.fill_diagonal(full, UNOBSERVED_VARIANCE)
    index = (0, 1, 5)
    full[np.ix_(index, index)] = covariance
    return full.reshape(-1).tolist()


def main(args: list[str] | None = None) -> None:
    run_nodes([DynamicsNode], args)


if __name__ == '__main__':
    main()
