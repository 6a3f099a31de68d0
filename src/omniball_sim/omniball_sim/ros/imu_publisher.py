"""Publishes the simulated IMU (sensor_msgs/Imu, REP 145) on ``imu`` at ``imu_rate``.

Used by ``sim_node`` and by any node that embeds the simulator (the driver's fallback):
give it the node, a function returning what the IMU measures from (VirtualRobot's
:meth:`~omniball_sim.virtual_robot.VirtualRobot.imu_truth`) and the parameter values of
:data:`omniball_sim.imu_sensor.IMU_SENSOR_PARAMETERS`. The topic is relative, so
namespaces and remapping apply. Each message is stamped with the node's clock at the
moment of the physics state it was sampled from (the physics advances in whole steps), so
that the stamps' differences are the periods the readings average over: a velocity step
(an obstacle hit) integrates back to its true size. Orientation covariance[0] is −1 (a
6-axis IMU estimates none).
"""

from __future__ import annotations

import time
from typing import Callable

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import Imu

from omniball_dynamics.imu_frame import ImuMounting
from omniball_sim.imu_sensor import ImuErrors, ImuModel
from omniball_sim.platform_simulator import GroundTruth

TOPIC = 'imu'

#: What the IMU measures from: the ground truth, slope angle and uphill heading [rad], and
#: the time.monotonic() of that state.
ImuSource = Callable[[], tuple[GroundTruth, float, float, float] | None]


class ImuPublisher:
    """A timer that samples the simulated IMU and publishes it.

    :param node: the node that owns the publisher and timer.
    :param source: the truth to measure from (thread-safe), or None while there is none.
    :param values: the node's parameter values (imu_rate, imu_frame, imu_seed, the mounting
        and the noise).
    """

    def __init__(self, node: Node, source: ImuSource, values: dict[str, object]) -> None:
        self._node = node
        self._source = source
        rate = float(values['imu_rate'])
        self._model = ImuModel(ImuMounting.from_values(values), ImuErrors.from_values(values),
                               rate, int(values['imu_seed']))
        self._frame = str(values['imu_frame'])
        # Reliable, so that reliable and best-effort (sensor-data) readers both match.
        self._publisher = node.create_publisher(Imu, TOPIC, QoSProfile(depth=10))
        self._timer = node.create_timer(1.0 / rate, self.publish)

    @property
    def topic(self) -> str:
        return self._publisher.topic_name

    def publish(self) -> None:
        # The node's clock and the monotonic one read together, to date the state by.
        now, monotonic = self._node.get_clock().now(), time.monotonic()
        sample = self._source()
        if sample is None:
            return
        truth, slope_angle, slope_direction, sampled_at = sample
        reading = self._model.measure(truth.time, (truth.vx, truth.vy), truth.yaw_rate,
                                      truth.yaw, slope_angle, slope_direction)
        # A new message each time: readers in this process may be handed the object.
        msg = Imu()
        msg.header.stamp = (now + Duration(nanoseconds=round((sampled_at - monotonic) * 1e9))
                            ).to_msg()
        msg.header.frame_id = self._frame
        msg.orientation_covariance[0] = -1.0
        force, rate = reading.specific_force, reading.angular_velocity
        msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = force
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = rate
        for diagonal in (0, 4, 8):
            msg.linear_acceleration_covariance[diagonal] = reading.accel_variance
            msg.angular_velocity_covariance[diagonal] = reading.gyro_variance
        self._publisher.publish(msg)

    def destroy(self) -> None:
        self._node.destroy_timer(self._timer)
        self._node.destroy_publisher(self._publisher)
