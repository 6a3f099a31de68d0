"""driver_node's /diagnostics: one status per drive, one for the bus, one for its control process.

Each is built from the controller's status.
"""

from __future__ import annotations

from enum import Enum

from diagnostic_msgs.msg import DiagnosticStatus

from omniball_common.ros import diagnostics
from omniball_driver.control_process.proxy import ControlProcess
from omniball_driver.controller.drive_controller import UNWATCHED
from omniball_driver.controller.status import ControllerStatus, DriveStatus, LinkState


def marked(status: DiagnosticStatus, level: bytes, prefix: str) -> DiagnosticStatus:
    """``status`` raised to ``level`` at least, ``prefix`` leading its message.

    What holds for the whole node (no bus; the simulator in place of it) read first in every
    status.
    """
    status.level = max(status.level, level)
    status.message = f'{prefix}; {status.message}'
    return status


def control_process_status(prefix: str, controller: ControlProcess) -> DiagnosticStatus:
    """Return the status of the control process: running, down (ERROR), restarted (WARN)."""
    values = {'pid': controller.pid or 'none', 'restarts': controller.restarts,
              'last end': controller.last_end or 'none'}
    if controller.down_reason:
        level, message = diagnostics.ERROR, controller.down_reason
    elif controller.last_end:
        level = diagnostics.WARN
        message = (f'running again after {controller.restarts} unasked end(s), the last: '
                   f'{controller.last_end}')
    else:
        level, message = diagnostics.OK, 'running'
    return diagnostics.status(f'{prefix}: control process', level, message, values)


def drive_status(prefix: str, joint: str, drive: DriveStatus, status: ControllerStatus,
                 require_master_watch: bool) -> DiagnosticStatus:
    """Return the status of one drive: its link, CiA 402 state, commands and what it lacks."""
    if drive.link is not LinkState.OPERATIONAL:
        level = diagnostics.ERROR
        message = drive.link.value + (f': {drive.problem}' if drive.problem else '')
    elif drive.cia402_state in ('FAULT', 'FAULT REACTION ACTIVE') or drive.fault_latched:
        level, message = diagnostics.ERROR, f'{drive.cia402_state}: {drive.last_emcy}'
    elif drive.unwatched and require_master_watch:
        level, message = diagnostics.ERROR, f'not enabled: {UNWATCHED}'
    elif drive.stalled:
        level, message = diagnostics.WARN, drive.stalled
    elif drive.degraded:
        level = diagnostics.WARN
        message = f'{drive.cia402_state.lower()}; degraded: {", ".join(drive.degraded)}'
    elif not status.enable_requested and status.stop_reason:
        level, message = diagnostics.WARN, f'stopped: {status.stop_reason}'
    else:
        level, message = diagnostics.OK, drive.cia402_state.lower()

    def number(value: float | None) -> object:
        return 'n/a' if value is None else value

    values = {
        'node id': f'0x{drive.node_id:02X}',
        'link': drive.link.value,
        'NMT state': drive.nmt_state,
        'CiA 402 state': drive.cia402_state,
        'last EMCY': drive.last_emcy,
        'velocity command [rad/s]': drive.velocity_command,
        'velocity actual [rad/s]': number(drive.velocity_actual),
        'velocity error [rad/s]': number(drive.velocity_error),
        'torque offset [N*m]': drive.torque_command,
        'configurations': drive.configurations,
        'problem': drive.problem or 'none',
        'stalled transition': drive.stalled or 'none',
        'warnings': '; '.join(drive.warnings) or 'none',
    }
    values.update(drive.features)
    return diagnostics.status(f'{prefix}: {joint} drive', level, message, values)


def bus_status(prefix: str, status: ControllerStatus, simulated: bool, torques_clamped: int,
               refused: dict[tuple[str, Enum], int],
               enable_blocked: str | None = None) -> DiagnosticStatus:
    """Return the status of the bus and of the commands: load, SYNC timing, errors, refusals.

    :param simulated: the bus is the embedded simulator's.
    :param torques_clamped: feedforward torques clamped to the drives' limit so far.
    :param refused: messages refused so far, by topic and reason.
    :param enable_blocked: why the node will not enable the drives at all (its start
        parameters), or None.
    """
    bus = status.bus
    rejected_frames = sum(bus.rejected_frames.values())
    if enable_blocked:
        level, message = diagnostics.ERROR, enable_blocked
    elif not bus.connected:
        level, message = diagnostics.ERROR, f'disconnected: {bus.last_error}'
    elif rejected_frames or bus.error_frames:
        level = diagnostics.WARN
        message = f'{rejected_frames} frames ignored, {bus.error_frames} error frames'
    else:
        level, message = diagnostics.OK, 'connected'
    jitter = bus.sync_jitter
    values: dict[str, object] = {
        'bus': bus.description,
        'simulated': simulated,
        'bus load [%]': bus.load_percent,
        'SYNC period mean [ms]': jitter.mean_period * 1e3,
        'SYNC jitter std [ms]': jitter.std * 1e3,
        'SYNC max deviation [ms]': jitter.max_deviation * 1e3,
        'reconnects': bus.reconnects,
        'last bus error': bus.last_error or 'none',
        'error frames': bus.error_frames,
        'malformed frames': rejected_frames,
        'last malformed frame': bus.last_rejected or 'none',
        'frames logged': 'off' if bus.frames_logged is None else bus.frames_logged,
        'CAN log error': bus.log_error or 'none',
        'enable requested': status.enable_requested,
        'enabled': status.enabled,
        'stop reason': status.stop_reason or 'none',
        'setpoint timeouts': status.setpoint_timeouts,
        'control thread priority': status.control_thread_priority,
        'torques clamped': torques_clamped,
    }
    values.update({f'frames ignored: {problem}': count
                   for problem, count in bus.rejected_frames.items()})
    values.update({f'{topic} refused: {reason.value}': count
                   for (topic, reason), count in refused.items()})
    return diagnostics.status(f'{prefix}: CAN bus', level, message, values)
