"""excite: drive the running suite with an exciting trajectory, recording what it does.

It drives through ``cmd_vel`` and records into a rosbag2 (``identify excite``; DESIGN §3a).

Waits until ``joint_states`` carries both rollers (both drives are up), then publishes Twist on
``cmd_vel`` once per SYNC period along :class:`~omniball_dynamics.identification.excitation.
Excitation`: joint_states are stamped with the drives' SYNC, so each SYNC period gets one
new target, and drives that interpolate from one target to the next (cyclic synchronous
velocity) follow the excitation as a line, not a staircase of commands whose phase drifts
against the SYNC. Each command is the excitation at its SYNC's time, so each step is the
excitation's own over one period, and so is its line torque. It goes out
:data:`COMMAND_PHASE` of a period after that SYNC, on the SYNC grid the stamps give, not
when the SYNC's joint_states arrive: under load they came 3.8 ms after their SYNC at the
median and 8.7 ms at p99 (doc/identify.md), and a setpoint sent on them often reached the
driver after the next SYNC. No command goes out while joint_states have stopped for
:data:`STALE_PERIODS` periods.

The excitation is scaled to the limits this node is given (the suite's parameter file:
speed, acceleration, roller speed, traction), stops, and closes the bag. Every message of
the recorded topics is written as it arrives, still serialised (``raw=True``), stamped with
its receive time as ``ros2 bag record`` does; a topic nobody publishes (``imu`` on a robot
without one) is simply absent from the bag. Ctrl-C stops the robot and keeps the bag.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from pathlib import Path

import numpy as np

from geometry_msgs.msg import Twist
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from sensor_msgs.msg import JointState

from omniball_common.parameter_spec import GEOMETRY_PARAMETERS, MAX_ROLLER_SPEED, ParameterSpec
from omniball_common.ros.parameters import DeclaredParameters
from omniball_dynamics.identification.bag_io import JOINT_NAMES, BagRecorder
from omniball_dynamics.identification.excitation import Excitation, Limits
from omniball_dynamics.platform_model import PLATFORM_PARAMETERS, PlatformParameters
from omniball_dynamics.ros.bag_recording import SUITE_TOPICS, record_topics
from omniball_kinematics.command_limiter import MAX_LINEAR_ACCEL, MAX_LINEAR_SPEED
from omniball_kinematics.roller_kinematics import RollerKinematics

#: [Hz] of the timer that starts, times out and ends the run (commands follow the SYNCs).
SUPERVISION_RATE = 10.0
#: A command goes out this share of a SYNC period after its SYNC.
COMMAND_PHASE = 0.2
#: joint_states older than this many periods: the suite stopped answering; no command.
STALE_PERIODS = 10
#: The SYNC period is the median of so many stamp differences.
PERIOD_SAMPLES = 16

EXCITE_PARAMETERS: tuple[ParameterSpec, ...] = (
    MAX_LINEAR_SPEED, MAX_LINEAR_ACCEL, MAX_ROLLER_SPEED, *GEOMETRY_PARAMETERS,
    *PLATFORM_PARAMETERS,
    ParameterSpec('excite_traction_margin', 0.3, 'traction margin the excitation keeps', '',
                  0.0, 0.95),
    ParameterSpec('excite_start_timeout', 30.0, 'give up when joint_states of both rollers '
                  'does not flow by then', 's', 1.0, 600.0),
)


class ExciteNode(Node):
    """Records, waits for the drives, drives the excitation, stops.

    ``finished`` is set with True when the bag is complete, False when the drives never came
    up.

    :param duration: [s] of motion; output: the bag directory; storage: 'mcap' or 'sqlite3'.
    """

    def __init__(self, duration: float, output: Path, storage: str = 'mcap',
                 speed_share: float = 0.6, accel_share: float = 0.6, **kwargs) -> None:
        super().__init__('identify_excite', **kwargs)
        p = DeclaredParameters(self, EXCITE_PARAMETERS)
        kinematics = RollerKinematics(p['roller_radius'], p['roller_angle'])
        limits = Limits(p['max_linear_speed'], p['max_linear_accel'], p['max_roller_speed'],
                        p['excite_traction_margin'])
        self.excitation = Excitation(duration, limits, PlatformParameters.from_values(p.values),
                                     kinematics, speed_share, accel_share)
        self._start_timeout = p['excite_start_timeout']
        self.finished = Future()
        self.output = output
        self.recorder = BagRecorder(output, storage)
        self._cmd_vel = self.create_publisher(Twist, 'cmd_vel', QoSProfile(depth=10))
        self._both_rollers = False
        self._created = time.monotonic()
        self._start: float | None = None
        #: [ns] the stamp of the first joint_states after the start: the excitation's zero.
        self._start_stamp: int | None = None
        #: [ns] the newest joint_states stamps, which give the SYNC grid.
        self._stamps: deque[int] = deque(maxlen=PERIOD_SAMPLES + 1)
        self._lock = threading.Lock()
        self._heard = threading.Event()
        self._stopping = threading.Event()
        self._commander = threading.Thread(target=self._command_on_grid, daemon=True,
                                           name='excite-commands')
        record_topics(self, self.recorder, SUITE_TOPICS, self._on_recorded)
        self.create_timer(1.0 / SUPERVISION_RATE, self._supervise)
        e = self.excitation
        self.get_logger().info(
            f'excitation: {e.duration:.0f} s + {e.stop:.0f} s stop, peak {e.peak_speed:.2f} '
            f'm/s, {e.peak_accel:.2f} m/s², roller {e.peak_roller_speed:.1f} rad/s; '
            f'recording to {output}; waiting for joint_states')

    def _on_recorded(self, topic: str, raw: bytes) -> None:
        if not topic.endswith('/joint_states'):
            return
        message = deserialize_message(raw, JointState)
        if not self._both_rollers:
            self._both_rollers = all(joint in message.name for joint in JOINT_NAMES)
        stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
        with self._lock:
            if self._stamps and stamp <= self._stamps[-1]:
                return                       # a stamp out of order gives no grid
            self._stamps.append(stamp)
            if self._start is not None and self._start_stamp is None:
                self._start_stamp = stamp
        self._heard.set()

    def _supervise(self) -> None:
        """Start once both rollers report, give up without them, end after the excitation."""
        if self.finished.done():
            return
        now = time.monotonic()
        if self._start is None:
            if self._both_rollers:
                with self._lock:
                    self._start = now
                self._commander.start()
                self.get_logger().info('joint_states has both rollers: driving the excitation')
            elif now - self._created > self._start_timeout:
                self.get_logger().error(f'no joint_states of both rollers within '
                                        f'{self._start_timeout:.0f} s: is the suite running, '
                                        f'are both drives up?')
                self._finish(False)
            return
        if now - self._start >= self.excitation.total:
            self._finish(True)

    @property
    def started_at(self) -> int | None:
        """Return the stamp [ns] of the SYNC the excitation started at (its zero), if any."""
        with self._lock:
            return self._start_stamp

    def _grid(self) -> tuple[int, int, int] | None:
        """Return (newest stamp, SYNC period, the excitation's zero) [ns], None before both."""
        with self._lock:
            if self._start_stamp is None or len(self._stamps) < 2:
                return None
            stamps = list(self._stamps)
            start = self._start_stamp
        return stamps[-1], int(np.median(np.diff(stamps))), start

    def _command_on_grid(self) -> None:
        """Command the excitation once per SYNC, :data:`COMMAND_PHASE` after it."""
        commanded: int | None = None          # [ns] the SYNC last commanded
        while not self._stopping.is_set():
            grid = self._grid()
            now = self.get_clock().now().nanoseconds
            if grid is None or now - grid[0] > STALE_PERIODS * grid[1]:
                self._heard.clear()
                self._heard.wait(0.1)
                continue
            newest, period, start = grid
            # The SYNCs are the newest stamp's grid; the next is the one after the last
            # commanded, or the newest one due where that is further on (a late wake-up).
            phase = round(COMMAND_PHASE * period)
            due_now = newest + (now - phase - newest) // period * period
            following = start if commanded is None else \
                newest + (round((commanded - newest) / period) + 1) * period
            sync = max(following, due_now)
            wait = sync + phase - now
            if wait > 0:
                self._stopping.wait(wait * 1e-9)
                continue
            t = (sync - start) * 1e-9
            if t >= self.excitation.total:
                return
            self._send(*(float(v) for v in self.excitation.velocity(t)))
            commanded = sync

    def _send(self, vx: float, vy: float) -> None:
        # A new message each time: the commander's thread and the executor both send.
        twist = Twist()
        twist.linear.x, twist.linear.y = vx, vy
        self._cmd_vel.publish(twist)

    def _stop_commanding(self) -> None:
        self._stopping.set()
        if self._commander.is_alive():
            self._commander.join()

    def _finish(self, complete: bool) -> None:
        self._stop_commanding()
        self._send(0.0, 0.0)
        self.recorder.close()
        counts = ', '.join(f'{topic} {count}' for topic, count in self.recorder.counts.items())
        self.get_logger().info(f'bag {self.output}: {counts or "no messages"}')
        self.finished.set_result(complete)

    def stop_safely(self) -> None:
        """Zero command and a complete bag, whatever ended the run."""
        self._stop_commanding()
        self._send(0.0, 0.0)
        self.recorder.close()
