"""driver_node's publishing of the drives' feedback: joint_states, and the simulator's truth.

Each complete set of the drives' TPDOs goes out as one joint_states message stamped at its
SYNC (:class:`~omniball_driver.ros.sync_stamps.SyncStamps`); on the embedded simulator the
ground truth follows it, at the same instant.
"""

from __future__ import annotations

from rclpy.time import Time
from sensor_msgs.msg import JointState

from omniball_common.joint_message import JOINT_NAMES
from omniball_driver.controller.status import Feedback
from omniball_sim.ros.ground_truth import fill_odometry


class FeedbackPublishing:
    """The controller's feedback callback of driver_node.

    Mixed into :class:`~omniball_driver.ros.driver_node.DriverEndpoints`, which makes the
    publishers, the stamps and the lock that keeps the sets in stamp order.
    """

    def _on_feedback(self, feedback: Feedback) -> None:
        """Publish joint_states, then the simulator's truth (controller thread, once per TPDO set).

        Published from the controller thread itself (rclpy publishers are thread-safe):
        the measurement goes out the moment it is complete, without waking the executor.
        """
        if self._closed:
            return
        with self._publishing:
            # Stamped when the drives sampled it, at its SYNC: a set completed late (the
            # process was descheduled) still says when the rollers stood where it says.
            stamp = self._stamps.stamp(feedback.sync, feedback.sync_time)
            if stamp is None:
                # The control thread hands over an incomplete set after sending the next
                # SYNC; descheduled there, the next set can overtake it. The newer positions
                # already went out: this one would take them back in time.
                self.get_logger().warn(
                    f'joint_states: the set of SYNC {feedback.sync} came after a newer one: '
                    'not published (it would go out of order)', throttle_duration_sec=1.0)
                return
            present = [(name, joint) for name, joint in zip(JOINT_NAMES, feedback.joints)
                       if joint is not None]
            if present:
                # A lost drive leaves its joint out rather than reporting a stale value. A new
                # message each time: the dynamics node of this process is handed this object.
                msg = JointState(name=[name for name, _ in present])
                msg.header.stamp = Time(nanoseconds=stamp,
                                        clock_type=self.get_clock().clock_type).to_msg()
                msg.position = [joint.position for _, joint in present]
                msg.velocity = [joint.velocity for _, joint in present]
                msg.effort = [joint.effort for _, joint in present]
                self._joint_states.publish(msg)
        # Built only for a listener: the truth is a test and demo aid, not for the robot.
        if self._ground_truth is not None and self._ground_truth.get_subscription_count():
            now = self.simulator.robot.ground_truth() if self.simulator is not None else None
            if now is None:
                return                  # the simulator is gone, or has not started
            truth = self._ground_truth_msg
            fill_odometry(truth, now)
            truth.header.stamp = self.get_clock().now().to_msg()
            self._ground_truth.publish(truth)
