"""What the drive controller is told: node ids, rates, timeouts, enabling policy, logging.

driver_node builds it from its parameters (:data:`CONTROLLER_PARAMETERS` and the bus's);
the tests and benchmarks build their own, whose defaults are those parameters' defaults.
"""

from __future__ import annotations

from dataclasses import dataclass

from omniball_common import cia402
from omniball_common.parameter_spec import CAN_BITRATE, NODE_IDS, ParameterSpec, defaults
from omniball_driver.drive.configuration import ConfigurationSettings
from omniball_driver.drive.link import LinkSettings
from omniball_driver.drive.units import DriveUnits

#: The parameters of driver_node that configure the controller (DESIGN §4).
CONTROLLER_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('control_rate', 100.0, 'SYNC rate, RPDO refresh and joint_states rate',
                  'Hz', 1.0, 1000.0),
    ParameterSpec('velocity_mode', 'cyclic_sync_velocity', 'CiA 402 mode asked of the drives: '
                  'cyclic synchronous velocity, where each drive interpolates from one SYNC\'s '
                  'target to the next (a drive without it runs profile velocity, and says '
                  'so), or profile velocity, where each target is a step',
                  choices=tuple(cia402.VELOCITY_MODES)),
    ParameterSpec('can_log_file', '', 'log every CAN frame, both directions, to this file; '
                  'the extension names the format (.log .asc .blf .csv); empty: no log'),
    ParameterSpec('setpoint_timeout', 0.5, 'a roller setpoint or torque older than this is '
                  'replaced by zero', 's', 0.01, 10.0),
    ParameterSpec('enable_on_start', True, 'enable the drives once all are ready after '
                  'start-up (a later stop still waits for ~/enable unless auto_enable)'),
    ParameterSpec('auto_enable', False, 'enable the drives whenever all are ready, also after '
                  'a fault is cleared or a drive comes back (otherwise ~/enable is needed)'),
    ParameterSpec('boot_timeout', 0.2, 'wait for each SDO answer while configuring a drive',
                  's', 0.01, 5.0),
    ParameterSpec('boot_tries', 3, 'SDO attempts per object before a drive counts as absent',
                  '', 1, 20),
    ParameterSpec('heartbeat_period', 0.1, 'producer heartbeat of the drives and of the master',
                  's', 0.01, 5.0),
    ParameterSpec('heartbeat_timeout', 0.35, 'a drive silent this long is lost', 's',
                  0.02, 30.0),
    ParameterSpec('master_node_id', 127, 'node id of the master heartbeat', '', 1, 127),
    ParameterSpec('master_timeout', 0.3, 'the drives quick-stop when the master heartbeat is '
                  'silent this long (0x1016); 0 leaves it to their RPDO deadline', 's',
                  0.0, 30.0),
    ParameterSpec('require_master_watch', True, 'enable only drives that notice a dead master '
                  '(heartbeat consumer 0x1016 or life guarding 0x100C/0x100D)'),
    ParameterSpec('control_thread_priority', 0, 'SCHED_FIFO priority asked for the control '
                  'thread, where the system grants it (diagnostics say whether); 0: an '
                  'ordinary thread', '', 0, 99),
)
#: The dataclass below takes its defaults from the table.
_DEFAULTS = defaults(CONTROLLER_PARAMETERS)


@dataclass(frozen=True)
class ControllerSettings:
    """Everything the controller needs besides the bus.

    :param units: roller ↔ drive unit conversion.
    :param node_ids: the drives, in joint order.
    :param control_rate: SYNC and RPDO refresh rate [Hz].
    :param velocity_mode: the CiA 402 mode asked of the drives (a key of
        :data:`~omniball_common.cia402.VELOCITY_MODES`).
    :param bitrate: the bus bit rate, for the load figure [bit/s].
    :param setpoint_timeout: a setpoint older than this is replaced by zero [s].
    :param heartbeat_period: the drives' producer heartbeat and the master's [s].
    :param heartbeat_timeout: a drive silent this long is lost [s].
    :param master_node_id: node id of the master heartbeat.
    :param master_timeout: the drives stop when the master is silent this long [s].
    :param sdo_timeout: wait for each SDO answer [s].
    :param sdo_tries: SDO request attempts before a drive counts as absent.
    :param transition_timeout: a CiA 402 transition slower than this is reported [s].
    :param mode_timeout: 0x6061 must show the mode within this [s].
    :param retry_delay: first delay before configuring again / reopening the bus [s].
    :param max_retry_delay: the delay doubles up to this [s].
    :param standstill_speed: below this roller speed a quick stop has finished [rad/s].
    :param rpdo_inhibit_time: a new setpoint goes out at once unless the previous one sent
        at once went out less than this ago (CiA 301 inhibit time: a fast setpoint stream
        cannot flood the bus); the next cycle carries it then [s].
    :param shutdown_timeout: how long shutdown waits for the drives to disable [s].
    :param enable_on_start: enable once every drive is ready after start-up; a later stop
        (fault, lost drive) still waits for a new enable request.
    :param auto_enable: enable whenever every drive is ready, also after recovering.
    :param can_log_file: log every frame to this file ('' for none).
    :param can_channel: the channel name logged with transmitted frames (received ones
        carry the interface's own).
    :param bus_description: how diagnostics name the bus.
    :param drive_eds: the drives' EDS/DCF files: none (the generic dictionary), one for
        every drive, or one per drive in ``node_ids`` order ('' for the generic one).
    :param require_master_watch: a drive that cannot watch the master (no 0x1016, no life
        guarding) is not enabled.
    :param control_thread_priority: SCHED_FIFO priority asked for the control thread (1-99;
        0: an ordinary thread).
    """

    units: DriveUnits
    node_ids: tuple[int, ...] = tuple(NODE_IDS.default)
    control_rate: float = _DEFAULTS['control_rate']
    velocity_mode: str = _DEFAULTS['velocity_mode']
    bitrate: int = CAN_BITRATE.default
    setpoint_timeout: float = _DEFAULTS['setpoint_timeout']
    heartbeat_period: float = _DEFAULTS['heartbeat_period']
    heartbeat_timeout: float = _DEFAULTS['heartbeat_timeout']
    master_node_id: int = _DEFAULTS['master_node_id']
    master_timeout: float = _DEFAULTS['master_timeout']
    sdo_timeout: float = _DEFAULTS['boot_timeout']
    sdo_tries: int = _DEFAULTS['boot_tries']
    transition_timeout: float = 0.5
    mode_timeout: float = 0.5
    retry_delay: float = 0.2
    max_retry_delay: float = 5.0
    standstill_speed: float = 0.2
    rpdo_inhibit_time: float = 0.005
    shutdown_timeout: float = 1.0
    enable_on_start: bool = _DEFAULTS['enable_on_start']
    auto_enable: bool = _DEFAULTS['auto_enable']
    can_log_file: str = _DEFAULTS['can_log_file']
    can_channel: str = ''
    bus_description: str = ''
    drive_eds: tuple[str, ...] = ()
    require_master_watch: bool = _DEFAULTS['require_master_watch']
    control_thread_priority: int = _DEFAULTS['control_thread_priority']

    def dictionary_file(self, position: int) -> str:
        """Return the EDS/DCF of the drive at ``position`` in ``node_ids`` ('' for the generic)."""
        if not self.drive_eds:
            return ''
        return self.drive_eds[0] if len(self.drive_eds) == 1 else self.drive_eds[position]

    def link_settings(self) -> LinkSettings:
        # A life-guarded drive is asked for its state at the heartbeat period: the master
        # is heard as often either way.
        heartbeat_ms = round(self.heartbeat_period * 1000)
        return LinkSettings(self.sdo_timeout, self.sdo_tries, ConfigurationSettings(
            producer_heartbeat_ms=heartbeat_ms, master_node_id=self.master_node_id,
            master_timeout_ms=round(self.master_timeout * 1000), guard_time_ms=heartbeat_ms,
            mode_timeout=self.mode_timeout,
            rated_torque_mnm=round(self.units.rated_torque * 1000),
            velocity_mode=cia402.VELOCITY_MODES[self.velocity_mode],
            interpolation_period=1.0 / self.control_rate))
