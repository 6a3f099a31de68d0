"""sim_node: the two emulated CiA 402 drives and the platform physics on a real CAN bus.

Opens ``can_interface``/``can_channel`` (e.g. socketcan vcan0) and puts the emulated drives
on it, so that driver_node can run against them in another process as against hardware.
Each drive loads the EDS ``drive_eds`` names for it (a shipped dictionary or a file).
Publishes ``sim/ground_truth`` (nav_msgs/Odometry, ``odom_frame`` → ``base_frame``) at
``ground_truth_rate``, the platform's IMU on ``imu`` (sensor_msgs/Imu, REP 145) at
``imu_rate``, and /diagnostics once a second. An obstacle and a low-friction patch make the
ball slip on purpose (:mod:`omniball_sim.physics.floor_features`). If the bus cannot be opened, or
the emulated drives cannot run a dictionary ``drive_eds`` names, the node stays up, reports why,
and retries every :data:`BUS_RETRY_PERIOD` seconds.

The floor under the robot (slope, rolling resistance, traction, obstacle and patch),
``ground_truth_rate`` and the frames may change at run time, as their specs say; every
other parameter is read once at start, and a change is refused with the reason.
"""

from __future__ import annotations

import os

import can
from rclpy.node import Node

from omniball_common.ros import diagnostics
from omniball_common.ros.parameters import DeclaredParameters
from omniball_common.ros.process import run_nodes

from omniball_sim.firmware.eds_files import DriveEdsError
from omniball_sim.physics.floor_features import (FLOOR_FEATURE_NAMES, FLOOR_FEATURE_PARAMETERS,
                                                 FloorLayout)
from omniball_sim.physics.imu_sensor import IMU_SENSOR_PARAMETERS
from omniball_sim.physics.simulator_records import GroundTruth
from omniball_sim.robot.parameters import SIM_NODE_PARAMETERS as BUS_AND_PHYSICS_PARAMETERS
from omniball_sim.robot.parameters import PLATFORM_NAMES, simulator_config_from
from omniball_sim.robot.virtual_robot import VirtualRobot
from omniball_sim.ros.ground_truth import GroundTruthPublisher
from omniball_sim.ros.imu_publisher import ImuPublisher

#: Seconds between attempts to open a bus that would not open.
BUS_RETRY_PERIOD = 2.0
#: sim_node's table: the bus and the physics, then the IMU and the floor's features.
SIM_NODE_PARAMETERS = (BUS_AND_PHYSICS_PARAMETERS + IMU_SENSOR_PARAMETERS +
                       FLOOR_FEATURE_PARAMETERS)


class SimNode(Node):
    """Hosts a VirtualRobot on a python-can bus given by parameters."""

    def __init__(self, **kwargs) -> None:
        super().__init__('sim_node', **kwargs)
        self._robot: VirtualRobot | None = None
        self._bus: can.BusABC | None = None
        self._bus_error = 'not opened yet'
        self._params = DeclaredParameters(self, SIM_NODE_PARAMETERS, on_change=self._reconfigure)
        p = self._params
        self._ground_truth = GroundTruthPublisher(self, self._truth, p['ground_truth_rate'],
                                                  p['odom_frame'], p['base_frame'])
        self._imu = ImuPublisher(self, self._imu_truth, p.values)
        self._diagnostics = diagnostics.DiagnosticsPublisher(self)
        self._retry_timer = self.create_timer(BUS_RETRY_PERIOD, self._open_bus)
        self.create_timer(1.0, self._publish_diagnostics)
        self._open_bus()

    # -- bus ------------------------------------------------------------------------------
    def _open_bus(self) -> None:
        if self._robot is not None:
            return
        p = self._params
        try:
            bus = can.Bus(interface=p['can_interface'], channel=p['can_channel'],
                          bitrate=p['can_bitrate'])
        except (can.CanError, OSError, ValueError, ImportError) as error:
            reason = f'{type(error).__name__}: {error}'
            if reason != self._bus_error:
                self.get_logger().error(
                    f'cannot open {p["can_interface"]} {p["can_channel"]} ({reason}); '
                    f'retrying every {BUS_RETRY_PERIOD} s')
            self._bus_error = reason
            return
        try:
            robot = VirtualRobot(bus, tuple(p['node_ids']),
                                 config=simulator_config_from(self._params.values),
                                 drive_eds=p['drive_eds'])
        except DriveEdsError as error:
            bus.shutdown()
            reason = str(error)
            if reason != self._bus_error:
                self.get_logger().error(f'{reason}; retrying every {BUS_RETRY_PERIOD} s')
            self._bus_error = reason
            return
        robot.set_floor(FloorLayout.from_values(p.values))
        robot.start()
        self._bus, self._robot = bus, robot
        self._bus_error = ''
        self.destroy_timer(self._retry_timer)
        dictionaries = ', '.join(os.path.basename(robot.drive(node_id).eds)
                                 for node_id in robot.node_ids)
        self.get_logger().info(
            f'emulated drives {tuple(p["node_ids"])} ({dictionaries}) on '
            f'{p["can_interface"]} {p["can_channel"]}; ground truth on '
            f'{self._ground_truth.topic}, imu on {self._imu.topic} at {p["imu_rate"]} Hz')

    def _truth(self) -> GroundTruth | None:
        robot = self._robot
        return robot.ground_truth() if robot is not None else None

    def _imu_truth(self) -> tuple[GroundTruth, float, float, float] | None:
        robot = self._robot
        return robot.imu_truth() if robot is not None else None

    @property
    def robot(self) -> VirtualRobot | None:
        """The emulated robot once the bus is open (for tests and fault injection)."""
        return self._robot

    # -- parameters -----------------------------------------------------------------------
    def _reconfigure(self, changed: set[str]) -> None:
        p = self._params
        if changed & PLATFORM_NAMES and self._robot is not None:
            self._robot.set_platform(simulator_config_from(p.values).platform)
        if changed & FLOOR_FEATURE_NAMES and self._robot is not None:
            self._robot.set_floor(FloorLayout.from_values(p.values))
        if 'ground_truth_rate' in changed:
            self._ground_truth.set_rate(p['ground_truth_rate'])
        if changed & {'odom_frame', 'base_frame'}:
            self._ground_truth.set_frames(p['odom_frame'], p['base_frame'])

    # -- diagnostics ----------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        robot = self._robot
        name = f'{self.get_fully_qualified_name()}: emulated drives'
        if robot is None:
            status = diagnostics.status(name, diagnostics.ERROR,
                                        f'bus not open: {self._bus_error}', {})
            self._diagnostics.publish([status])
            return
        values: dict[str, object] = {}
        with robot.locked():
            for node_id in robot.node_ids:
                drive = robot.drive(node_id)
                values[f'node {node_id} EDS'] = os.path.basename(drive.eds)
                values[f'node {node_id} NMT'] = drive.nmt_state
                values[f'node {node_id} CiA 402'] = drive.device.state.value
            truth = robot.simulator.ground_truth()
        for reason, count in robot.rejected_frames().items():
            values[f'frames ignored: {reason}'] = count
        values['slipping'] = truth.slipping
        values['ball stuck'] = truth.ball_stuck
        values['traction margin'] = truth.traction_margin
        level, message = diagnostics.OK, 'running'
        if truth.slipping or truth.ball_stuck:
            level, message = diagnostics.WARN, 'ball stuck' if truth.ball_stuck else 'slipping'
        self._diagnostics.publish([diagnostics.status(name, level, message, values)])

    def stop_safely(self) -> None:
        """Power the emulated drives down and close the bus."""
        robot, bus = self._robot, self._bus
        self._robot = self._bus = None
        if robot is not None:
            robot.stop()
        if bus is not None:
            bus.shutdown()

    def destroy_node(self) -> None:
        self.stop_safely()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_nodes([SimNode], args)


if __name__ == '__main__':
    main()
