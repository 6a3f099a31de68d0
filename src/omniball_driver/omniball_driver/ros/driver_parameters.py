"""driver_node's parameter table and the rules between its parameters.

The table gathers what the driver declares: the geometry every node shares, the bus and the
drives, and, for its embedded simulator, the platform and the simulator's own parameters.
:func:`cross_check` is the one place for rules that involve several of them; its reason is
what the node logs at start and what ``ros2 param set`` answers.
"""

from __future__ import annotations

from pathlib import PurePath

from can.io.logger import MESSAGE_WRITERS

from omniball_driver.controller_settings import CONTROLLER_PARAMETERS
from omniball_driver.drive_capabilities import IncompatibleDrive, capabilities
from omniball_driver.drive_dictionary import drive_dictionary
from omniball_driver.embedded_simulator import master_dictionary_file
from omniball_driver.errors import DriverError
from omniball_dynamics.platform_model import PLATFORM_PARAMETERS
from omniball_kinematics.parameter_spec import (CAN_BUS_PARAMETERS, DRIVE_TRAIN_PARAMETERS,
                                                FRAME_PARAMETERS, GEOMETRY_PARAMETERS,
                                                MAX_ROLLER_SPEED, USE_INTRA_PROCESS_COMMS,
                                                ParameterSpec, Value)
from omniball_sim.sim_parameters import DRIVE_EDS_PARAMETER, SIMULATOR_ONLY_PARAMETERS

FALLBACK_TO_SIM = ParameterSpec('fallback_to_sim', True,
                                'run the embedded simulator when the CAN bus cannot be opened')

DRIVER_PARAMETERS: tuple[ParameterSpec, ...] = (
    GEOMETRY_PARAMETERS + CAN_BUS_PARAMETERS + DRIVE_TRAIN_PARAMETERS + CONTROLLER_PARAMETERS +
    (FALLBACK_TO_SIM, MAX_ROLLER_SPEED, DRIVE_EDS_PARAMETER, USE_INTRA_PROCESS_COMMS) +
    FRAME_PARAMETERS +
    PLATFORM_PARAMETERS + SIMULATOR_ONLY_PARAMETERS)


def cross_check(values: dict[str, Value]) -> str | None:
    """Rules between parameters; the reason when they are broken."""
    node_ids = list(values['node_ids'])
    if len(set(node_ids)) != len(node_ids):
        return f'node_ids must differ, got {node_ids}'
    if values['master_node_id'] in node_ids:
        return f'master_node_id {values["master_node_id"]} is also a drive in node_ids'
    if values['heartbeat_timeout'] <= values['heartbeat_period']:
        return (f'heartbeat_timeout {values["heartbeat_timeout"]} s must exceed '
                f'heartbeat_period {values["heartbeat_period"]} s')
    master_timeout = values['master_timeout']
    if master_timeout and master_timeout <= values['heartbeat_period']:
        return (f'master_timeout {master_timeout} s must exceed heartbeat_period '
                f'{values["heartbeat_period"]} s (or be 0)')
    reason = _drive_eds_problem(values['drive_eds'])
    if reason:
        return reason
    log_file = values['can_log_file']
    if log_file and PurePath(log_file).suffix.lower() not in MESSAGE_WRITERS:
        return (f'can_log_file {log_file!r}: the extension names no CAN log format '
                f'({", ".join(sorted(MESSAGE_WRITERS))})')
    if values['setpoint_timeout'] <= 1.0 / values['control_rate']:
        return (f'setpoint_timeout {values["setpoint_timeout"]} s must exceed one control '
                f'period (1/{values["control_rate"]} Hz)')
    return None


def _drive_eds_problem(entries: list[str]) -> str | None:
    """Why the master cannot drive the drives ``drive_eds`` describes, or None."""
    for entry in entries:
        try:
            path = master_dictionary_file(entry)
            if path:
                capabilities(drive_dictionary(path, 1))
        except (ValueError, DriverError, IncompatibleDrive) as error:
            return f'drive_eds {entry!r}: {error}'
    return None
