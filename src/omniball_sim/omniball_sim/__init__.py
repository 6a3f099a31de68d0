"""Virtual CAN simulator of the omniball robot.

Emulated CiA 402 drives over DC motor and platform physics, plus the validation that
reproduces the paper's figures. Its folders, from the bottom up (a module imports only from
its own folder and the ones below it; tests/test_package_layout.py holds it):

- ``firmware/`` and ``physics/``, side by side, neither importing the other: the emulated
  drive's firmware parts (NMT, SDO, PDO, the CiA 402 state machine, its errors, the
  objects it computes) and the plant (DC motor, the drives' velocity loop, the platform,
  floor features, the IMU);
- ``robot/``: both drives on a python-can bus over one platform (:class:`VirtualRobot`),
  the simulator's parameters and catalogues of malformed frames;
- ``validation/``: the paper's figures and the report;
- ``ros/``: sim_node (the only place that imports rclpy).
"""

from omniball_sim.firmware.emulated_drive import EmulatedDrive
from omniball_sim.physics.platform_simulator import PlatformSimulator
from omniball_sim.physics.simulator_records import GroundTruth, SimulatorConfig
from omniball_sim.robot.virtual_robot import VirtualRobot

__all__ = ['EmulatedDrive', 'GroundTruth', 'PlatformSimulator', 'SimulatorConfig',
           'VirtualRobot']
