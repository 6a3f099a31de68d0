"""driver_node: roller setpoints → two CiA 402 drives over CAN → joint states.

Opens ``can_interface`` / ``can_channel`` (default SocketCAN can0). ``can_interface:
virtual`` runs the embedded simulator on purpose (launch ``sim:=true``), on an in-process
virtual CAN channel; the driver code is the same either way. When the bus cannot be opened:

- ``fallback_to_sim`` true (launch ``sim:=auto``): the simulator runs instead, and that must
  not pass for a robot. A WARN gives the reason before the emulated drives boot, repeats
  every 10 s, and every status of the node in /diagnostics is at least WARN, its message
  starting ``SIMULATED: no bus on can0 (reason)``. The topics keep their standard shape
  (frames are TF frames, not flags): joint_states and ``sim/ground_truth`` are marked by
  those statuses, among them the ``simulator`` status that compares odometry with the
  ground truth.
- ``fallback_to_sim`` false (``sim:=false``): each drive's status is ERROR ``no bus on can0
  (reason)``, the bus is retried with back-off, and the drives are configured and enabled
  once it opens.

Subscribes ``roller_setpoints`` (velocity), ``feedforward_torque`` and
``feedforward_hold_torque`` (effort), JointState matched by joint name; publishes
``joint_states`` once per SYNC (position, velocity, effort at the roller) and /diagnostics
once a second, and on the embedded simulator only also
``sim/ground_truth`` and the simulated IMU on ``imu`` at ``imu_rate``; services
``~/enable`` (std_srvs/SetBool) and ``~/reset_faults`` (std_srvs/Trigger). Names are
relative, so namespaces and remapping apply. CAN work runs on the controller's threads:
no callback here waits for the bus. With ``control_process`` true those threads, and the
embedded simulator, run in a process of their own (``omniball_driver.control_process``).

``max_roller_speed``, the frames and the embedded simulator's floor may change at run time;
the bus and drive configuration is read once at start, and a change is refused.
"""

from __future__ import annotations

import dataclasses
import threading
import time

from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.publisher import Publisher
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from omniball_common.joint_message import JOINT_NAMES
from omniball_common.parameter_spec import DRIVE_TRAIN_PARAMETERS, GEOMETRY_PARAMETERS, NODE_IDS
from omniball_common.ros import diagnostics
from omniball_common.ros.intra_process import IntraProcessPublisher, IntraProcessSubscription
from omniball_common.ros.parameters import DeclaredParameters
from omniball_common.ros.process import run_nodes
from omniball_driver.bus.connection import BusSettings, open_bus
from omniball_driver.bus.embedded_simulator import (EmbeddedSimulator, Simulation,
                                                    master_dictionary_file)
from omniball_driver.control_process.proxy import ControlProcess
from omniball_driver.control_process.remote_simulator import RemoteSimulator
from omniball_driver.controller.drive_controller import DriveController, drive_controller
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.controller.speed_limit import RollerSpeedLimit
from omniball_driver.drive.units import DriveUnits
from omniball_driver.errors import BusUnavailable
from omniball_driver.ros.driver_diagnostics import (bus_status, control_process_status,
                                                    drive_status, marked)
from omniball_driver.ros.driver_parameters import DRIVER_PARAMETERS, cross_check
from omniball_driver.ros.joint_state_feedback import FeedbackPublishing
from omniball_driver.ros.log_forwarding import ToNodeLogger
from omniball_driver.ros.setpoint_intake import Rejected, SetpointIntake
from omniball_driver.ros.sync_stamps import SyncStamps
from omniball_sim.physics.floor_features import FLOOR_FEATURE_NAMES, FloorLayout
from omniball_sim.robot.parameters import PLATFORM_NAMES, simulator_config_from
from omniball_sim.ros.ground_truth import TOPIC as GROUND_TRUTH_TOPIC
from omniball_sim.ros.ground_truth import OdometryCheck
from omniball_sim.ros.imu_publisher import ImuPublisher

#: The python-can interface that selects the embedded simulator.
VIRTUAL_INTERFACE = 'virtual'
#: How often the log repeats that the simulator runs in place of the bus [s].
SIMULATED_WARN_PERIOD = 10.0

#: Parameters that say what a unit means on the bus (what one increment, per mille or
#: node id is): one refused at start leaves the drives disabled, since the default could
#: turn a roller at another speed than commanded (a 10:1 gear driven as 4:1, 2.5× fast).
UNIT_PARAMETERS = frozenset(spec.name for spec in GEOMETRY_PARAMETERS + DRIVE_TRAIN_PARAMETERS
                            + (NODE_IDS,))


class DriverEndpoints(SetpointIntake, FeedbackPublishing):
    """What driver_node is, whichever node class carries it.

    Its parameters, topics, services and diagnostics, and the controller it opens and closes;
    the setpoint and torque callbacks are :class:`SetpointIntake`'s, the feedback callback
    :class:`FeedbackPublishing`'s.
    Mixed into a Node (:class:`DriverNode`) or a LifecycleNode (``driver_lifecycle_node``),
    which decides when :meth:`open_driver` and :meth:`close_driver` run.
    """

    def setup_driver(self) -> None:
        """Declare everything; no bus is opened yet."""
        self._log_forwarder = ToNodeLogger(self)
        self._params = DeclaredParameters(self, DRIVER_PARAMETERS, cross_check,
                                          on_change=self._reconfigure)
        p = self._params
        self._units = DriveUnits(p['encoder_increments_per_rev'], p['gear_ratio'],
                                 p['rated_torque'])
        self._rejected = {(topic, reason): 0 for topic in ('setpoints', 'torques', 'hold torques')
                          for reason in Rejected}
        #: When each (topic, reason) was last logged (monotonic): throttled apart, so that
        #: one kind of refusal cannot hide another in the log.
        self._refusal_logged: dict[tuple[str, Rejected], float] = {}
        self._torque_clamped = 0
        self._speed_limit = RollerSpeedLimit()
        #: Why the drives must not be enabled (a unit parameter refused at start), or None.
        self.unit_refusal = self._unit_refusal()
        self._closed = True
        #: Setpoints and torques go to the drives (a managed driver takes them when active).
        self.taking_setpoints = True
        #: ``SIMULATED: no bus on <channel> (reason)`` while the simulator runs because the
        #: bus did not open (fallback_to_sim), else None.
        self.fallback_reason: str | None = None
        self._next_fallback_warning = 0.0
        #: Why the bus did not open at start, until the controller has a reason of its own.
        self._open_error: str | None = None
        self._stamps: SyncStamps | None = None
        #: One set stamped and published at a time, so that they go out in stamp order.
        self._publishing = threading.Lock()

        intra_process = p['use_intra_process_comms']
        self._joint_states = IntraProcessPublisher(self, JointState, 'joint_states',
                                                   QoSProfile(depth=10), intra_process)
        self._ground_truth: Publisher | None = None
        self._ground_truth_msg = Odometry()
        self._diagnostics = diagnostics.DiagnosticsPublisher(self)
        #: The embedded simulator: here, or in the control process (control_process).
        self.simulator: EmbeddedSimulator | RemoteSimulator | None = None
        self._odometry_check: OdometryCheck | None = None
        #: The simulated robot's IMU (REP 145), while the embedded simulator runs.
        self._imu: ImuPublisher | None = None
        self.controller: DriveController | ControlProcess | None = None
        IntraProcessSubscription(self, JointState, 'roller_setpoints', self._on_setpoints,
                                 QoSProfile(depth=10), intra_process)
        IntraProcessSubscription(self, JointState, 'feedforward_torque', self._on_torques,
                                 QoSProfile(depth=10), intra_process)
        IntraProcessSubscription(self, JointState, 'feedforward_hold_torque',
                                 self._on_hold_torques, QoSProfile(depth=10), intra_process)
        self.create_service(SetBool, '~/enable', self._on_enable)
        self.create_service(Trigger, '~/reset_faults', self._on_reset_faults)
        self.create_timer(1.0, self._publish_diagnostics)

    def _unit_refusal(self) -> str | None:
        refused = sorted(self._params.refused_at_start & UNIT_PARAMETERS)
        if not refused:
            return None
        reasons = '; '.join(f'{name}: {self._params.start_refusals[name]}' for name in refused)
        reason = (f'not enabling: {", ".join(refused)} refused at start, and the default '
                  f'would change what a unit means ({reasons}); restart with valid values')
        self.get_logger().error(reason)
        return reason

    def open_driver(self, **overrides: object) -> None:
        """Open the bus (or start the simulator) and start the controller.

        The controller configures the drives; ``overrides`` replace ControllerSettings fields
        (enabling policy).
        """
        if self.unit_refusal:
            overrides = {**overrides, 'enable_on_start': False, 'auto_enable': False}
        self.controller = self._build_controller(overrides)
        # Each controller counts its SYNCs from 0.
        self._stamps = SyncStamps(lambda: self.get_clock().now().nanoseconds)
        self._closed = False
        self.controller.start()

    # -- bus and controller ---------------------------------------------------------------
    def _build_controller(self, overrides: dict[str, object]) -> DriveController | ControlProcess:
        p = self._params
        requested = BusSettings(p['can_interface'], p['can_channel'], p['can_bitrate'])
        bus, simulate = None, False
        self.fallback_reason = self._open_error = None
        if requested.interface == VIRTUAL_INTERFACE:
            self.get_logger().info('can_interface is virtual: running the embedded simulator')
            simulate = True
        else:
            try:
                bus = open_bus(requested)
            except BusUnavailable as error:
                self._open_error = str(error)
                if not p['fallback_to_sim']:
                    self.get_logger().error(
                        f'no bus on {requested.channel} ({error}); retrying with back-off, '
                        'the drives are configured once it opens (fallback_to_sim is false)')
                else:
                    self.fallback_reason = f'SIMULATED: no bus on {requested.channel} ({error})'
                    simulate = True
        if p['control_process']:
            if bus is not None:
                bus.shutdown()          # it opens: the control process opens its own
            return self._control_process(requested, simulate, overrides)
        description = str(requested)
        if simulate:
            self.simulator = EmbeddedSimulator(p['node_ids'], simulator_config_from(p.values),
                                               p['drive_eds'])
            self.simulator.robot.set_floor(FloorLayout.from_values(p.values))
            self._simulator_topics()
            description = f'embedded simulator (virtual channel {self.simulator.channel})'
            self.simulator.start()
            reopen = self.simulator.open_bus
            bus = reopen()
        else:
            def reopen():
                return open_bus(requested)
        settings = dataclasses.replace(self._controller_settings(description), **overrides)
        return drive_controller(bus, reopen, settings, self._on_feedback)

    def _control_process(self, requested: BusSettings, simulate: bool,
                         overrides: dict[str, object]) -> ControlProcess:
        """Return the controller in a process of its own, with the simulator if ``simulate``."""
        p = self._params
        simulation, description = None, str(requested)
        if simulate:
            simulation = Simulation(tuple(p['node_ids']), simulator_config_from(p.values),
                                    tuple(p['drive_eds']), FloorLayout.from_values(p.values))
            description = 'embedded simulator (in the control process)'
        settings = dataclasses.replace(self._controller_settings(description), **overrides)
        controller = ControlProcess(settings, None if simulate else requested, simulation,
                                    self._on_feedback, self._publish_diagnostics)
        if simulate:
            self.simulator = RemoteSimulator(controller)
            self._simulator_topics()
        return controller

    def _fallback_warning(self, where: str = '') -> str:
        return (f'{self.fallback_reason}: the embedded simulator runs in place of the robot'
                f'{where}; launch with sim:=false to wait for the bus, sim:=true to simulate '
                'on purpose')

    def _simulator_topics(self) -> None:
        """Publish the simulator's truth and IMU, and say why it runs.

        Before its drives are powered up: why the simulator runs is said first.
        """
        p = self._params
        # Published with each joint_states set (no timer of its own: one executor task per
        # SYNC, and truth and measurement share their instants).
        if self._ground_truth is None:
            self._ground_truth = self.create_publisher(Odometry, GROUND_TRUTH_TOPIC,
                                                       QoSProfile(depth=10))
        self._ground_truth_msg.header.frame_id = p['odom_frame']
        self._ground_truth_msg.child_frame_id = p['base_frame']
        self._odometry_check = OdometryCheck(self, self.simulator.robot.ground_truth,
                                             p['use_intra_process_comms'])
        # On a thread of its own, off the executor that takes the setpoints (up to 1 kHz):
        # a 200 Hz timer there delays them.
        self._imu = ImuPublisher(self, self.simulator.robot.imu_truth, p.values,
                                 on_thread=True)
        if self.fallback_reason:
            self.get_logger().warn(self._fallback_warning(
                f' (virtual CAN channel {self.simulator.channel})'))
            self._next_fallback_warning = time.monotonic() + SIMULATED_WARN_PERIOD

    def _controller_settings(self, description: str) -> ControllerSettings:
        p = self._params
        return ControllerSettings(
            units=self._units, node_ids=tuple(p['node_ids']), control_rate=p['control_rate'],
            velocity_mode=p['velocity_mode'], bitrate=p['can_bitrate'],
            setpoint_timeout=p['setpoint_timeout'],
            heartbeat_period=p['heartbeat_period'], heartbeat_timeout=p['heartbeat_timeout'],
            master_node_id=p['master_node_id'], master_timeout=p['master_timeout'],
            sdo_timeout=p['boot_timeout'], sdo_tries=p['boot_tries'],
            enable_on_start=p['enable_on_start'],
            auto_enable=p['auto_enable'], can_log_file=p['can_log_file'],
            can_channel=self.simulator.channel if self.simulator else p['can_channel'],
            bus_description=description,
            drive_eds=tuple(master_dictionary_file(entry) for entry in p['drive_eds']),
            require_master_watch=p['require_master_watch'],
            control_thread_priority=p['control_thread_priority'])

    def _reconfigure(self, changed: set[str]) -> None:
        """Apply what may change at run time besides max_roller_speed, read at every setpoint.

        That is the floor under the embedded simulator's robot (slope, friction, an obstacle, a
        low-friction patch) and the frames of its ground truth.
        """
        p = self._params
        if changed & PLATFORM_NAMES and self.simulator is not None:
            self.simulator.robot.set_platform(simulator_config_from(p.values).platform)
        if changed & FLOOR_FEATURE_NAMES and self.simulator is not None:
            self.simulator.robot.set_floor(FloorLayout.from_values(p.values))
        if changed & {'odom_frame', 'base_frame'}:
            self._ground_truth_msg.header.frame_id = p['odom_frame']
            self._ground_truth_msg.child_frame_id = p['base_frame']

    # -- commands -------------------------------------------------------------------------
    def _on_enable(self, request: SetBool.Request, response: SetBool.Response
                   ) -> SetBool.Response:
        if self._closed or not self.taking_setpoints:
            response.success, response.message = False, self.not_running()
            return response
        if request.data and self.unit_refusal:
            response.success, response.message = False, self.unit_refusal
            self.get_logger().warn(f'~/enable true: {response.message}')
            return response
        response.success, response.message = self.controller.request_enable(request.data)
        # rclpy ties one severity to each logging call site: two calls, not one.
        if response.success:
            self.get_logger().info(f'~/enable {request.data}: {response.message}')
        else:
            self.get_logger().warn(f'~/enable {request.data}: {response.message}')
        return response

    def _on_reset_faults(self, request: Trigger.Request, response: Trigger.Response
                         ) -> Trigger.Response:
        if self._closed:
            response.success, response.message = False, self.not_running()
            return response
        response.success, response.message = self.controller.reset_faults()
        self.get_logger().info(f'~/reset_faults: {response.message}')
        return response

    # -- diagnostics ----------------------------------------------------------------------
    def not_running(self) -> str:
        """Why commands are refused now (the managed driver says its lifecycle state)."""
        return 'the driver is stopped'

    def _publish_diagnostics(self) -> None:
        prefix = self.get_fully_qualified_name()
        if self._closed:
            self._diagnostics.publish([diagnostics.status(
                f'{prefix}: CAN bus', diagnostics.OK, self.not_running(), {})])
            return
        status = self.controller.status()
        statuses = [drive_status(prefix, name, drive, status,
                                 self._params['require_master_watch'])
                    for name, drive in zip(JOINT_NAMES, status.drives)]
        if not status.bus.connected:
            reason = status.bus.last_error or self._open_error or 'not opened yet'
            channel = self.simulator.channel if self.simulator else self._params['can_channel']
            no_bus = f'no bus on {channel} ({reason})'
            statuses = [marked(drive, diagnostics.ERROR, no_bus) for drive in statuses]
        statuses.append(bus_status(prefix, status, self.simulator is not None,
                                   self._torque_clamped, self._rejected, self.unit_refusal))
        if isinstance(self.controller, ControlProcess):
            statuses.append(control_process_status(prefix, self.controller))
        if self._odometry_check is not None:
            statuses.append(self._odometry_check.status(f'{prefix}: simulator'))
        if self.fallback_reason:
            statuses = [marked(each, diagnostics.WARN, self.fallback_reason)
                        for each in statuses]
            now = time.monotonic()
            if now >= self._next_fallback_warning:
                self.get_logger().warn(self._fallback_warning())
                self._next_fallback_warning = now + SIMULATED_WARN_PERIOD
        self._diagnostics.publish(statuses)

    def close_driver(self) -> None:
        """Zero, disable, NMT pre-operational, bus shut down; then the simulator. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self.fallback_reason = None
        self.controller.stop()
        if self._imu is not None:
            self._imu.destroy()
            self._imu = None
        if self.simulator is not None:
            if isinstance(self.simulator, EmbeddedSimulator):
                self.simulator.stop()   # the control process stopped its own
            self.simulator = None
            self._odometry_check = None

    def stop_safely(self) -> None:
        """Stop the drives safely: what the process does at its end (SIGINT, SIGTERM)."""
        self.close_driver()

    def destroy_node(self) -> None:
        self.stop_safely()
        self._log_forwarder.close()
        super().destroy_node()


class DriverNode(DriverEndpoints, Node):
    """The two roller drives on CAN (or the embedded simulator) as a ROS 2 node.

    It runs from the moment it is made.
    """

    def __init__(self, **kwargs) -> None:
        Node.__init__(self, 'driver_node', **kwargs)
        self.setup_driver()
        self.open_driver()


def main(args: list[str] | None = None) -> None:
    run_nodes([DriverNode], args)


if __name__ == '__main__':
    main()
