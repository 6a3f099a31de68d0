"""The errors of one emulated drive.

The error register 0x1001, the error code 0x603F, the EMCY producer and the reaction to losing
the master (abort connection option 0x6007).

An error is active from its report until it is cleared: a fault until its reset, a lost
master until it is heard again. Each report sends an EMCY with the code and the error
register of everything active; the last clear sends the error reset EMCY (code 0x0000,
register 0). EMCY goes out only in PRE-OPERATIONAL and OPERATIONAL, the NMT states that
allow it (CiA 301); the register and 0x603F follow the errors in every state.

Not thread-safe by itself, like the rest of the drive: its owner serialises every call.
"""

from __future__ import annotations

from typing import Iterable

from omniball_common import cia402
from omniball_common.cia402 import State
from omniball_sim.firmware.cia402_state_machine import AbortConnectionOption, DeviceStateMachine
from omniball_sim.firmware.nmt_protocol import OPERATIONAL, PRE_OPERATIONAL
from omniball_sim.firmware.object_dictionary import DriveObjects

EMCY_ERROR_RESET = 0x0000

# Error register 0x1001 bits (CiA 301 Table 47), chosen from the error code class.
ERROR_REGISTER_GENERIC = 1 << 0
ERROR_REGISTER_BY_CLASS = {0x2: 1 << 1, 0x3: 1 << 2, 0x4: 1 << 3, 0x8: 1 << 4}

#: NMT states in which the EMCY producer sends.
EMCY_STATES = frozenset({OPERATIONAL, PRE_OPERATIONAL})


def error_register_for(codes: Iterable[int]) -> int:
    """0x1001 for a set of active error codes.

    The generic bit with any error, and the bit of each code's class (current 0x2xxx, voltage
    0x3xxx, temperature 0x4xxx, communication 0x8xxx).
    """
    register = 0
    for code in codes:
        register |= ERROR_REGISTER_GENERIC | ERROR_REGISTER_BY_CLASS.get(code >> 12, 0)
    return register


class DriveErrors:
    """Active errors, 0x1001, 0x603F and EMCY of one drive.

    :param objects: the drive's objects: its node's EMCY producer and NMT state, 0x6007.
    """

    def __init__(self, objects: DriveObjects) -> None:
        self._objects = objects
        self._active: set[int] = set()
        self._last_code = 0

    def reset(self) -> None:
        """Power-on or NMT reset node: no error is active."""
        self._active = set()
        self._last_code = 0

    @property
    def error_register(self) -> int:
        """0x1001 for the active errors."""
        return error_register_for(self._active)

    def error_code(self, device: DeviceStateMachine) -> int:
        """Return 0x603F: the fault being handled, else the last error reported, else 0.

        The last error reported counts only while any error is active.
        """
        if device.state in (State.FAULT, State.FAULT_REACTION_ACTIVE):
            return device.fault_code
        return self._last_code if self._active else 0

    def report(self, code: int) -> None:
        """Report an error that occurred: it is active, 0x603F shows it, EMCY says so."""
        self._active.add(code)
        self._last_code = code
        self._send_emcy(code)

    def clear(self, code: int) -> None:
        """Clear an error condition that went away: EMCY error reset once nothing is active."""
        self._active.discard(code)
        if not self._active:
            self._last_code = 0
            self._send_emcy(EMCY_ERROR_RESET)

    def raise_fault(self, device: DeviceStateMachine, code: int, persistent: bool) -> None:
        """Raise a drive fault: fault reaction then FAULT, and its EMCY, 0x603F and 0x1001.

        :param persistent: the cause stays until
            :meth:`~omniball_sim.firmware.cia402_state_machine.DeviceStateMachine.clear_fault_condition`.
        """
        device.raise_fault(code, present=persistent)
        self.report(code)

    def communication_lost(self, device: DeviceStateMachine, code: int) -> None:
        """Report the master lost (EMCY ``code``) and react as 0x6007 prescribes."""
        self.report(code)
        self.abort_connection(device, report=code)

    def abort_connection(self, device: DeviceStateMachine, report: int | None) -> None:
        """Do what 0x6007 prescribes when the master is lost or NMT stops or resets the node.

        ``report``: the EMCY code of a lost master; None when NMT stops or resets the node
        (option 1 then quick-stops, there being no fault to report). A drive without 0x6007
        quick-stops, its fixed reaction.
        """
        option = AbortConnectionOption(self._objects.value_or(AbortConnectionOption.QUICK_STOP,
                                                              cia402.ABORT_CONNECTION_OPTION))
        if option is AbortConnectionOption.FAULT and report is not None:
            device.raise_fault(report)
        elif option is AbortConnectionOption.DISABLE_VOLTAGE:
            device.disable_voltage()
        elif option in (AbortConnectionOption.QUICK_STOP, AbortConnectionOption.FAULT):
            device.quick_stop()

    def _send_emcy(self, code: int) -> None:
        node = self._objects.node
        if node is None or node.nmt.state not in EMCY_STATES:
            return
        node.emcy.send(code, self.error_register)
