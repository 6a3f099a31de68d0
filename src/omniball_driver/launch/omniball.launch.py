"""The omniball suite, one process per node, as a full ROS 2 Jazzy install runs it.

    ros2 launch omniball_driver omniball.launch.py sim:=false            # CAN bus can0
    ros2 launch omniball_driver omniball.launch.py sim:=true             # the simulator
    ros2 launch omniball_driver omniball.launch.py sim:=false can_channel:=can1 namespace:=robot1
    ros2 launch omniball_driver omniball.launch.py config:=/path/to/my_robot.yaml
    ros2 launch omniball_driver omniball.launch.py sim:=true managed:=true  # lifecycle driver
    ros2 launch omniball_driver omniball.launch.py sim:=true slip:=obstacle  # the ball slips

``sim`` says what the driver runs on: ``false`` the CAN bus only (no bus: ERROR, retried
until it opens), ``true`` the embedded simulator on purpose, ``auto`` (the default) the bus,
or the simulator when the bus does not open, loudly (a WARN every 10 s, every driver status
WARN "SIMULATED: no bus on can0 (reason)"). On the bus (``auto``, ``false``) the driver's
controller runs in a process of its own (``control_process``), its control thread at
SCHED_FIFO 50 where allowed (``control_thread_priority``). Where robot_state_publisher is
installed it runs too, with the robot description made from the same parameter file
(roller and ball sizes, roller angle).

``slip`` (``none``, ``obstacle``, ``patch``) puts a wall or a low-friction patch on the
simulator's floor, on the demo path's first leg, and turns on ``use_imu`` so that
dynamics_node measures the slip (:mod:`omniball_driver.demo.slip_scenarios`); the floor is the
simulator's, so on a real bus only ``use_imu`` changes.
"""

import os

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from omniball_driver.demo.slip_scenarios import SLIP_SCENARIOS
from omniball_driver.tools.robot_description import Dimensions, robot_description

#: The driver's parameters for each ``sim`` choice: ``true`` selects the simulator's
#: interface; ``auto`` and ``false`` keep the bus, with or without the fallback. On a bus
#: the controller runs in a process of its own with its control thread at SCHED_FIFO 50
#: where the system allows it (a WARN where not), as ros2_control's controller manager
#: asks for its loop: measured with the drives apart from the driver, SYNC p99 0.14-0.22
#: ms at 200 Hz, idle or loaded; with the priority but the controller in the node's
#: process, the process stalled 0.33 s at start, twice in one bench of two, and the drives
#: stopped (doc/benchmarks.md).
ON_A_BUS = {'control_process': True, 'control_thread_priority': 50}
SIM_OVERRIDES = {
    'auto': {'fallback_to_sim': True, **ON_A_BUS},
    'true': {'can_interface': 'virtual'},
    'false': {'fallback_to_sim': False, **ON_A_BUS},
}
#: The driver as a managed node (``managed:=true``): brought up by lifecycle transitions.
MANAGED_DRIVER = 'driver_lifecycle_node'
#: (package, executable) of every node the suite runs; the tests read this table.
SUITE_NODES = (
    ('omniball_kinematics', 'cmd_vel_node'),
    ('omniball_driver', 'driver_node'),
    ('omniball_dynamics', 'dynamics_node'),
)


def _nodes(context):
    def argument(name):
        return LaunchConfiguration(name).perform(context)

    def flag(name):
        return argument(name).lower() in ('true', '1', 'yes')

    overrides = {'can_channel': argument('can_channel'), **SIM_OVERRIDES[argument('sim')],
                 **SLIP_SCENARIOS[argument('slip')]}
    nodes = [
        Node(package=package, name=executable,
             executable=MANAGED_DRIVER if flag('managed') and executable == 'driver_node'
             else executable,
             namespace=argument('namespace'), output='screen', emulate_tty=True,
             parameters=[argument('config'), overrides])
        for package, executable in SUITE_NODES
    ]
    try:
        get_package_share_directory('robot_state_publisher')
    except PackageNotFoundError:
        return nodes
    description = robot_description(Dimensions.from_parameter_file(argument('config')),
                                    os.path.basename(argument('config')))
    return nodes + [Node(package='robot_state_publisher', executable='robot_state_publisher',
                         namespace=argument('namespace'), output='screen',
                         parameters=[{'robot_description': description}])]


def generate_launch_description():
    shared_config = os.path.join(get_package_share_directory('omniball_driver'), 'config',
                                 'omniball.yaml')
    return LaunchDescription([
        DeclareLaunchArgument('config', default_value=shared_config,
                              description='parameter file shared by every node'),
        DeclareLaunchArgument('can_channel', default_value='can0',
                              description='SocketCAN channel of the two drives'),
        DeclareLaunchArgument('sim', default_value='auto', choices=list(SIM_OVERRIDES),
                              description='false: the CAN bus only, retried until it opens; '
                              'true: the embedded simulator; auto: the bus, or the simulator '
                              'when it does not open (a WARN every 10 s, diagnostics WARN)'),
        DeclareLaunchArgument('slip', default_value='none', choices=list(SLIP_SCENARIOS),
                              description='make the simulated ball slip on the demo path: '
                              'obstacle (a wall at x = 1 m) or patch (mu_T 0.05 from x = '
                              '-0.5 to 0.5 m); use_imu on to measure it'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace for every node and topic'),
        DeclareLaunchArgument('managed', default_value='false',
                              description='true: the driver is a lifecycle node, brought up '
                              'by `ros2 lifecycle set /driver_node configure` then activate'),
        OpaqueFunction(function=_nodes),
    ])
