"""The objects an emulated drive computes when they are read instead of storing them.

Statusword, mode display, position, velocity and torque actual, error code and error
register, computed when read by SDO or TPDO. canopen asks :meth:`LiveObjects.read` before
its data store.

Not thread-safe by itself, like the rest of the drive: its owner serialises every call.
"""

from __future__ import annotations

from typing import Callable

from canopen import objectdictionary

from omniball_common import cia301, cia402
from omniball_sim.firmware.device_control import DeviceControl
from omniball_sim.firmware.error_handling import DriveErrors
from omniball_sim.firmware.motor_coupling import MotorCoupling


class LiveObjects:
    """The computed objects of one drive, from its parts.

    :param control: the CiA 402 state machine (statusword, mode display, fault code).
    :param coupling: the physics (position, velocity, torque, current limit).
    :param errors: the active errors (error code, error register).
    """

    def __init__(self, control: DeviceControl, coupling: MotorCoupling,
                 errors: DriveErrors) -> None:
        self._control = control
        self._coupling = coupling
        self._errors = errors
        self._readers: dict[int, Callable[[objectdictionary.ODVariable], int]] = {
            cia402.STATUSWORD: lambda od: self.statusword(),
            cia402.MODES_OF_OPERATION_DISPLAY: lambda od: control.device.mode_display,
            cia402.POSITION_ACTUAL: lambda od: coupling.position_actual(),
            cia402.VELOCITY_ACTUAL: coupling.velocity_actual,
            cia402.TORQUE_ACTUAL: coupling.torque_actual,
            cia402.ERROR_CODE: lambda od: errors.error_code(control.device),
            cia301.ERROR_REGISTER: lambda od: errors.error_register,
        }

    def statusword(self) -> int:
        """0x6041 for the current state and motion."""
        return self._control.device.statusword(self._coupling.velocity_increments,
                                               self._coupling.current_limited)

    def read(self, index: int, subindex: int, od: objectdictionary.ODVariable) -> int | None:
        """Answer canopen's read callback: a computed object's value, None for a stored one."""
        reader = self._readers.get(index)
        return reader(od) if reader is not None else None
