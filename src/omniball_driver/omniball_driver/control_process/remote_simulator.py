"""The embedded simulator in the control process, as driver_node sees it from its own.

driver_node publishes the simulator's ground truth and IMU and compares odometry with the
truth; with ``control_process`` true the emulated robot runs in the control process. Its
ground truth comes with each feedback set; the IMU's truth, wanted only while /imu has a
reader, and changes of the floor go over the command connection. While no control process
answers (between one ending and the next starting) there is no IMU truth: None, as from a
robot powered down.
"""

from __future__ import annotations

import logging

from omniball_driver.control_process.proxy import ControlProcess

logger = logging.getLogger(__name__)


class RemoteRobot:
    """What driver_node uses of a VirtualRobot, answered by the control process's.

    :param controller: the control process.
    """

    def __init__(self, controller: ControlProcess) -> None:
        self._controller = controller

    def _ask(self, command: str, *arguments: object) -> object | None:
        try:
            return self._controller.ask_simulator(command, *arguments)
        except RuntimeError:
            return None

    def ground_truth(self):
        """Return the ground truth at the last SYNC (it comes with each feedback set)."""
        return self._controller.ground_truth

    def imu_truth(self):
        """Return what the IMU measures from, or None without a control process."""
        return self._ask('imu_truth')

    def set_floor(self, layout) -> None:
        """Lay the obstacle and the patch, here and for each later control process."""
        self._controller.keep_for_the_next(floor=layout)
        self._change('set_floor', layout, 'floor')

    def set_platform(self, platform) -> None:
        """Change the platform parameters (slope, masses), for each later one too."""
        self._controller.keep_for_the_next(platform=platform)
        self._change('set_platform', platform, 'platform')

    def _change(self, command: str, value: object, what: str) -> None:
        try:
            self._controller.ask_simulator(command, value)
        except RuntimeError as error:
            logger.warning('%s not changed in the running simulator: %s', what, error)


class RemoteSimulator:
    """The embedded simulator the control process runs: its robot, and its channel's name.

    It starts and stops with each control process.
    """

    channel = 'in the control process'

    def __init__(self, controller: ControlProcess) -> None:
        self.robot = RemoteRobot(controller)
