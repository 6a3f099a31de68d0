"""driver_node's parameter table and the rules between its parameters.

The table gathers what the driver declares: the geometry every node shares, the bus and the
drives, and, for its embedded simulator, the platform and the simulator's own parameters.
:func:`cross_check` is the one place for rules that involve several of them; its reasons are
what the node logs at start (where only the overrides a broken rule names fall back to their
defaults) and what ``ros2 param set`` answers.
"""

from __future__ import annotations

import math
from pathlib import PurePath

from can.io.logger import MESSAGE_WRITERS

from omniball_common.parameter_spec import (CAN_BUS_PARAMETERS, DRIVE_TRAIN_PARAMETERS,
                                            FRAME_PARAMETERS, GEOMETRY_PARAMETERS,
                                            MAX_ROLLER_SPEED, USE_INTRA_PROCESS_COMMS,
                                            ParameterSpec, Refusal, Value, frame_refusals)
from omniball_driver.bus.embedded_simulator import master_dictionary_file
from omniball_driver.controller.settings import CONTROLLER_PARAMETERS
from omniball_driver.drive.capabilities import capabilities
from omniball_driver.drive.dictionary import drive_dictionary
from omniball_driver.errors import DriverError, IncompatibleDrive
from omniball_dynamics.platform_model import PLATFORM_PARAMETERS
from omniball_sim.physics.floor_features import FLOOR_FEATURE_PARAMETERS
from omniball_sim.physics.imu_sensor import IMU_SENSOR_PARAMETERS
from omniball_sim.robot.parameters import DRIVE_EDS_PARAMETER, SIMULATOR_ONLY_PARAMETERS

FALLBACK_TO_SIM = ParameterSpec('fallback_to_sim', True,
                                'run the embedded simulator when the CAN bus cannot be opened')
CONTROL_PROCESS = ParameterSpec('control_process', False,
                                'run the bus, the control loop with its SYNC, the PDOs and the '
                                'drive supervisor in a process of their own, where no callback '
                                'of this process holds them up; false: threads of this process')

DRIVER_PARAMETERS: tuple[ParameterSpec, ...] = (
    GEOMETRY_PARAMETERS + CAN_BUS_PARAMETERS + DRIVE_TRAIN_PARAMETERS + CONTROLLER_PARAMETERS +
    (FALLBACK_TO_SIM, CONTROL_PROCESS, MAX_ROLLER_SPEED, DRIVE_EDS_PARAMETER,
     USE_INTRA_PROCESS_COMMS) +
    FRAME_PARAMETERS +
    PLATFORM_PARAMETERS + SIMULATOR_ONLY_PARAMETERS + IMU_SENSOR_PARAMETERS +
    FLOOR_FEATURE_PARAMETERS)


#: The largest target velocity 0x60FF (INTEGER32) can carry [increments/s].
INT32_MAX = 2 ** 31 - 1


def cross_check(values: dict[str, Value]) -> list[Refusal]:
    """Rules between parameters; one refusal, naming the parameters involved, per broken rule."""
    refusals = []
    node_ids = list(values['node_ids'])
    if len(set(node_ids)) != len(node_ids):
        refusals.append(Refusal(('node_ids',), f'node_ids must differ, got {node_ids}'))
    elif values['master_node_id'] in node_ids:
        refusals.append(Refusal(('master_node_id', 'node_ids'),
                                f'master_node_id {values["master_node_id"]} is also a drive '
                                'in node_ids'))
    if values['heartbeat_timeout'] <= values['heartbeat_period']:
        refusals.append(Refusal(('heartbeat_timeout', 'heartbeat_period'),
                                f'heartbeat_timeout {values["heartbeat_timeout"]} s must exceed '
                                f'heartbeat_period {values["heartbeat_period"]} s'))
    master_timeout = values['master_timeout']
    if master_timeout and master_timeout <= values['heartbeat_period']:
        refusals.append(Refusal(('master_timeout', 'heartbeat_period'),
                                f'master_timeout {master_timeout} s must exceed heartbeat_period '
                                f'{values["heartbeat_period"]} s (or be 0)'))
    reason = _drive_eds_problem(values['drive_eds'])
    if reason:
        refusals.append(Refusal(('drive_eds',), reason))
    log_file = values['can_log_file']
    if log_file and PurePath(log_file).suffix.lower() not in MESSAGE_WRITERS:
        refusals.append(Refusal(('can_log_file',),
                                f'can_log_file {log_file!r}: the extension names no CAN log '
                                f'format ({", ".join(sorted(MESSAGE_WRITERS))})'))
    if values['setpoint_timeout'] <= 1.0 / values['control_rate']:
        refusals.append(Refusal(('setpoint_timeout', 'control_rate'),
                                f'setpoint_timeout {values["setpoint_timeout"]} s must exceed '
                                f'one control period (1/{values["control_rate"]} Hz)'))
    reason = _target_velocity_overflow(values)
    if reason:
        refusals.append(Refusal(('max_roller_speed', 'gear_ratio', 'encoder_increments_per_rev'),
                                reason))
    # The driver stamps the simulator's ground truth with them, as dynamics_node its odom.
    refusals.extend(frame_refusals(values))
    return refusals


def _target_velocity_overflow(values: dict[str, Value]) -> str | None:
    """Why a roller at ``max_roller_speed`` would need a 0x60FF beyond INTEGER32, or None.

    Otherwise the driver would clip the setpoints of a fast roller at the int32 range
    without a word, below the limit the user set: the limit must be one the drives can take.
    """
    per_radian = values['gear_ratio'] * values['encoder_increments_per_rev'] / (2.0 * math.pi)
    if values['max_roller_speed'] * per_radian <= INT32_MAX:
        return None
    return (f'max_roller_speed {values["max_roller_speed"]} rad/s needs a target velocity '
            f'0x60FF of {values["max_roller_speed"] * per_radian:.0f} increments/s, beyond '
            f'INTEGER32 ({INT32_MAX}) at gear_ratio {values["gear_ratio"]} and '
            f'encoder_increments_per_rev {values["encoder_increments_per_rev"]}: at most '
            f'{math.floor(INT32_MAX / per_radian * 10) / 10} rad/s')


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
