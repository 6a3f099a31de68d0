"""demo: the whole suite on the simulator, driving the reference path through /cmd_vel.

`make run` starts this. It brings up cmd_vel_node, driver_node and dynamics_node in one
process (as `bringup` does), plus the ``demo`` node, which

1. waits for the drives (joint_states flowing, both enabled; if the driver does not enable
   them by itself, it asks ``driver_node/enable``),
2. publishes Twist on ``cmd_vel`` along the path (like the paper's Fig. 8),
3. prints a live status line: odometry against ground truth, roller speeds and torques,
   drive states,
4. stops, prints a summary and writes a PNG of commanded path, odometry and ground truth,
   with where dynamics_node reported slip marked (:mod:`omniball_driver.demo.track`),
5. with ``demo_bag`` set, records the run as a rosbag2 there (:mod:`.demo_bag`).

``--slip obstacle`` (or ``patch``) puts a wall or a low-friction patch on the simulator's
floor on the path's first leg and turns ``use_imu`` on
(:mod:`omniball_driver.demo.slip_scenarios`), as the launch argument ``slip:=`` does.

Ctrl-C at any point stops everything: zero command, drives disabled, the bag closed.

    demo [--slip obstacle] [--ros-args -p demo_path_length:=5.0 -p demo_output:=out/run.png]
"""

from __future__ import annotations

import argparse
import os
import sys
import textwrap
import time
from enum import Enum
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from omniball_common.parameter_spec import ParameterSpec
from omniball_common.ros.parameters import DeclaredParameters
from omniball_common.ros.process import checked_arguments, run_nodes
from omniball_driver.demo.slip_scenarios import SLIP_SCENARIOS, ros_arguments
from omniball_driver.demo.track import DemoTrack
from omniball_driver.ros.bringup import SUITE
from omniball_driver.ros.demo_bag import DemoBag
from omniball_driver.shared_config import with_shared_config
from omniball_kinematics.reference_path import PAPER_FIG8_PATH, command_at, duration, scaled

COMMAND_RATE = 20.0
STATUS_PERIOD = 0.5
#: After the path: time for the rollers to come to rest before the summary.
SETTLE_TIME = 1.5
ENABLE_RETRY_PERIOD = 2.0

DEMO_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('demo_path_length', 0.0, 'stretch the reference path to this length; '
                  '0 keeps it as defined', 'm', 0.0, 100.0),
    ParameterSpec('demo_output', 'out/demo_path.png', 'PNG written at the end of the run'),
    ParameterSpec('demo_start_timeout', 30.0, 'give up when the drives are not up by then',
                  's', 1.0, 600.0),
    ParameterSpec('demo_bag', '', 'record the run as a rosbag2 (MCAP) in this new directory; '
                  '"": no bag'),
)
#: The traction status of dynamics_node in /diagnostics ends with this.
TRACTION_STATUS = ': traction'


class Phase(Enum):
    WAITING = 'waiting for the drives'
    DRIVING = 'driving'
    SETTLING = 'stopping'
    DONE = 'done'


def _xy(msg: Odometry) -> tuple[float, float]:
    return msg.pose.pose.position.x, msg.pose.pose.position.y


def _seconds(msg: Odometry) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


class DemoCommander(Node):
    """Drives the reference path and reports; ``finished`` completes at the end."""

    def __init__(self, **kwargs) -> None:
        super().__init__('demo', **kwargs)
        self._params = DeclaredParameters(self, DEMO_PARAMETERS)
        segments = PAPER_FIG8_PATH
        if self._params['demo_path_length'] > 0.0:
            segments = scaled(segments, self._params['demo_path_length'])
        self.finished = Future()
        self.track = DemoTrack(segments)
        self._phase = Phase.WAITING
        self._created = time.monotonic()
        self._start = 0.0
        self._start_stamp = 0.0
        self._odom: Odometry | None = None
        self._truth: Odometry | None = None
        self._joints: JointState | None = None
        self._torques: JointState | None = None
        self._drive_states: dict[str, str] = {}
        # The driver enables on start-up by itself; ask only if it has not after a while.
        self._enable_asked = time.monotonic()
        self._tty = sys.stdout.isatty()
        self._bag: DemoBag | None = None
        if self._params['demo_bag']:
            self._bag = DemoBag(self, Path(self._params['demo_bag']))

        qos = QoSProfile(depth=10)
        self._cmd_vel = self.create_publisher(Twist, 'cmd_vel', qos)
        self.create_subscription(Odometry, 'odom', self._on_odom, qos)
        self.create_subscription(Odometry, 'sim/ground_truth', self._on_truth, qos)
        self.create_subscription(JointState, 'joint_states', self._on_joints, qos)
        self.create_subscription(JointState, 'feedforward_torque', self._on_torques, qos)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, qos)
        self._enable = self.create_client(SetBool, 'driver_node/enable')
        self._twist = Twist()
        self.create_timer(1.0 / COMMAND_RATE, self._on_tick)
        self.create_timer(STATUS_PERIOD, self._print_status)
        self._print(f'demo: {len(segments)} segments, {self.track.summary()["path_length"]:.2f} m'
                    f' in {duration(segments):.1f} s; waiting for the drives', end='\n')

    def _now(self) -> float:
        return time.monotonic() - self._start

    def _record(self, samples: list, msg: Odometry) -> None:
        if self._phase in (Phase.DRIVING, Phase.SETTLING):
            samples.append((_seconds(msg) - self._start_stamp, *_xy(msg)))

    def _on_odom(self, msg: Odometry) -> None:
        self._odom = msg
        self._record(self.track.odometry, msg)

    def _on_truth(self, msg: Odometry) -> None:
        self._truth = msg
        self._record(self.track.ground_truth, msg)

    def _on_joints(self, msg: JointState) -> None:
        self._joints = msg

    def _on_torques(self, msg: JointState) -> None:
        self._torques = msg

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith(TRACTION_STATUS) and self._phase in (Phase.DRIVING,
                                                                         Phase.SETTLING):
                values = {value.key: value.value for value in status.values}
                stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
                self.track.slip_status.append((stamp - self._start_stamp,
                                               values.get('slipping') == 'true'))
            if status.name.endswith(' drive'):
                joint = status.name.rsplit(' ', 2)[-2]
                values = {value.key: value.value for value in status.values}
                # The state itself: a drive that lacks a feature runs with a WARN message.
                self._drive_states[joint] = values.get('CiA 402 state', status.message)

    def _drives_enabled(self) -> bool:
        return len(self._drive_states) == 2 and all(
            state == 'OPERATION ENABLED' for state in self._drive_states.values())

    def _on_tick(self) -> None:
        if self._phase is Phase.WAITING:
            self._wait_for_drives()
        elif self._phase is Phase.DRIVING:
            t = self._now()
            self._send(*command_at(self.track.segments, t))
            if t >= duration(self.track.segments):
                self._phase = Phase.SETTLING
                self._settle_from = t
        elif self._phase is Phase.SETTLING:
            self._send(0.0, 0.0)
            if self._now() - self._settle_from >= SETTLE_TIME:
                self._finish()

    def _wait_for_drives(self) -> None:
        if self._joints is not None and self._drives_enabled():
            self._phase = Phase.DRIVING
            self._start = time.monotonic()
            self._start_stamp = self.get_clock().now().nanoseconds * 1e-9
            self._print('demo: drives enabled, driving the path', end='\n')
            return
        # Ask again while the drives are still booting: the driver refuses until both are up.
        now = time.monotonic()
        if self._joints is not None and self._drive_states and self._enable.service_is_ready() \
                and now - self._enable_asked > ENABLE_RETRY_PERIOD:
            self._enable_asked = now
            self._enable.call_async(SetBool.Request(data=True))
        if time.monotonic() - self._created > self._params['demo_start_timeout']:
            self._print(f'demo: the drives did not come up within '
                        f'{self._params["demo_start_timeout"]:.0f} s '
                        f'(states: {self._drive_states or "no diagnostics"})', end='\n')
            self.finished.set_result(False)

    def _send(self, vx: float, vy: float) -> None:
        self._twist.linear.x = vx
        self._twist.linear.y = vy
        self._cmd_vel.publish(self._twist)

    def _print(self, line: str, end: str = '') -> None:
        if self._tty and not end:
            sys.stdout.write('\r' + line.ljust(150)[:150])
        else:
            sys.stdout.write(line + '\n')
        sys.stdout.flush()

    def _print_status(self) -> None:
        if self._phase not in (Phase.DRIVING, Phase.SETTLING):
            return
        parts = [f't {self._now():5.1f} s', f'cmd ({self._twist.linear.x:5.2f},'
                 f'{self._twist.linear.y:5.2f}) m/s']
        if self._odom is not None:
            parts.append('odom ({:6.3f},{:6.3f})'.format(*_xy(self._odom)))
        if self._truth is not None:
            parts.append('truth ({:6.3f},{:6.3f})'.format(*_xy(self._truth)))
        if self._joints is not None and len(self._joints.velocity) == 2:
            parts.append('w ({:6.1f},{:6.1f}) rad/s'.format(*self._joints.velocity))
        if self._torques is not None and len(self._torques.effort) == 2:
            parts.append('τff ({:6.3f},{:6.3f}) N·m'.format(*self._torques.effort))
        parts.append('drives: ' + ', '.join(self._drive_states.values()))
        self._print(' | '.join(parts))

    def _finish(self) -> None:
        self._phase = Phase.DONE
        summary = self.track.summary()
        output = Path(self._params['demo_output'])
        self.track.plot(output)
        lines = [f'demo: done. path {summary["path_length"]:.2f} m; odometry ends '
                 f'{summary["final_odometry_to_command"]:.3f} m from the commanded end point']
        if summary['max_odometry_error'] is not None:
            lines.append(f'      odometry vs ground truth: max '
                         f'{summary["max_odometry_error"]:.4f} m '
                         f'({summary["max_error_percent_of_path"]:.2f} % of the path), final '
                         f'{summary["final_odometry_error"]:.4f} m')
        lines.append(f'      slip reported by dynamics_node: {summary["slip_spans"]} time(s)'
                     ' (marked red on the plot)')
        lines.append(f'      plot: {output}')
        if self._bag is not None:
            self._bag.close()
            lines.append(f'      bag: {self._bag.path} ({sum(self._bag.counts().values())} '
                         f'messages; ros2 bag play {self._bag.path})')
        self._print('\n'.join(lines), end='\n')
        self.finished.set_result(True)

    def stop_safely(self) -> None:
        """At the process's end (Ctrl-C too): the bag kept, with what it has."""
        if self._bag is not None:
            self._bag.close()


def _slip_option(args: list[str]) -> tuple[str, list[str]]:
    """Take ``--slip NAME`` out of the arguments before ``--ros-args``.

    :return: the name, and the other arguments. A name not in the table is argparse's
        one-line refusal, status 2.
    """
    ros = args.index('--ros-args') if '--ros-args' in args else len(args)
    parser = argparse.ArgumentParser(prog=os.path.basename(args[0]) if args else 'demo',
                                     add_help=False)
    parser.add_argument('--slip', choices=list(SLIP_SCENARIOS), default='none')
    options, rest = parser.parse_known_args(args[1:ros])
    return options.slip, [*args[:1], *rest, *args[ros:]]


def main(args: list[str] | None = None) -> None:
    slip, plain = _slip_option(sys.argv if args is None else args)
    # Checked before the shared config is put in, which would hide --help after --ros-args.
    arguments = checked_arguments(
        plain, __doc__.splitlines()[0],
        f'--slip {{{",".join(SLIP_SCENARIOS)}}}: make the simulated ball slip on the path '
        '(default none).\nWithout --params-file, the shared omniball.yaml. The demo\'s own '
        'parameters:\n'
        + '\n'.join(textwrap.fill(f'{spec.name} (default {spec.default!r}): {spec.summary()}',
                                  width=88, initial_indent='  ', subsequent_indent='      ')
                    for spec in DEMO_PARAMETERS))
    # Last, so that the scenario's values win over the parameter file's.
    run_nodes((*SUITE, DemoCommander), with_shared_config(arguments) + ros_arguments(slip))


if __name__ == '__main__':
    main()
