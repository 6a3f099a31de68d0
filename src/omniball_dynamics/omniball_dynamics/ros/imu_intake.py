"""The imu topic into dynamics_node: the heading it steers and the slip it lets be measured.

With ``use_imu`` each sample's yaw (its orientation, else its yaw rate) goes to the
odometry's heading, and its in-plane specific force, turned into base_link's origin, to
the slip detector, which compares it with the rollers' velocity. A sample refused by
either is counted and named (:class:`~omniball_dynamics.ros.rejection_log.RejectionLog`)
and leaves slip unmeasured until good ones come again; an IMU silent for
:data:`IMU_TIMEOUT` steers the heading no more.
"""

from __future__ import annotations

import math
import time

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu

from omniball_common.joint_message import quote
from omniball_common.ros.parameters import DeclaredParameters
from omniball_dynamics.imu_frame import ImuMounting, base_specific_force, planar_gravity
from omniball_dynamics.odometry import RollerOdometry
from omniball_dynamics.odometry_types import HeadingSource
from omniball_dynamics.ros.dynamics_messages import quaternion_yaw, seconds
from omniball_dynamics.ros.rejection_log import REJECTION_WARN_INTERVAL, RejectionLog
from omniball_dynamics.sample_checks import MAX_VARIANCE, NANOSECONDS
from omniball_dynamics.slip_detector import IMU_SILENT_AFTER, SlipDetector
from omniball_dynamics.slip_status import SlipState

#: An IMU silent for this long no longer steers the heading: it is held (and its variance
#: grows with distance) until the IMU speaks again.
IMU_TIMEOUT = 0.5
#: The imu reader: best effort, as sensor data is published, but 50 deep (250 ms at 200 Hz)
#: where rclpy's sensor-data profile keeps 5 (25 ms). An IMU publishes on its own clock
#: whatever this node's executor does; every sample lost while the executor is busy is
#: integrated as the mean of the next one, and a few lost in a row were enough for the slip
#: detector to see slip that was not there.
IMU_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)


def _usable_variance(variance: float) -> bool:
    """Whether a covariance entry is a variance to weigh by: finite, positive, bounded."""
    return math.isfinite(variance) and 0.0 < variance <= MAX_VARIANCE


class ImuIntake:
    """The node's imu subscription, while ``use_imu`` is set, and what it feeds.

    :param node: the node that subscribes, logs and tells the time.
    :param params: the node's parameters (``use_imu``, the IMU's mounting, the slope).
    :param odometry: whose heading the IMU steers.
    :param detector: the slip detector the IMU's accelerations go to.
    :param rejections: where refused samples are counted.
    """

    def __init__(self, node: Node, params: DeclaredParameters, odometry: RollerOdometry,
                 detector: SlipDetector, rejections: RejectionLog) -> None:
        self._node = node
        self._params = params
        self._odometry = odometry
        self._detector = detector
        self._rejections = rejections
        # The mounting is read once at start, as its parameters are not runtime ones.
        self._mounting = ImuMounting.from_values(params.values)
        #: The last IMU yaw rate taken and its stamp, for the yaw acceleration.
        self._last_imu_rate: tuple[int, float] | None = None
        self._slip_logged = SlipState.NOT_MEASURED
        #: Times slip became unmeasurable because the IMU fell silent, for /diagnostics.
        self.silences = 0
        #: time.monotonic() when the odometry last took an IMU sample; None before one.
        self.last_time: float | None = None
        self._subscription = None

    def setup(self) -> None:
        """Subscribe to imu, or unsubscribe, as ``use_imu`` now says."""
        if self._params['use_imu'] and self._subscription is None:
            self._subscription = self._node.create_subscription(Imu, 'imu',
                                                                self._on_messages, IMU_QOS)
        elif not self._params['use_imu'] and self._subscription is not None:
            self._node.destroy_subscription(self._subscription)
            self._subscription = None
            self._odometry.hold_heading()
            self._detector.cannot_measure('use_imu is false')

    def hold_heading_if_silent(self) -> None:
        """Hold the heading once no IMU sample has been taken for IMU_TIMEOUT."""
        if (self._params['use_imu'] and self.last_time is not None and
                self._odometry.heading_source is not HeadingSource.HELD and
                time.monotonic() - self.last_time > IMU_TIMEOUT):
            self._odometry.hold_heading()
            self._node.get_logger().warn(f'no imu sample taken for {IMU_TIMEOUT} s: holding '
                                         'the heading')

    def _on_messages(self, msg: Imu) -> None:
        """Take one IMU message, then every one waiting behind it in the reader.

        rclpy's executor takes one message a subscription per wait: a 200 Hz IMU queues up
        behind 100 Hz joint_states whenever the executor falls behind, and the slip
        detector, which compares a roller sample only with the IMU of its own time (within
        50 ms), then skips the rollers for as long as the IMU lags: a blocked ball went
        unseen in bringup. Draining the reader here keeps the IMU as current as the rollers.
        """
        self._on_imu(msg)
        subscription = self._subscription
        if subscription is None:
            return
        with subscription.handle:
            for _ in range(IMU_QOS.depth):
                taken = subscription.handle.take_message(Imu, False)
                if taken is None:
                    return
                self._on_imu(taken[0])

    def _on_imu(self, msg: Imu) -> None:
        """Take one IMU sample: checked, then into the heading and the slip detector."""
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
                self._rejections.refuse(
                    'imu', fault.value, f'{self._detector.status.reason}: '
                    f'linear_acceleration {quote((force.x, force.y, force.z))}, '
                    f'angular_velocity {quote((turn.x, turn.y, turn.z))}')
                self.note_slip_state()
                return
        else:
            self._detector.cannot_measure('imu reports no linear acceleration')
        now_ns = self._node.get_clock().now().nanoseconds
        stamp_ns = self._rejections.stamp('imu', msg.header.stamp, now_ns)
        if stamp_ns is None:
            self._detector.cannot_measure('imu stamp is no time')
            self.note_slip_state()
            return
        yaw_variance = None if yaw is None else msg.orientation_covariance[8]
        rate_variance = None if rate is None else msg.angular_velocity_covariance[8]
        reason = self._odometry.update_imu(stamp_ns, yaw, yaw_variance, rate, rate_variance,
                                           now_ns)
        if reason is not None:
            self._detector.cannot_measure(f'imu sample refused ({reason.value})')
            self._rejections.refuse_sample(
                'imu', reason, stamp_ns, now_ns,
                f'yaw {yaw!r} (variance {yaw_variance!r}), yaw rate {rate!r} '
                f'(variance {rate_variance!r}) at {seconds(stamp_ns)}')
            self.note_slip_state()
            return
        self.last_time = time.monotonic()
        if measures_force:
            self._fuse(stamp_ns, msg, 0.0 if rate is None else rate)

    def _fuse(self, stamp_ns: int, msg: Imu, rate: float) -> None:
        """Feed the IMU's in-plane specific force at base_link's origin into the slip detector."""
        variance = msg.linear_acceleration_covariance[0]
        variance = variance if _usable_variance(variance) else None
        yaw_acceleration = 0.0
        last = self._last_imu_rate
        if last is not None and 0 < stamp_ns - last[0] <= IMU_SILENT_AFTER / NANOSECONDS:
            dt = (stamp_ns - last[0]) * NANOSECONDS
            yaw_acceleration = (rate - last[1]) / dt
            rate_variance = msg.angular_velocity_covariance[8]
            if variance is not None and _usable_variance(rate_variance):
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
            self._rejections.refuse('imu', fault.value, f'{self._detector.status.reason} at '
                                    f'{seconds(stamp_ns)}')
        self.note_slip_state()

    def note_slip_state(self) -> None:
        """Say when the ball starts or stops slipping, and when slip cannot be measured."""
        status = self._detector.status
        if status.state is self._slip_logged:
            return
        previous, self._slip_logged = self._slip_logged, status.state
        log = self._node.get_logger()
        if status.state is SlipState.SLIPPING:
            log.warn(f'slip: the ball slips at {status.slip_speed:.2f} m/s (rollers and imu '
                     f'disagree by {status.innovation:.1f} sigma); odometry follows the imu')
        elif status.state is SlipState.GRIP and previous is SlipState.SLIPPING:
            log.info(f'grip again after {status.last_duration:.2f} s of slip; odometry '
                     'follows the rollers')
        elif status.state is SlipState.NOT_MEASURED and self._params['use_imu']:
            if 'silent' in status.reason:
                self.silences += 1
            log.warn(f'slip cannot be measured: {status.reason}; odometry follows the rollers',
                     throttle_duration_sec=REJECTION_WARN_INTERVAL)
