"""driver_lifecycle_node: driver_node as a managed (lifecycle) node.

The same node name, parameters, topics and services as driver_node; what runs when is up
to whoever drives its transitions (``ros2 lifecycle set /driver_node configure``, Nav2's
lifecycle manager, a launch file):

- configure: opens the bus (or starts the embedded simulator) and configures the drives;
  nothing is enabled, nothing moves. No drive answering, or one that cannot be driven, is
  a FAILURE with the reason in the log, and the node stays unconfigured;
- activate: enables the drives and takes setpoints;
- deactivate: quick stop and disable; setpoints are ignored, joint_states still go out;
- cleanup: closes the bus; shutdown, from any state: stops safely as cleanup does.
"""

from __future__ import annotations

import time

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from omniball_common.ros.process import run_nodes
from omniball_driver.controller.status import LinkState
from omniball_driver.ros.driver_node import DriverEndpoints

#: How often configure looks at the drives while they are being configured [s].
CONFIGURE_POLL = 0.05


class DriverLifecycleNode(DriverEndpoints, LifecycleNode):
    """The two roller drives, brought up and down by lifecycle transitions."""

    def __init__(self, **kwargs) -> None:
        LifecycleNode.__init__(self, 'driver_node', **kwargs)
        self.setup_driver()
        self.taking_setpoints = False

    def not_running(self) -> str:
        """Return the lifecycle state and the transition that leads on from it."""
        # rclpy has no public getter of the state; its own trigger_shutdown reads this one.
        state = self._state_machine.current_state[1]
        command = f'ros2 lifecycle set {self.get_fully_qualified_name()}'
        if state == 'unconfigured':
            return (f'unconfigured (lifecycle): configure the node next (`{command} '
                    'configure`), then activate it')
        if state == 'inactive':
            return f'inactive (lifecycle): activate the node next (`{command} activate`)'
        if state == 'finalized':
            return 'finalized (lifecycle): the node has shut down; start it again'
        return f'{state} (lifecycle): wait for the transition to end'

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        # Enabling is the activate transition's alone.
        self.open_driver(enable_on_start=False, auto_enable=False)
        problem = self._configured_or_why()
        if problem is None:
            self.get_logger().info('configured: both drives ready, none enabled')
            return TransitionCallbackReturn.SUCCESS
        self.get_logger().error(f'configure failed: {problem}')
        self.close_driver()
        return TransitionCallbackReturn.FAILURE

    def _configured_or_why(self) -> str | None:
        """Wait until every drive is configured; else why not.

        At once for a drive that cannot be driven, or when the configuration time is over (no
        answer).
        """
        p = self._params
        # An attempt at an absent drive takes the boot-up wait and an SDO read, each
        # boot_tries × boot_timeout; three attempts and the bus opening fit this.
        deadline = time.monotonic() + 3 * (2 * p['boot_tries'] * p['boot_timeout'] + 1.0)
        while True:
            status = self.controller.status()
            waiting = [drive for drive in status.drives if drive.link is not LinkState.OPERATIONAL]
            if not waiting:
                return None
            reasons = [f'node 0x{drive.node_id:02X} {drive.link.value}: {drive.problem}'
                       for drive in waiting]
            if any(drive.link is LinkState.INCOMPATIBLE for drive in waiting):
                return '; '.join(reasons)
            if time.monotonic() > deadline:
                bus = status.bus
                return '; '.join(reasons) + ('' if bus.connected else
                                             f'; bus: {bus.last_error}')
            time.sleep(CONFIGURE_POLL)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        accepted, message = self.controller.request_enable(True)
        if not accepted:
            self.get_logger().error(f'activate failed: {message}')
            return TransitionCallbackReturn.FAILURE
        self.taking_setpoints = True
        self.get_logger().info(f'active: {message}')
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.taking_setpoints = False
        zero = [0.0] * len(self.controller.status().drives)
        self.controller.set_velocity_setpoints(zero)
        self.controller.set_torque_offsets(zero)
        _, message = self.controller.request_enable(False)
        self.get_logger().info(f'inactive: {message}')
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.close_driver()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.taking_setpoints = False
        self.close_driver()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.taking_setpoints = False
        self.close_driver()
        return TransitionCallbackReturn.SUCCESS


def main(args: list[str] | None = None) -> None:
    run_nodes([DriverLifecycleNode], args)


if __name__ == '__main__':
    main()
