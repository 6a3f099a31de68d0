"""Publishes the simulated IMU (sensor_msgs/Imu, REP 145) on ``imu`` at ``imu_rate``.

Used by ``sim_node`` and by any node that embeds the simulator (the driver's fallback):
give it the node, a function returning what the IMU measures from (VirtualRobot's
:meth:`~omniball_sim.robot.virtual_robot.VirtualRobot.imu_truth`) and the parameter values of
:data:`omniball_sim.physics.imu_sensor.IMU_SENSOR_PARAMETERS`. The topic is relative, so
namespaces and remapping apply. Each message is stamped with the node's clock at the
moment of the physics state it was sampled from (the physics advances in whole steps), so
that the stamps' differences are the periods the readings average over: a velocity step
(an obstacle hit) integrates back to its true size. Orientation covariance[0] is −1 (a
6-axis IMU estimates none).

Sampling runs on an executor timer (``sim_node``, whose executor does little else) or on a
thread of its own (``on_thread``): a node whose executor carries a fast stream (driver_node
takes setpoints at up to 1 kHz) must not share it with a 200 Hz timer. The thread publishes
itself (rclpy publishers are thread-safe), and :meth:`ImuPublisher.destroy` joins it.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import Imu

from omniball_common.thread_names import show_to_os
from omniball_dynamics.imu_frame import ImuMounting
from omniball_sim.physics.imu_sensor import ImuErrors, ImuModel
from omniball_sim.physics.simulator_records import GroundTruth

TOPIC = 'imu'

#: What the IMU measures from: the ground truth, slope angle and uphill heading [rad], and
#: the time.monotonic() of that state.
ImuSource = Callable[[], tuple[GroundTruth, float, float, float] | None]


class ImuPublisher:
    """Samples the simulated IMU at ``imu_rate`` and publishes it.

    :param node: the node that owns the publisher (and the timer).
    :param source: the truth to measure from (thread-safe), or None while there is none.
    :param values: the node's parameter values (imu_rate, imu_frame, imu_seed, the mounting
        and the noise).
    :param on_thread: sample on a thread of this object's instead of an executor timer.
    """

    def __init__(self, node: Node, source: ImuSource, values: dict[str, object],
                 on_thread: bool = False) -> None:
        self._node = node
        self._source = source
        rate = float(values['imu_rate'])
        self._period = 1.0 / rate
        self._model = ImuModel(ImuMounting.from_values(values), ImuErrors.from_values(values),
                               rate, int(values['imu_seed']))
        self._frame = str(values['imu_frame'])
        # Reliable, so that reliable and best-effort (sensor-data) readers both match.
        self._publisher = node.create_publisher(Imu, TOPIC, QoSProfile(depth=10))
        self._timer = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        if on_thread:
            self._thread = threading.Thread(target=self._run, daemon=True, name='imu')
            self._thread.start()
            show_to_os(self._thread)
        else:
            self._timer = node.create_timer(self._period, self.publish)

    @property
    def topic(self) -> str:
        return self._publisher.topic_name

    def publish(self) -> None:
        # Measured only for a reader, as a simulated sensor need not be: unread, a sample
        # would cost the process 6 % of a core (driver_node on its simulator: 32 % with
        # it, 26 % without). The next one averages over the whole time since the last.
        if not self._publisher.get_subscription_count():
            return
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

    def _run(self) -> None:
        """Sample once per period on the monotonic clock, as the physics runs.

        A period missed (the process descheduled) is skipped, not caught up in a burst:
        each sample averages over the time since the last anyway.
        """
        due = time.monotonic()
        while not self._stopping.wait(max(0.0, due - time.monotonic())):
            self.publish()
            due += self._period
            now = time.monotonic()
            if due < now:
                due = now + self._period

    def destroy(self) -> None:
        """Stop sampling (the thread joined), then remove the publisher."""
        if self._thread is not None:
            self._stopping.set()
            self._thread.join()
        else:
            self._node.destroy_timer(self._timer)
        self._node.destroy_publisher(self._publisher)
