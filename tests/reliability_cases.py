"""The reliability table (issue 6) as data: one entry per case, each naming its tests.

The tests take their time-to-safe bounds from here (:func:`bound`), so the table cannot
promise what the tests do not check, and test_reliability_readme.py checks that the README's
table is :func:`markdown_table` of these entries and that every test named exists.
Regenerate the README section with ``.venv/bin/python tests/reliability_cases.py``.

Bounds are what a test asserts: the time from the fault to the safe state, made of the
configured timeouts (defaults of the shared config) plus the stated slack for scheduling on
a loaded machine. Measured values are recorded by each test (``record_property``; see
``pytest --junitxml``).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

README = Path(__file__).resolve().parents[1] / 'README.md'
START_MARKER = '<!-- reliability-table:start -->'
END_MARKER = '<!-- reliability-table:end -->'


@dataclass(frozen=True)
class Case:
    """One row of the table.

    :param key: how the tests refer to the case.
    :param case: the fault or bad input.
    :param safe_state: what the robot does.
    :param time_to_safe: the bound, as a formula of the parameters.
    :param bound_s: the bound the tests assert [s], None where nothing has to stop.
    :param told: what the user is told (log line, /diagnostics, service answer).
    :param recovery: how it comes back.
    :param tests: ``file::test`` that prove it.
    """

    key: str
    case: str
    safe_state: str
    time_to_safe: str
    bound_s: float | None
    told: str
    recovery: str
    tests: tuple[str, ...]


CASES: tuple[Case, ...] = (
    Case('cmd_vel_silent', '/cmd_vel goes silent',
         'rollers ramp to zero at `max_linear_accel`, drives stay enabled',
         '`cmd_vel_timeout` + v / `max_linear_accel` + 0.3 s (0.5 + 0.25 + 0.3 s at 0.5 m/s)',
         1.05,
         'WARN `no cmd_vel for 0.5x s: stopping the rollers`; cmd_vel status WARN `watchdog`, '
         '`watchdog timeouts` counted, then OK `idle: rollers held at zero`',
         'the next Twist moves the robot again',
         ('test_reliability_commands.py::test_silent_cmd_vel_fails_to_keep_the_rollers_turning',)),
    Case('non_finite_inputs', 'NaN, Inf, absurd values in Twist, setpoints, torques, joint '
         'states, IMU',
         'refused by the node they reach, each with a counted reason; a refused command means '
         'stop (cmd_vel decelerates, the driver commands zero); nothing non-finite reaches CAN '
         'or /odom',
         'n/a (nothing starts to move)', None,
         'WARN (throttled) `cmd_vel rejected (non_finite): …; stopping`, `setpoints refused '
         '(non-finite): …; commanding zero`, `joint_states sample rejected (non_finite)`, `imu '
         'sample rejected (non_finite)`; counts per reason in each node\'s /diagnostics',
         'the next valid message is used',
         ('test_reliability_commands.py::'
          'test_non_finite_and_absurd_inputs_fail_to_reach_can_or_odom',)),
    Case('cmd_vel_node_dies', 'cmd_vel node dies (setpoints stop)',
         'the driver commands zero, drives stay enabled',
         '`setpoint_timeout` + 0.1 s to zero command (0.5 + 0.1 s)', 0.6,
         'WARN `node 0x01: no setpoint for 0.50 s: commanding zero`; bus status `setpoint '
         'timeouts` counted',
         'a restarted cmd_vel_node is followed at once (no re-enable)',
         ('test_reliability_commands.py::test_cmd_vel_node_dying_fails_to_leave_the_rollers_'
          'turning',)),
    Case('driver_dies', 'driver dies (killed) or stalls (its process stopped)',
         'each drive quick-stops by itself (0x6007 = quick stop), EMCY 0x8130 / 0x8250',
         '`master_timeout` + 0.15 s (0x1016 = 300 ms; RPDO deadline 0x1400:05 = 250 ms)',
         0.45,
         'the drives send EMCY 0x8130 (master heartbeat lost) / 0x8250 (RPDO timeout); a driver '
         'that was only stalled logs ERROR `stopping the drives: node 0x0N: EMCY 0x8130 …` and '
         'shows it as `stop reason`',
         'restart the driver (it configures and enables the drives); after a stall '
         '`~/reset_faults` then `~/enable`',
         ('test_reliability_bus.py::'
          'test_driver_stalled_or_killed_fails_to_keep_the_drives_running',)),
    Case('drive_power_loss', 'one drive loses power',
         'the other quick-stops; the lost joint is left out of joint_states',
         '`heartbeat_timeout` + 0.1 s to the other drive stopping (0.35 + 0.1 s)', 0.45,
         'ERROR `stopping the drives: node 0x02 lost: no heartbeat for 0.3x s`; drive status '
         'ERROR `lost: no heartbeat for …` (node id 0x02), `stop reason`; `~/enable` answers '
         '`cannot enable: node 0x02 lost: …`',
         'at its boot-up it is re-configured (WARN `node 0x02 is back: configuring it`) and '
         'stays disabled until `~/enable`, or enables itself with `auto_enable`',
         ('test_reliability_drives.py::test_drive_power_loss_fails_to_keep_the_other_running',)),
    Case('drive_fault', 'drive fault (EMCY)',
         'both stop: the faulty one by its fault reaction, the other by quick stop',
         'one control cycle + 0.1 s to the other drive stopping', 0.15,
         'ERROR `stopping the drives: node 0x01: EMCY 0x2310 continuous over-current (error '
         'register 0x03)`; drive status ERROR `FAULT: …` with `last EMCY`; `~/enable` answers '
         '`node 0x01 in FAULT (call reset_faults)`',
         '`~/reset_faults` (answer `fault reset: node 0x01`), then `~/enable`',
         ('test_reliability_drives.py::'
          'test_drive_fault_fails_to_keep_either_running_and_reset_recovers',)),
    Case('bus_failure', 'bus error / bus-off / interface vanishes',
         'error frames counted; on bus-off or a vanished interface the drives stop (quick-stop '
         'ramp, by themselves if unreachable) and stay disabled',
         'quick-stop ramp + 0.25 s after bus-off; `master_timeout` + 0.15 s without interface',
         0.45,
         'ERROR `stopping the drives: CAN bus failed: bus-off (error frame)`, WARN `CAN bus '
         'reopened (reconnect 1)`; bus status ERROR `disconnected: <reason>` while gone, '
         '`reconnects`, `last bus error`, `error frames`',
         'reopened with back-off (0.2 s doubling to 5 s), drives re-configured, then `~/enable`; '
         'no node restart',
         ('test_reliability_bus.py::test_bus_errors_fail_to_move_the_robot_and_bus_off_recovers',
          'test_reliability_bus.py::'
          'test_interface_vanishing_fails_to_move_the_robot_and_recovers')),
    Case('sdo_timeout_at_boot', 'SDO timeout at boot',
         'the other drive is configured but nothing is enabled; node stays up',
         'n/a (nothing moves): 3 requests + abort per attempt, retried with back-off',
         None,
         'drive status ERROR `waiting for configuration: node 0x02: SDO read 0x1000:00 timed out '
         'after 3 tries`; `~/enable` answers `cannot enable: node 0x02 …`',
         'the drive answering (e.g. its boot-up) configures it; enabled if `enable_on_start`',
         ('test_reliability_bus.py::'
          'test_sdo_timeout_at_boot_fails_naming_node_and_object_then_recovers',)),
    Case('malformed_frames', 'malformed CAN frames (wrong DLC, unknown ids, garbage)',
         'ignored and counted by reason, by the driver and by the emulated drives; motion goes on',
         'n/a (nothing stops)', None,
         'bus status WARN `N frames ignored, M error frames`, `frames ignored: <reason>`, '
         '`last malformed frame`',
         'nothing to recover',
         ('test_reliability_bus.py::test_malformed_frames_fail_to_disturb_and_are_counted',)),
    Case('position_wrap', 'position wrap at ±2³¹ increments',
         'odometry continuous: the unwrapped roller angle runs on past the int32 range',
         'n/a', None,
         'nothing to tell (a homing offset, i.e. a jump of the counter, is refused once as '
         '`joint_states rejected impossible_jump`)',
         'nothing to recover',
         ('test_reliability_drives.py::test_position_wrap_succeeds_keeping_the_odometry_'
          'continuous',)),
    Case('parameters_out_of_range', 'out-of-range parameters at start or `ros2 param set`',
         'refused; at start the default is used (the robot still comes up), at run time the '
         'previous value stays',
         'n/a', None,
         'ERROR at start `parameter control_rate: override refused (…); using the default '
         '100.0`; the SetParameters answer gives the reason (`Parameter max_linear_accel out '
         'of range Min: 0.01, Max: 50.0, value: -1.0`, `can_channel: read once at start …`, '
         '`odom_frame and base_frame are both \'odom\'`)',
         'set a valid value',
         ('test_reliability_commands.py::'
          'test_out_of_range_parameters_fail_refused_with_the_reason',)),
    Case('joint_states_out_of_order', 'out-of-order or duplicate joint states',
         'refused; the odometry integrates the rest (positions, so nothing is lost)',
         'n/a', None,
         'WARN (throttled) `joint_states sample rejected (out_of_order)` / `(duplicate)`; '
         'odometry status counts each',
         'nothing to recover',
         ('test_reliability_drives.py::'
          'test_out_of_order_and_duplicate_joint_states_fail_to_make_the_odometry_jump',)),
    Case('beyond_traction', 'slope or acceleration beyond traction',
         'the simulator slips (or slides downhill); feedforward acceleration is clamped to '
         'the grip',
         'n/a (reported within the 1 s diagnostics period)', None,
         'traction margin < 0 on `traction_margin`; dynamics traction status ERROR `ball slips: '
         'the demanded floor force exceeds the grip` (the issue asked WARN: ERROR is stronger); '
         'simulator status WARN `odometry diverges from the ground truth by X m (the ball '
         'slipped)`',
         'the margin recovers when the demand drops; the odometry error stays until '
         '`~/set_pose` or `~/reset_odometry`',
         ('test_reliability_drives.py::test_acceleration_beyond_traction_fails_to_hide_the_slip',
          'test_reliability_drives.py::test_slope_beyond_traction_fails_to_hide_the_slide')),
    Case('random_inputs', 'random CAN frames at the driver, random Twists at cmd_vel_node, '
         'random setpoint and torque messages at the driver (hypothesis)',
         'no node stops; every RPDO within ±`max_roller_speed` and ±2000 ‰, every setpoint '
         'and joint state finite; the driver recovers to drive afterwards',
         'n/a', None,
         'as for the single cases (refusals counted; a fake EMCY or boot-up stops the drives '
         'with its reason)',
         '`~/reset_faults`, `~/enable`',
         ('test_reliability_properties.py::test_driver_node_succeeds_surviving_random_frames',
          'test_reliability_properties.py::'
          'test_command_path_succeeds_keeping_random_twists_finite_and_bounded',
          'test_reliability_properties.py::'
          'test_driver_node_succeeds_refusing_random_setpoint_messages')),
    Case('load', 'a sustained 1 kHz /cmd_vel stream (into bringup) and a 1 kHz setpoint '
         'stream (into driver_node), a minute each',
         'no backlog (what the executor cannot take, keep-last-10 drops, oldest first; ≥ 500 '
         'Hz of the 1 kHz served), RSS flat, joint_states ≥ 90 Hz, SYNC period 10 ± 1 ms, bus '
         'load < 20 % (RPDO inhibit 5 ms); the latest command takes effect at once',
         'after the stream switches to zero: deceleration + 0.45 s to rest (0.15 + 0.45 s)', 0.6,
         'nothing (cmd_vel status `command rate [Hz]`, bus status `SYNC period mean [ms]`, '
         '`bus load [%]` show it)',
         'nothing to recover',
         ('test_reliability_load.py::test_cmd_vel_at_1khz_succeeds_for_a_minute_without_backlog',
          'test_reliability_load.py::'
          'test_setpoints_at_1khz_succeed_for_a_minute_without_backlog')),
    Case('process_stall', 'the process running driver and simulator stalls (a long GC, a '
         'loaded machine, SIGSTOP) for longer than every timeout',
         'nothing stops: a drive that was not scheduled cannot know the master was silent, '
         'nor the master the drive; a really silent master is still found one deadline after '
         'the drives run again',
         'n/a (no false stop)', None,
         'nothing (no false `lost` or EMCY 0x8130 / 0x8250)',
         'nothing to recover',
         ('test_reliability_stall.py::'
          'test_emulated_drive_succeeds_staying_enabled_through_its_own_stall',
          'test_reliability_stall.py::'
          'test_emulated_drive_succeeds_detecting_a_master_silent_through_its_stall',
          'test_reliability_stall.py::test_driver_node_succeeds_riding_through_a_stall_of_its_'
          'process',
          'test_reliability_stall.py::test_bringup_succeeds_riding_through_its_process_being_'
          'stopped')),
)


def bound(key: str) -> float:
    """The time-to-safe bound [s] of a case, as the tests assert it."""
    for case in CASES:
        if case.key == key:
            assert case.bound_s is not None, f'{key} has no time bound'
            return case.bound_s
    raise KeyError(key)


def _cell(text: str) -> str:
    return text.replace('|', '\\|').replace('\n', ' ')


def markdown_table(cases: tuple[Case, ...] = CASES) -> str:
    """The README's reliability table."""
    lines = ['| case | safe state | time to safe state (asserted bound) | what the user is told '
             '| recovery | tests |', '|---|---|---|---|---|---|']
    for case in cases:
        tests = '<br>'.join(f'`{test.split("::")[-1]}`' for test in case.tests)
        lines.append('| ' + ' | '.join(_cell(cell) for cell in (
            case.case, case.safe_state, case.time_to_safe, case.told, case.recovery)) +
            f' | {tests} |')
    return '\n'.join(lines)


def readme_section(readme: str) -> str:
    """The text between the reliability markers of the README."""
    start = readme.index(START_MARKER) + len(START_MARKER)
    return readme[start:readme.index(END_MARKER)]


def with_table(readme: str, table: str | None = None) -> str:
    """The README with the section between the markers replaced by the table."""
    table = markdown_table() if table is None else table
    start = readme.index(START_MARKER) + len(START_MARKER)
    return readme[:start] + '\n' + table + '\n' + readme[readme.index(END_MARKER):]


if __name__ == '__main__':
    text = README.read_text()
    if START_MARKER not in text:
        text = text.rstrip('\n') + f'\n\n{START_MARKER}\n{END_MARKER}\n'
    README.write_text(with_table(text))
    sys.stdout.write(f'{README}: reliability table written ({len(CASES)} cases)\n')
