"""Driver for the two CANopen CiA 402 roller drives, with the simulator as fallback.

Its folders, from the bottom up; a module imports only from its own folder and the ones
below it (tests/test_package_layout.py holds it):

- the root: the error tree, CANopen's fault codes, where the shared parameter file is;
- ``drive/``: one drive: its link (SDO, PDO, NMT), its configuration, what its dictionary
  offers, the CiA 402 stepper that walks it to OPERATION ENABLED, its units;
- ``bus/``: the network: opening it, its statistics and frame log, which frames the master
  expects, the nodes it has heard, the embedded simulator as a bus;
- ``controller/``: both drives as one machine: the facade :class:`DriveController` over the
  drive table, control loop, watchdogs, stop policy, feedback assembly, supervisor, bus
  health, settings and status;
- ``demo/`` and ``tools/``: the demo's path bookkeeping; check_drives and robot_description;
- ``ros/``: the rclpy nodes and launch helpers (the only place that imports rclpy).
"""

from omniball_driver.controller.drive_controller import DriveController
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.controller.status import ControllerStatus, Feedback, LinkState
from omniball_driver.errors import BootError, BusUnavailable, DriverError, SdoAbort, SdoFailure

__all__ = ['BootError', 'BusUnavailable', 'ControllerSettings', 'ControllerStatus',
           'DriveController', 'DriverError', 'Feedback', 'LinkState', 'SdoAbort',
           'SdoFailure']
