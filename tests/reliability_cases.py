"""The reliability table (issue 6) as data: one entry per case, each naming its tests.

The tests take their time-to-safe bounds from here (:func:`bound`), so the table cannot
promise what the tests do not check; test_reliability_doc.py checks that the table in
doc/reliability.md is :func:`markdown_table` of these entries, that every test named exists,
and that every row of the issue has its entry. Regenerate that table with
``.venv/bin/python tests/reliability_cases.py``.

A bound is what a test asserts: the time from the fault to the safe state, made of the
configured timeouts (the shared config's defaults) plus :data:`SCHEDULING_MARGIN`. The tests
take the times from stamps where there are any (a frame's send stamp on the virtual bus, a
joint_states header), not from when the test's thread saw the state. ``measured`` is what
the tests recorded on the 2-core development machine, beside ``tests/cpu_load.py`` and other
test runs; each run records its own (``record_property``: ``pytest --junitxml report.xml -o
junit_family=legacy``).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

RELIABILITY_DOC = Path(__file__).resolve().parents[1] / 'doc' / 'reliability.md'
#: Scheduling margin of every time-to-safe bound [s]. The emulated drives, their master and
#: the probes share the test process, and a time to a safe state measured across a pause
#: of that process grows by the pause. Beside cpu_load.py and other test runs (load average
#: 5-12 on 2 cores) the stamped times exceeded their timeouts by at most 0.13 s
#: (``measured`` below), a quarter of the margin; pauses of 0.2-0.8 s were logged (1.4 s
#: once, while nodes started). A longer pause of the whole process just after a fault would
#: still fail a bound.
SCHEDULING_MARGIN = 0.5
M = f'{SCHEDULING_MARGIN:g} s scheduling margin'
START_MARKER = '<!-- reliability-table:start -->'
END_MARKER = '<!-- reliability-table:end -->'


@dataclass(frozen=True)
class Case:
    """One row of the table.

    :param key: how the tests refer to the case.
    :param issue_row: the row of the issue's table this answers, verbatim (None: an addition).
    :param case: the fault or bad input.
    :param safe_state: what the robot does.
    :param time_to_safe: the bound, as a formula of the parameters.
    :param bound_s: the bound the tests assert [s]; None where nothing has to stop.
    :param measured: what the tests measured (see the module docstring).
    :param told: what the user is told (log line, /diagnostics, service answer).
    :param recovery: how it comes back.
    :param tests: ``file::test`` that prove it.
    """

    key: str
    issue_row: str | None
    case: str
    safe_state: str
    time_to_safe: str
    bound_s: float | None
    measured: str
    told: str
    recovery: str
    tests: tuple[str, ...]


CASES: tuple[Case, ...] = (
    Case('cmd_vel_silent', '/cmd_vel goes silent', '/cmd_vel goes silent',
         'rollers ramp to zero at `max_linear_accel`; drives stay enabled',
         f'`cmd_vel_timeout` + v / `max_linear_accel` + {M}: 0.5 + 0.25 s from 0.5 m/s, by '
         'the joint_states stamps', round(0.5 + 0.25 + SCHEDULING_MARGIN, 3),
         'at rest 0.84-0.87 s after the last Twist',
         'WARN `no cmd_vel for 0.5x s: stopping the rollers (the stream had N commands over '
         'X s)` (a single command or a shorter burst that ends: INFO `cmd_vel ended …`); '
         'cmd_vel status WARN `watchdog`, '
         '`watchdog timeouts` counted, then OK `idle: rollers held at zero`',
         'the next Twist moves the robot again',
         ('test_reliability_commands.py::test_silent_cmd_vel_fails_to_keep_the_rollers_turning',)),
    Case('non_finite_inputs', 'NaN, Inf, absurd values in Twist, setpoints, joint states, IMU',
         'NaN, Inf, absurd values in Twist, setpoints, torques, joint states, IMU',
         'refused by the node they reach, each with a counted reason; a refused command means '
         'stop (cmd_vel_node decelerates, the driver commands zero, dynamics_node turns no '
         'absurd setpoint into torque); nothing non-finite reaches CAN or /odom',
         'n/a: nothing starts to move (every RPDO zero velocity, zero torque offset)', None, '',
         'WARN (one a second per node) `cmd_vel rejected (non_finite): …; stopping`, '
         '`setpoints refused (non-finite): …; commanding zero`, `joint_states sample rejected '
         '(non_finite)`, `imu sample rejected (non_finite)`; every count per reason in each '
         'node\'s /diagnostics (`rejected absurd`, `… impossible_speed`, `… no_heading`)',
         'the next valid message is used',
         ('test_reliability_commands.py::'
          'test_non_finite_and_absurd_inputs_fail_to_reach_can_or_odom',)),
    Case('cmd_vel_node_dies', 'cmd_vel node dies (setpoints stop)',
         'cmd_vel node dies (killed: setpoints stop)',
         'the driver commands zero velocity and a zero torque offset (the hold torque of the '
         'lost stream\'s last setpoint goes with it); drives stay enabled',
         f'`setpoint_timeout` + {M} to a zero command (its RPDO1 sent): 0.5 s; the rollers '
         'at rest (joint_states stamps) within the bound + 0.3 s: the velocity loops brake '
         '14 rad/s in 0.17 s', round(0.5 + SCHEDULING_MARGIN, 3),
         'zero command 0.49-0.52 s, rollers at rest 0.66-0.74 s after the kill',
         'WARN `node 0x01: no setpoint for 0.50 s: commanding zero`; bus status `setpoint '
         'timeouts` counted',
         'a restarted cmd_vel_node is followed at once (no re-enable)',
         ('test_reliability_commands.py::test_cmd_vel_node_dying_fails_to_leave_the_rollers_'
          'turning',)),
    Case('driver_dies', 'driver dies (killed)',
         'driver dies (killed), or its process stops while the drives run on',
         'each drive quick-stops by itself (0x6007 = quick stop)',
         f'`master_timeout` + {M} to both drives stopping (their EMCY sent): 0x1016 = 300 '
         'ms, and the RPDO deadline 0x1400:05 the driver sets to it; the rollers at rest '
         'within the bound + 0.3 s: the quick-stop ramp takes 0.18 s',
         round(0.3 + SCHEDULING_MARGIN, 3),
         'drives stopping 0.23-0.38 s after the stall, 0.25-0.28 s after the kill, rollers at '
         'rest 0.42-0.46 s after it',
         'the drives send EMCY 0x8130 (master heartbeat lost) / 0x8250 (RPDO timeout); a driver '
         'that was only stopped logs WARN `control loop did not run for … s (this process '
         'stalled), longer than master_timeout 0.300 s` and ERROR `stopping the drives: node '
         '0x01: EMCY 0x8130 life guard or heartbeat error …`, bus status `stop reason`; '
         '`~/enable` answers `… EMCY 0x8130 not reset (call reset_faults)`',
         'a restarted driver resets their communication (NMT 0x82), configures and enables '
         'them; after a stall '
         '`~/reset_faults`, then `~/enable`',
         ('test_reliability_bus.py::'
          'test_driver_stalled_or_killed_fails_to_keep_the_drives_running',)),
    Case('life_guarding', None,
         'the master goes silent (killed: no NMT, no disable) while its drives watch it by '
         'life guarding (no 0x1016: the `minimal` drive)',
         'each drive quick-stops by itself (its own reaction: it has no 0x6007)',
         f'guard time × life time factor + one control period + {M} to both drives stopping '
         '(their EMCY sent): 100 ms × 3 + 10 ms', round(0.1 * 3 + 0.01 + SCHEDULING_MARGIN, 3),
         'both drives stopping 0.23 s after the last frame (the last guard request was up to '
         '100 ms earlier)',
         'the drives send EMCY 0x8130 (life guard error); `/diagnostics` shows `master watch: '
         'life guarding 0x100C/0x100D: guard time 100 ms × life time factor 3` while it runs',
         'a restarted driver configures and enables them',
         ('test_driver_dictionaries.py::test_master_silent_fails_to_keep_either_drive_running',)),
    Case('driver_stalls_starting', None,
         'the driver\'s process stalls while it starts: the drives configured and watching it, '
         'none enabled yet',
         'the drives\' watchdogs fire and quick-stop drives that were not moving; nothing else',
         'n/a (nothing moves)', None, '',
         'the drives send EMCY 0x8130 / 0x8250; WARN `node 0x01: EMCY 0x8130 … before any '
         'drive was enabled: nothing stopped`; nothing latched (a master-loss EMCY once a '
         'drive has been enabled is latched as in the row above)',
         'none needed: start-up goes on, `~/enable` (or `enable_on_start`) enables',
         ('test_reliability_bus.py::'
          'test_driver_stalled_while_starting_fails_to_hold_the_drives_off',)),
    Case('drive_power_loss',
         'one drive loses power',
         'one drive loses power',
         'the other quick-stops; the lost joint is left out of joint_states',
         f'`heartbeat_timeout` + {M} to the other drive stopping (its TPDO1 statusword '
         'sent): 0.35 s; its roller at rest (joint_states stamps) within the bound + 0.3 s',
         round(0.35 + SCHEDULING_MARGIN, 3),
         'other drive stopping 0.26-0.36 s, its roller at rest 0.44-0.57 s after the power '
         'loss',
         'ERROR `stopping the drives: node 0x02 lost: no heartbeat for 0.3x s`; drive status '
         'ERROR `lost: no heartbeat for …` (node id 0x02), bus status `stop reason`; '
         '`~/enable` answers `cannot enable: node 0x02 lost: …`',
         'at its boot-up it is re-configured (WARN `node 0x02 is back: configuring it`, or '
         '`… configured again` when a retry was under way) and stays disabled until '
         '`~/enable`, or enables itself with `auto_enable`',
         ('test_reliability_drives.py::test_drive_power_loss_fails_to_keep_the_other_running',)),
    Case('drive_fault', 'drive fault (EMCY)', 'drive fault (EMCY)',
         'both stop: the faulty one by its fault reaction, the other by quick stop',
         f'one control cycle + {M} to the other drive stopping (its TPDO1 statusword sent): '
         '0.01 s; both rollers at rest (joint_states stamps) within the bound + 0.3 s',
         round(0.01 + SCHEDULING_MARGIN, 3),
         'other drive stopping 0.003-0.014 s, both rollers at rest 0.19-0.20 s after the '
         'fault',
         'ERROR `stopping the drives: node 0x01: EMCY 0x2310 continuous over-current (error '
         'register 0x03)`; drive status ERROR `FAULT: …` and `last EMCY`; `~/enable` answers '
         '`node 0x01 in FAULT (call reset_faults)`',
         '`~/reset_faults` (answer `fault reset: node 0x01`), then `~/enable`',
         ('test_reliability_drives.py::'
          'test_drive_fault_fails_to_keep_either_running_and_reset_recovers',)),
    Case('drive_stops_by_itself', None,
         'a drive leaves OPERATION ENABLED by itself, no fault, no EMCY (its quick-stop or '
         'enable input, STO, an internal reaction), its input held, then released',
         'the other quick-stops at once (no velocity goes to either unless both are '
         'enabled); both stay disabled while the input is held and after its release, '
         'until `~/enable`',
         f'one control cycle + {M} to the other drive stopping (its TPDO1 statusword sent): '
         '0.01 s', round(0.01 + SCHEDULING_MARGIN, 3), '',
         'ERROR `stopping the drives: node 0x01 left OPERATION ENABLED by itself for QUICK '
         'STOP ACTIVE (…; no EMCY)`; bus status `stop reason`',
         '`~/enable`; with `auto_enable`, once both are disabled, nothing blocks and a '
         'setpoint newer than the stop has come for each drive (a drive still refusing to '
         'power up keeps the other at zero)',
         ('test_reliability_stop_paths.py::'
          'test_drive_stopping_by_itself_fails_to_leave_the_other_turning_or_to_restart',
          'test_reliability_stop_paths.py::'
          'test_auto_enable_fails_to_enable_while_the_drive_holds_its_input')),
    Case('unwatched_drive', None,
         'a drive that cannot notice a dead master (no 0x1016, no life guarding) with '
         '`enable_on_start` or `auto_enable`',
         'not enabled while `require_master_watch` is true: the same rule for every path '
         '(start-up, `auto_enable`, `~/enable`)',
         'n/a (nothing moves)', None, '',
         'ERROR `node 0x01 cannot notice a dead master …`; `~/enable` answers `cannot enable: '
         'node 0x01 cannot notice a dead master …`; drive status `unwatched`',
         'a drive that watches the master, or `require_master_watch` false (the user\'s '
         'explicit choice)',
         ('test_reliability_stop_paths.py::'
          'test_unwatched_drive_fails_to_be_enabled_at_start_or_by_auto_enable',)),
    Case('rpdo_deadline_zero', None,
         '`master_timeout` 0 on a drive whose RPDO deadline 0x1400:05 is 0 (not used) at '
         'power-on (the `vendor` drive)',
         'the deadline is read back: 0 is no master watch, so the drive is not enabled; a '
         'non-zero one read back is, and stops the drive when the master dies',
         f'read-back deadline + {M} to the drives stopping (their EMCY 0x8250)', None, '',
         'drive status `master watch: none: master_timeout is 0 and the RPDO deadline '
         '0x1400:05 is 0 (not used)`, and the row above',
         'a non-zero `master_timeout` (written to 0x1016 or guarding, read back), or a drive '
         'whose deadline is set',
         ('test_reliability_stop_paths.py::'
          'test_rpdo_deadline_fails_to_count_as_a_master_watch_when_the_drive_has_it_at_zero',
          'test_reliability_stop_paths.py::'
          'test_rpdo_deadline_succeeds_as_the_master_watch_when_read_back')),
    Case('setpoint_before_enable', None,
         'a setpoint or torque stored before the drives were enabled (a fault, '
         '`~/reset_faults`, then `~/enable` with no setpoint since)',
         'ignored: only setpoints and torques newer than the moment the drives were enabled '
         'reach them; the rollers stay at rest until a fresh one comes',
         'n/a (nothing moves)', None, '',
         'nothing to tell: the drives hold zero, as commanded', 'the next setpoint drives',
         ('test_reliability_stop_paths.py::'
          'test_setpoint_older_than_the_enable_fails_to_reach_the_drive',)),
    Case('torque_for_refused_velocity', None,
         'a velocity setpoint refused (beyond any `max_roller_speed`, non-finite, malformed) '
         'while '
         'dynamics_node goes on sending its feedforward',
         'zero velocity and zero torque offset; no torque offset goes out until a velocity '
         'setpoint is accepted again',
         'n/a: the refused setpoint\'s own RPDOs carry zero', None, '',
         'WARN `setpoints refused (beyond any max_roller_speed 5000 rad/s): …; commanding zero`, '
         'counted',
         'the next valid setpoint (and torque after it)',
         ('test_driver_node.py::test_torque_fails_to_follow_a_refused_velocity',)),
    Case('late_control_loop', None,
         'a drive loses power while the control loop is chronically late (each cycle 250 ms '
         'late, the bus thread running)',
         'as for a power loss: the other quick-stops; only time in which no frame at all was '
         'received is excused as a stall of this process',
         f'`heartbeat_timeout` + one late cycle + {M}: 0.35 + 0.26 s to the drive declared '
         'lost', round(0.35 + 0.26 + SCHEDULING_MARGIN, 3), '',
         'ERROR `stopping the drives: node 0x02 lost: no heartbeat for X s` with X the real '
         'silence, not the excused one',
         'as for a power loss',
         ('test_reliability_stop_paths.py::'
          'test_lost_drive_succeeds_being_found_on_time_under_a_late_control_loop',)),
    Case('drive_range', None,
         'roller setpoints beyond a drive\'s INTEGER32 target velocity (a 20-bit encoder, '
         '100:1 gear: beyond 128.7 rad/s)',
         '`max_roller_speed` beyond the range is refused when set; setpoints beyond it are '
         'scaled down together, the direction of travel kept',
         'n/a', None, '',
         'WARN `setpoints … exceed the drives\' INTEGER32 target velocity: both scaled by …`; '
         'the parameter set answers with the range',
         'nothing to recover',
         ('test_reliability_stop_paths.py::'
          'test_setpoints_beyond_the_drive_range_succeed_scaled_together_keeping_the_direction',)),
    Case('lost_drive_stop_frames', None,
         'a drive declared lost (silent) that may still be listening',
         'each cycle sends it RPDO1 quick stop with zero velocity, and RPDO2 zero, until the '
         'supervisor tries to configure it again',
         'n/a', None, '', 'as for a power loss', 'as for a power loss',
         ('test_reliability_stop_paths.py::'
          'test_lost_drive_succeeds_being_sent_a_quick_stop_and_zero_while_sync_goes_on',)),
    Case('bus_failure', 'bus error / bus-off / interface vanishes',
         'bus error / bus-off / interface vanishes',
         'error frames are counted; bus-off: the drives are re-configured with a quick stop; '
         'a vanished interface: the drives, unreachable, quick-stop by themselves; then all '
         'stay disabled',
         f'bus-off: to rest within `master_timeout` + {M} (quick stop on re-configuring); '
         f'interface gone: `master_timeout` + {M} to the drives stopping (their EMCY sent)',
         round(0.3 + SCHEDULING_MARGIN, 3),
         'bus-off: at rest 0.22-0.29 s; interface gone: drives stopping 0.23-0.30 s',
         'ERROR `stopping the drives: CAN bus failed: bus-off (error frame)`, WARN `CAN bus '
         'reopened (reconnect 1)`; bus status ERROR `disconnected: cannot open … (reason)` '
         'while gone, `reconnects`, `last bus error`, `error frames` (WARN `0 frames ignored, '
         '1 error frames` for one that is not bus-off)',
         'reopened with back-off (0.2 s doubling to 5 s), drives re-configured, then `~/enable`; '
         'no node restart',
         ('test_reliability_bus.py::test_bus_errors_fail_to_move_the_robot_and_bus_off_recovers',
          'test_reliability_bus.py::'
          'test_interface_vanishing_fails_to_move_the_robot_and_recovers')),
    Case('malformed_frames', 'malformed CAN frames (wrong DLC, unknown ids, garbage)',
         'malformed CAN frames (wrong DLC, unknown ids, garbage)',
         'ignored and counted by reason, by the driver and by the emulated drives; motion and '
         'new setpoints go on (a frame with the master\'s own RPDO id included)',
         'n/a (nothing stops)', None, '',
         'bus status WARN `31 frames ignored, 1 error frames`, `frames ignored: wrong length` '
         '/ `unknown id` / `remote frame` / `extended id`, `last malformed frame`',
         'nothing to recover',
         ('test_reliability_bus.py::test_malformed_frames_fail_to_disturb_and_are_counted',)),
    Case('sdo_timeout_at_boot', 'SDO timeout at boot', 'SDO timeout at boot',
         'the other drive is configured, nothing is enabled; the node stays up',
         'n/a (nothing moves): 3 requests and an abort per attempt, retried with back-off',
         None, '',
         'ERROR `node 0x02: SDO read 0x1000:00 timed out after 3 tries`; drive status ERROR '
         '`waiting for configuration: node 0x02: SDO read 0x1000:00 …`; `~/enable` answers '
         '`cannot enable: node 0x02 waiting for configuration: …`',
         'the drive answering (e.g. at its boot-up) is configured; enabled if `enable_on_start`',
         ('test_reliability_bus.py::'
          'test_sdo_timeout_at_boot_fails_naming_node_and_object_then_recovers',)),
    Case('position_wrap', 'position wrap at ±2³¹ increments', 'position wrap at ±2³¹ increments',
         'odometry continuous (within 2 % of the ground truth across the wrap); the unwrapped '
         'roller angle runs on past the int32 range',
         'n/a', None, '',
         'nothing to tell; a homing offset (a jump of the counter) is refused once as '
         '`joint_states rejected impossible_jump`',
         'nothing to recover',
         ('test_reliability_drives.py::test_position_wrap_succeeds_keeping_the_odometry_'
          'continuous',)),
    Case('parameters_out_of_range', 'out-of-range parameters at start or `ros2 param set`',
         'out-of-range parameters at start or `ros2 param set`',
         'refused; at start the default is used (the robot still comes up), at run time the '
         'previous value stays; a bus interface lacking a setting it needs is reported, not a '
         'crash',
         'n/a', None, '',
         'ERROR at start `parameter control_rate: override refused (…); using the default '
         '100.0`; the SetParameters answer gives the reason (`Parameter max_linear_accel out '
         'of range Min: 0.01, Max: 50.0, value: -1.0`, `can_channel: read once at start …`, '
         '`odom_frame and base_frame are both \'odom\'`); bus status ERROR `disconnected: '
         'cannot open socketcand can0 …: … missing 2 required positional arguments …`',
         'set a valid value',
         ('test_reliability_commands.py::'
          'test_out_of_range_parameters_fail_refused_with_the_reason',
          'test_reliability_bus.py::'
          'test_bus_without_its_settings_fails_to_open_and_the_node_stays_up')),
    Case('joint_states_out_of_order', 'out-of-order or duplicate joint states',
         'out-of-order or duplicate joint states',
         'refused; the odometry integrates the others (positions, so nothing is lost) and '
         'stays within 2 % of the ground truth, its time never running back. In one process '
         'an exact copy of a set the driver handed to dynamics_node (use_intra_process_comms) '
         'is dropped before the odometry, taken for the DDS copy of that set; the test runs '
         'dynamics_node over DDS, so that the odometry\'s own refusal is what it proves',
         'n/a', None, '',
         'WARN (one a second) `joint_states sample rejected (duplicate)` / `(out_of_order)`; '
         'odometry status counts each',
         'nothing to recover',
         ('test_reliability_drives.py::'
          'test_out_of_order_and_duplicate_joint_states_fail_to_make_the_odometry_jump',)),
    Case('beyond_traction', 'slope or acceleration beyond traction',
         'slope or acceleration beyond traction',
         'the simulator slips (or slides downhill with the rollers held); the feedforward '
         'acceleration is clamped to the grip',
         'n/a: reported within the 1 s diagnostics period', None, '',
         '`traction_margin` < 0; dynamics traction status WARN `ball slips: the demanded '
         'floor force exceeds the grip`; simulator '
         'status WARN `odometry diverges from the ground truth by X m (the ball slipped)`',
         'the margin recovers as the demand drops; the odometry error stays until '
         '`~/set_pose` or `~/reset_odometry`, then OK `odometry follows the ground truth`',
         ('test_reliability_drives.py::test_acceleration_beyond_traction_fails_to_hide_the_slip',
          'test_reliability_drives.py::test_slope_beyond_traction_fails_to_hide_the_slide')),
    Case('bad_stamps', None,
         'a stamp that is no time (sec < 0, nanosec ≥ 10⁹) on /cmd_vel (TwistStamped), '
         'roller_setpoints, joint_states or imu; a TwistStamped stamped over 0.25 s ahead',
         'refused, never a crash: cmd_vel_node ramps to zero at `max_linear_accel`, '
         'dynamics_node drops the sample; every node keeps running',
         'the stop from 0.5 m/s at 2 m/s²: 0.25 s', None,
         'to a zero setpoint 0.259-0.261 s (10 runs)',
         'WARN `cmd_vel rejected (malformed_stamp): TwistStamped header.stamp sec=-1 '
         'nanosec=0 is no time …; stopping`, `cmd_vel rejected (future_stamp): TwistStamped '
         'is stamped 3599.9 s ahead …`, `roller_setpoints sample rejected (bad_stamp): …`; '
         'each counted in /diagnostics',
         'the next well-stamped message is used',
         ('test_hostile_cmd_vel.py::'
          'test_malformed_stamps_fail_killing_the_node_and_stop_the_rollers',
          'test_hostile_cmd_vel.py::test_future_stamps_fail_defeating_the_stale_check',
          'test_hostile_dynamics.py::test_stamps_that_are_no_time_fail_to_end_the_executable')),
    Case('other_cmd_vel_type', None,
         'a Twist and a TwistStamped publisher on one /cmd_vel',
         'the type not followed is ignored, said once per publisher',
         'n/a', None, '',
         'WARN `geometry_msgs/msg/TwistStamped on /cmd_vel from [\'/teleop\'] is ignored: this '
         'node takes geometry_msgs/msg/Twist there (…; set cmd_vel_type to choose)`; '
         '`publishers of another type ignored` counted',
         'set `cmd_vel_type`, or one publisher',
         ('test_hostile_cmd_vel.py::'
          'test_a_publisher_of_the_other_type_fails_being_ignored_without_a_warn',)),
    Case('yaw_joint_roller', None,
         '`yaw_joint` set to a roller\'s name or a name with a hidden character; angular.z '
         'beyond the yaw limits',
         'refused (at start `\'\'` is used: angular.z reported and ignored); the yaw axis '
         'keeps its own `max_yaw_rate` and `max_yaw_accel`, 10 × beyond refused as absurd',
         'n/a', None, '',
         'the SetParameters answer / ERROR at start `yaw_joint \'roller_1_joint\' is a roller '
         'joint: the yaw rate would drive that roller directly, past every roller and platform '
         'limit; …`',
         'name the yaw axis\'s own joint',
         ('test_hostile_cmd_vel.py::test_yaw_joint_fails_being_a_roller_at_start_and_at_run_time',
          'test_hostile_cmd_vel.py::test_yaw_axis_succeeds_within_its_own_rate_and_acceleration')),
    Case('stop_defeating_changes', None,
         'run-time `max_linear_accel 0.01` (a stop from 3 m/s in 300 s), `publish_rate 1`, '
         '`cmd_vel_timeout 0`',
         'the first two refused (every stop from the speed limit within 5 s; setpoints at '
         '≥ 5 Hz, 2.5 within the driver\'s `setpoint_timeout`); a timeout of 0 is taken, with '
         'a WARN saying what it costs',
         'n/a', None, '',
         'the SetParameters answer `max_linear_accel 0.01 m/s^2: a stop from max_linear_speed '
         '3.0 m/s would take 300 s, more than 5.0 s (raise max_linear_accel to at least 0.6 '
         'm/s^2 …)`; WARN once `cmd_vel_timeout 0: the watchdog is off … (now 0.50 m/s) …`, '
         'cmd_vel status `watchdog timeout [s]: off`',
         'a valid value',
         ('test_hostile_cmd_vel.py::test_run_time_changes_fail_defeating_a_stop',)),
    Case('one_bad_override', None,
         'one invalid override beside valid ones at start (`gear_ratio:=10.0 '
         '"node_ids:=[1,1]"`), or `max_roller_speed` beyond the drives\' INTEGER32 at the '
         'configured gear and encoder',
         'only the overrides a broken rule names fall back to their defaults, the valid ones '
         'are kept; one that sets what a unit means (gear ratio, encoder, radii, node ids) '
         'leaves the drives disabled until restarted with valid values',
         'n/a (nothing moves)', None, '',
         'ERROR `parameter node_ids: override [1, 1] refused (node_ids must differ, got [1, '
         '1]); using the default [1, 2]` and `not enabling: node_ids refused at start, and '
         'the default would change what a unit means …`; bus status ERROR with that '
         'message; `~/enable` answers it; `max_roller_speed 128.7 rad/s needs a target '
         'velocity 0x60FF of 2147823510 increments/s, beyond INTEGER32 … at most 128.6 rad/s`',
         'restart with valid values',
         ('test_hostile_cmd_vel.py::'
          'test_driver_start_succeeds_keeping_gear_ratio_beside_duplicate_node_ids',
          'test_driver_node.py::'
          'test_node_fails_to_enable_when_a_unit_parameter_was_refused_at_start',
          'test_hostile_cmd_vel.py::test_start_overrides_succeed_kept_beside_refused_ones',
          'test_hostile_cmd_vel.py::'
          'test_declared_parameters_succeed_defaulting_only_what_a_broken_rule_names',
          'test_hostile_cmd_vel.py::'
          'test_driver_max_roller_speed_fails_beyond_the_int32_target_velocity',
          'test_hostile_cmd_vel.py::'
          'test_driver_max_roller_speed_fails_at_start_holding_the_unit_changes_back',
          'test_hostile_cmd_vel.py::test_driver_frames_fail_empty_at_start_and_at_run_time',
          'test_hostile_cmd_vel.py::test_tables_succeed_with_their_defaults_breaking_no_rule')),
    Case('ambiguous_joint_messages', None,
         'an ambiguous joint message (a duplicate name, one roller only, a name with a '
         'zero-width space, a length mismatch, 1000 entries) on roller_setpoints, '
         'feedforward_torque or joint_states',
         'one rule for every reader (`joint_message.py`): refused, the driver commands zero, '
         'dynamics_node gives no torque and the odometry does not move; a log line quotes at '
         'most 200 characters a field',
         'n/a', None, '',
         'WARN `setpoints refused (malformed: duplicate name): names […], values […]; '
         'commanding zero` (cut, `(1000 items)`), `roller_setpoints sample rejected '
         '(malformed): duplicate name: …`; counted',
         'the next well-formed message is used',
         ('test_driver_node.py::test_node_fails_taking_ambiguous_setpoints_and_says_why',
          'test_hostile_dynamics.py::'
          'test_ambiguous_setpoints_fail_to_give_torque_and_the_warn_says_why',
          'test_hostile_dynamics.py::'
          'test_ambiguous_joint_states_fail_to_move_the_odometry_and_are_counted')),
    Case('stamps_ahead', None,
         'joint_states, imu or setpoints stamped ahead of the node\'s clock (one joint_states '
         'an hour ahead with a 1e5 rad jump), or a sender whose clock jumps',
         'a sample over 0.1 s ahead is refused and real samples keep integrating (the '
         'odometry never jumps); a stream refused for its stamps for 1 s is taken again from '
         'its next sample, without moving; `~/reset_odometry` and `~/set_pose` forget the '
         'last stamp',
         'n/a', None, '',
         'WARN `joint_states sample rejected (future_stamp): stamped 3599.99 s ahead of this '
         'node\'s clock …`; after 1 s ERROR `joint_states: every sample refused for its stamp '
         'for 1 s; taking the stream again …`, odometry status ERROR for that second',
         'automatic after 1 s; at once with `~/reset_odometry` or `~/set_pose`',
         ('test_hostile_dynamics.py::'
          'test_joint_states_from_an_hour_ahead_fail_to_ruin_the_odometry',
          'test_hostile_dynamics.py::'
          'test_reset_and_set_pose_succeed_forgetting_a_stamp_the_stream_went_back_from',
          'test_hostile_dynamics.py::'
          'test_joint_states_refused_for_a_second_are_taken_again_with_an_error',
          'test_hostile_dynamics.py::test_imu_from_an_hour_ahead_fails_to_freeze_the_heading')),
    Case('absurd_finite_values', None,
         'absurd but finite values: an IMU yaw rate of 1e300, `set_pose` x = 1e300, a '
         'covariance of 1e308 or one that is not positive semi-definite; a 1000 N·m '
         'feedforward at rest',
         'refused by what a robot could produce (yaw rate ≤ 2000 °/s, variance ≤ 1e6, '
         'position ≤ 1e7 m, covariance symmetric PSD): heading, pose and /odom stay finite; the '
         'feedforward is clamped to the drives\' peak (2000 ‰), said once',
         'n/a', None, '',
         'WARN `imu sample rejected (impossible_yaw_rate): … 1e+300`, `set_pose rejected '
         '(impossible_position): …`, `(not_positive_semidefinite)`, each counted; WARN once '
         '`feedforward torque [1000.0, 1000.0] N·m beyond the drives\' peak 0.96 N·m: clamped '
         '…`, `torques clamped` counted',
         'the next valid message is used',
         ('test_hostile_dynamics.py::test_imu_yaw_rate_of_1e300_fails_to_turn_the_heading',
          'test_hostile_dynamics.py::test_set_pose_fails_on_absurd_values_and_odom_stays_finite',
          'test_driver_node.py::test_node_fails_taking_ambiguous_setpoints_and_says_why')),
    Case('check_drives_bad_input', None,
         'check_drives given a dictionary or argument it cannot use: an object of a wrong or '
         'unknown data type (0x60FF `DataType=0x7FFFFFFF`), an empty EDS, a directory, node '
         'ids outside 1..127, a bit rate outside 10 kbit/s..1 Mbit/s',
         'nothing sent: arguments are parsed and dictionaries read before any bus is opened',
         'n/a', None, '',
         '`0x60FF target velocity: in the dictionary, data type DOMAIN (or one canopen does '
         'not know); the driver needs INTEGER32`, exit 1; `drive EDS \'…\' is a directory, not '
         'an EDS or DCF file` / `… holds no object …` / argparse\'s `argument --node-ids: 0 is '
         'outside 1..127 …`, exit 2 (every case in src/omniball_driver/test/'
         'test_check_drives.py)',
         'correct the EDS or the argument',
         ('test_driver_dictionaries.py::test_check_drives_fails_naming_what_the_drive_refuses',)),
    Case('ball_blocked', None,
         'ball blocked: an obstacle holds the platform while the rollers push at 0.5 m/s '
         '(with `use_imu`)',
         'the odometry stops counting the rollers\' distance and integrates the IMU-fused '
         'velocity, its covariance growing; the drives keep their command (slip is an '
         'operating condition, not a fault)',
         f'0.3 s + {M} to the slip WARN, from the ground truth at the wall '
         '(`roller_stamp_uncertainty` 0.15 + `slip_time` 0.1 s); the odometry advancing '
         '≤ 10 % of the rollers\' 1.5 m during a 3 s block', round(0.3 + SCHEDULING_MARGIN, 3),
         'slip reported 0.26-0.29 s after the wall (0.34 s under heavy load); odometry '
         'advance 0.055-0.078 m of 1.5 m (3.7-5.2 %)',
         'WARN `slip: the ball slips at 0.51 m/s (rollers and imu disagree by 24.9 sigma); '
         'odometry follows the imu`; traction status WARN, `slipping: true`, slip speed, '
         'events, slip time; without an IMU the status says slip cannot be measured',
         'the obstacle gives way or the robot backs off: INFO `grip again after … s of slip; '
         'odometry follows the rollers`, `slip events` counted',
         ('test_slip.py::test_obstacle_succeeds_being_reported_as_slip_and_odometry_fails_to_'
          'run_away',)),
    Case('low_friction_floor', None,
         'low-friction floor (a patch of μ_T 0.05: 2.7 N of grip against the 22 N of 2 m/s²), '
         'and the IMU itself bad (NaN, stamps going back, frozen, silent)',
         'as for a blocked ball; bad IMU input is refused and counted, and slip is then '
         '"cannot be measured" (never reported from bad data); no false slip on a flat floor '
         'or a 10° slope with the default noise and a bias',
         'n/a: no bound asserted (reported within the test\'s wait)', None,
         'slip reported 0.22-0.28 s after a 1 m/s Twist from rest (0.58 s under load)',
         'as for a blocked ball; WARN `slip cannot be measured: …`, `imu rejected '
         'non_finite` / `out_of_order` / `frozen`, `imu silences` counted',
         'rolling off the patch: grip again; good IMU data: measured again',
         ('test_slip.py::test_low_friction_patch_succeeds_being_reported_as_slip',
          'test_slip.py::test_noisy_biased_imu_fails_to_report_slip_that_is_not_there',
          'test_slip.py::test_bad_imu_input_fails_to_be_reported_as_slip')),
    Case('random_inputs', None,
         'random CAN frames at the driver, random Twists through cmd_vel_node, random setpoint '
         'and torque messages at the driver (hypothesis)',
         'no node stops; every RPDO within ±`max_roller_speed` and ±2000 ‰, every setpoint '
         'and joint state finite; the driver drives again afterwards',
         'n/a', None, '',
         'as for the single cases (refusals counted; a forged EMCY or boot-up stops the drives '
         'with its reason)',
         '`~/reset_faults`, then `~/enable`',
         ('test_reliability_properties.py::test_driver_node_succeeds_surviving_random_frames',
          'test_reliability_properties.py::'
          'test_command_path_succeeds_keeping_random_twists_finite_and_bounded',
          'test_reliability_properties.py::'
          'test_driver_node_succeeds_refusing_random_setpoint_messages')),
    Case('load', None,
         'a 1 kHz /cmd_vel stream into bringup, and a 1 kHz setpoint stream into driver_node, '
         'half a minute each',
         'no backlog (what the executor cannot take, the keep-last-10 readers drop, oldest '
         'first; the rate taken in is make bench\'s: 62-87 Hz in the full suite this stop, 987 Hz '
         'at the last), RSS flat (< 1.5 MiB over 20 000 messages), '
         'joint_states and SYNC at ≥ 50 Hz (half the control rate), bus load < 20 % (RPDO '
         'inhibit 5 ms); the precise rates are `make bench`\'s',
         f'switched to zero at the end: deceleration + {M} to rest: 0.15 s',
         round(0.15 + SCHEDULING_MARGIN, 3),
         'cmd_vel: 987 Hz taken in, joint_states 99.5 Hz, RSS +0.02 MiB, at rest 0.20 s; '
         'setpoints: joint_states 98 Hz, bus load 9.1 %, at rest 0.07 s',
         'nothing (cmd_vel status `command rate [Hz]`, bus status `SYNC period mean [ms]` and '
         '`bus load [%]` show it)',
         'nothing to recover',
         ('test_reliability_load.py::'
          'test_cmd_vel_at_1khz_succeeds_for_half_a_minute_without_backlog',
          'test_reliability_load.py::'
          'test_setpoints_at_1khz_succeed_for_half_a_minute_without_backlog')),
    Case('process_stall', None,
         'the process of driver and simulator stalls (a long GC, a loaded machine, SIGSTOP) '
         'longer than every timeout',
         'a stall of the whole process (a collection holding the GIL, SIGSTOP) stops nothing: '
         'a drive that was not scheduled cannot know the master was silent, nor the master '
         'the drive; a really silent master is still found one deadline after the drives run '
         'again. What does stop the drives: the control thread alone kept from a core longer '
         'than `master_timeout` while the drives run (in this process or on the bus) - they '
         'cannot tell it from a dead master. Under one busy process per core for 60 s '
         '(`make bench`, five times, and eight runs more of its ordinary-thread case) no '
         'drive stopped falsely and every Twist reached the bus but one, in one run (a '
         'Twist whose RPDO1 was not steady before it counts as missed too), with the SYNC '
         'period\'s p99 5.1-7.9 ms, or 3.4-5.5 ms with `control_thread_priority` 50',
         'n/a (no false stop)', None, '',
         'no false `lost` or EMCY 0x8130 / 0x8250; the driver logs WARN `control loop did '
         'not run for … s (this process stalled) …`',
         'nothing to recover',
         ('test_reliability_stall.py::'
          'test_emulated_drive_succeeds_staying_enabled_through_its_own_stall',
          'test_reliability_stall.py::'
          'test_emulated_drive_succeeds_detecting_a_master_silent_through_its_stall',
          'test_reliability_stall.py::test_driver_node_succeeds_riding_through_a_stall_of_its_'
          'process',
          'test_reliability_stall.py::test_bringup_succeeds_riding_through_its_process_being_'
          'stopped')),
    Case('ros_side_dies', None,
         'the ROS side of driver_node dies (killed) while its control process runs on '
         '(`control_process: true`)',
         'the control process stops the drives as at a shutdown (quick stop, disabled, NMT '
         'pre-operational) and ends',
         '`master_timeout` to both drives out of OPERATION ENABLED: the control process '
         'reads the end of its command connection at once and quick-stops on its next cycle, '
         'before the drives would have stopped by themselves for a silent master',
         0.3, 'drives out of OPERATION ENABLED 0.007 s after the kill (their TPDO1)',
         'the control process logs WARN `the ROS side of driver_node ended: stopping the '
         'drives`, then `stopped: node 0x01 SWITCH ON DISABLED, …`',
         'a restarted driver_node starts a new control process, which resets the drives\' '
         'communication, configures and enables them',
         ('test_control_process.py::'
          'test_the_ros_side_killed_the_control_process_stops_the_drives_and_ends',)),
    Case('control_process_dies', None,
         'the control process dies (killed, crashed) under a running driver_node',
         'on a bus, each drive quick-stops by itself, its master silent (as for a killed '
         'driver, above); the embedded simulator ends with the control process; driver_node '
         'starts a new one (a new simulator in it) after `retry_delay`, doubling to '
         '`max_retry_delay`',
         'on a bus `master_timeout`, as for a killed driver; n/a on the embedded simulator',
         None, 'the new control process 0.2 s after the kill',
         'ERROR `control process killed by SIGKILL; restarting in 0.2 s (the drives stop: they '
         'no longer hear the master)`; meanwhile every drive status ERROR with that reason and '
         'the `control process` status ERROR, then WARN `running again after 1 unasked '
         'end(s), …` with `restarts` counted',
         'the new control process configures the drives; they are enabled again as '
         '`auto_enable` says (else `~/enable`)',
         ('test_control_process.py::'
          'test_driver_node_reports_a_killed_control_process_and_starts_another',)),
    Case('stale_shared_setpoint', None,
         'a setpoint in shared memory goes stale: the ROS side is alive but writes no more',
         'the control process commands zero, as for any setpoint stream that stopped; drives '
         'stay enabled',
         f'`setpoint_timeout` + {M} from when the ROS side wrote it (each setpoint carries '
         'that time) to zero in 0x60FF', round(0.5 + SCHEDULING_MARGIN, 3),
         'zero 0.507 s after the write (its RPDO1)',
         'the control process logs WARN `node 0x01: no setpoint for 0.50 s: commanding zero`',
         'the next setpoint is followed at once',
         ('test_control_process.py::'
          'test_a_setpoint_the_ros_side_stops_renewing_is_replaced_by_zero',)),
)


def bound(key: str) -> float:
    """Return the time-to-safe bound [s] of a case, as the tests assert it."""
    for case in CASES:
        if case.key == key:
            assert case.bound_s is not None, f'{key} has no time bound'
            return case.bound_s
    raise KeyError(key)


def _cell(text: str) -> str:
    return text.replace('|', '\\|').replace('\n', ' ')


def markdown_table(cases: tuple[Case, ...] = CASES) -> str:
    """Return the reliability table of doc/reliability.md: one row per case, its tests last."""
    lines = ['| case | safe state | time to safe state (asserted bound; measured) '
             '| what the user is told | recovery | tests |',
             '|---|---|---|---|---|---|']
    for case in cases:
        timing = case.time_to_safe
        if case.bound_s is not None:
            timing = f'≤ {case.bound_s:g} s: {timing}'
        if case.measured:
            timing += f'; measured: {case.measured}'
        tests = '<br>'.join(f'`{test}`' for test in case.tests)
        lines.append('| ' + ' | '.join(_cell(cell) for cell in (
            case.case, case.safe_state, timing, case.told, case.recovery, tests)) + ' |')
    return '\n'.join(lines)


def with_table(document: str, table: str | None = None) -> str:
    """Return the document with the text between the markers replaced by the table.

    The markers are appended first if the document has none.
    """
    table = markdown_table() if table is None else table
    if START_MARKER not in document:
        document = document.rstrip('\n') + f'\n\n{START_MARKER}\n{END_MARKER}\n'
    start = document.index(START_MARKER) + len(START_MARKER)
    return document[:start] + '\n' + table + '\n' + document[document.index(END_MARKER):]


if __name__ == '__main__':
    RELIABILITY_DOC.write_text(with_table(RELIABILITY_DOC.read_text()))
    sys.stdout.write(f'{RELIABILITY_DOC}: reliability table written ({len(CASES)} cases)\n')
