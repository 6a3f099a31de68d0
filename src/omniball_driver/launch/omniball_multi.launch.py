"""Several omniball robots in one ROS domain, each suite under its own namespace.

    ros2 launch omniball_driver omniball_multi.launch.py robots:=r1,r2,r3 sim:=true
    ros2 launch omniball_driver omniball_multi.launch.py robots:=left,right \
        can_channels:=can0,can1 sim:=false

Each robot runs omniball.launch.py with namespace ``<robot>``: its topics, services and
/diagnostics status names carry it, and with ``sim:=true`` each has a simulator of its own
and needs no channel (any number of robots); otherwise each needs one of ``can_channels``.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription, OpaqueFunction
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration


def _robots(context):
    def argument(name):
        return LaunchConfiguration(name).perform(context)

    robots = [name.strip() for name in argument('robots').split(',') if name.strip()]
    channels = [name.strip() for name in argument('can_channels').split(',') if name.strip()]
    sim = argument('sim')
    if sim != 'true' and len(channels) < len(robots):
        raise ValueError(f'can_channels names {len(channels)} channels for {len(robots)} '
                         'robots (with sim:=true none is needed)')
    suite = os.path.join(get_package_share_directory('omniball_driver'), 'launch',
                         'omniball.launch.py')
    includes = []
    for position, robot in enumerate(robots):
        arguments = {'namespace': robot, 'sim': sim, 'config': argument('config')}
        # A simulated robot's bus is its simulator's own channel: can_channel is not read.
        if position < len(channels):
            arguments['can_channel'] = channels[position]
        includes.append(IncludeLaunchDescription(PythonLaunchDescriptionSource(suite),
                                                 launch_arguments=arguments.items()))
    return includes


def generate_launch_description():
    shared_config = os.path.join(get_package_share_directory('omniball_driver'), 'config',
                                 'omniball.yaml')
    return LaunchDescription([
        DeclareLaunchArgument('robots', default_value='robot1,robot2',
                              description='comma-separated namespaces, one per robot'),
        DeclareLaunchArgument('can_channels', default_value='can0,can1',
                              description='comma-separated SocketCAN channels, in robot order'),
        DeclareLaunchArgument('sim', default_value='auto', choices=['auto', 'true', 'false'],
                              description='as omniball.launch.py, for every robot: true each '
                              'on a simulator of its own, false on its bus only, auto the bus '
                              'or, loudly, the simulator'),
        DeclareLaunchArgument('config', default_value=shared_config,
                              description='parameter file shared by every node of every robot'),
        OpaqueFunction(function=_robots),
    ])
