"""The drive side of the CiA 402 objects.

What 0x6040, 0x60FF, 0x6060, 0x60C2 and the stop settings do to the drive's state machine
(:mod:`omniball_sim.firmware.cia402_state_machine`).

The state machine is pure logic; this module feeds it from the object dictionary: each
written controlword, target velocity or mode as it arrives, the stop settings (0x605A,
0x6084, 0x6085) whenever one changes and at each boot. A fault reset the controlword
achieves clears the fault's error (:mod:`omniball_sim.firmware.error_handling`).

Not thread-safe by itself, like the rest of the drive: its owner serialises every call.
"""

from __future__ import annotations

import logging
from typing import Callable

from omniball_common import cia402
from omniball_common.cia402 import State
from omniball_sim.firmware.cia402_state_machine import DeviceStateMachine, QuickStopOption
from omniball_sim.firmware.object_dictionary import DriveObjects

logger = logging.getLogger(__name__)

#: Objects whose write makes :meth:`DeviceControl.on_written` read all settings again.
STOP_SETTINGS = frozenset({cia402.QUICK_STOP_OPTION, cia402.PROFILE_DECELERATION,
                           cia402.QUICK_STOP_DECELERATION})


class DeviceControl:
    """The CiA 402 state machine of one drive, fed from its objects.

    :param objects: the drive's objects.
    :param fault_reset: called with the fault's error code when a fault reset succeeds.
    """

    def __init__(self, objects: DriveObjects, fault_reset: Callable[[int], None]) -> None:
        self._objects = objects
        self._fault_reset = fault_reset
        #: The state machine; a new one at power-on, power loss and NMT reset node.
        self.device = DeviceStateMachine()
        #: The quick-stop input is wiring, not state: it outlasts a restart.
        self._quick_stop_input = False

    def reset(self) -> None:
        """Reset as the drive restarts: NOT READY TO SWITCH ON.

        The drive restarts on power-on, power loss and NMT reset node.
        """
        self.device = DeviceStateMachine()
        self.device.quick_stop_input = self._quick_stop_input

    def set_quick_stop_input(self, asserted: bool) -> None:
        """Assert or release the drive's quick-stop input."""
        self._quick_stop_input = asserted
        self.device.set_quick_stop_input(asserted)

    def load_settings(self) -> None:
        """Stop settings, target velocity and mode from the objects (each boot)."""
        device, value = self.device, self._objects.value
        device.quick_stop_option = QuickStopOption(value(cia402.QUICK_STOP_OPTION))
        device.profile_deceleration = float(value(cia402.PROFILE_DECELERATION))
        device.quick_stop_deceleration = float(value(cia402.QUICK_STOP_DECELERATION))
        device.target_velocity = float(value(cia402.TARGET_VELOCITY))
        device.apply_mode(value(cia402.MODES_OF_OPERATION))
        self._load_interpolation_period()

    def on_written(self, index: int) -> None:
        """Act on a new value of ``index`` (any index; those not listed here are ignored)."""
        device, value = self.device, self._objects.value
        if index == cia402.CONTROLWORD:
            fault_code = device.fault_code if device.state is State.FAULT else None
            device.apply_controlword(value(cia402.CONTROLWORD))
            if fault_code is not None and device.state is not State.FAULT:
                logger.info('drive 0x%02X: fault 0x%04X reset', self._objects.node_id,
                            fault_code)
                self._fault_reset(fault_code)
        elif index == cia402.TARGET_VELOCITY:
            device.target_velocity = float(value(cia402.TARGET_VELOCITY))
        elif index == cia402.MODES_OF_OPERATION:
            device.apply_mode(value(cia402.MODES_OF_OPERATION))
        elif index in STOP_SETTINGS:
            self.load_settings()
        elif index == cia402.INTERPOLATION_TIME_PERIOD:
            self._load_interpolation_period()

    def _load_interpolation_period(self) -> None:
        """0x60C2 [s] to the state machine; 0 (take targets at once) without the object."""
        objects = self._objects
        if not objects.has(cia402.INTERPOLATION_TIME_PERIOD):
            return
        self.device.interpolation_period = cia402.interpolation_period_from(
            objects.value(cia402.INTERPOLATION_TIME_PERIOD, 1),
            objects.value(cia402.INTERPOLATION_TIME_PERIOD, 2))
