"""bringup: the whole suite in one process.

cmd_vel_node, driver_node and dynamics_node on one single-threaded executor, with the
shared parameter file. On a machine without a CAN bus the driver falls back to its embedded
simulator, so this runs anywhere, and says so (a WARN every 10 s, every driver status
"SIMULATED: no bus on can0 (reason)"); ``can_interface:=virtual`` runs the simulator on
purpose, ``fallback_to_sim:=false`` waits for the bus.

    ros2 run omniball_driver bringup --ros-args -p can_interface:=virtual
    ros2 run omniball_driver bringup --ros-args -p fallback_to_sim:=false \
        -p can_channel:=can1 -r __ns:=/robot1
"""

from __future__ import annotations

import sys

from omniball_common.ros.process import checked_arguments, run_nodes
from omniball_driver.ros.driver_node import DriverNode
from omniball_driver.shared_config import with_shared_config
from omniball_dynamics.ros.dynamics_node import DynamicsNode
from omniball_kinematics.ros.cmd_vel_node import CmdVelNode

SUITE = (CmdVelNode, DriverNode, DynamicsNode)


def main(args: list[str] | None = None) -> None:
    # Checked before the shared config is put in, which would hide --help after --ros-args.
    arguments = checked_arguments(sys.argv if args is None else args,
                                  'bringup: cmd_vel_node, driver_node and dynamics_node in one '
                                  'process',
                                  'Without --params-file, the shared omniball.yaml.')
    run_nodes(SUITE, with_shared_config(arguments))


if __name__ == '__main__':
    main()
