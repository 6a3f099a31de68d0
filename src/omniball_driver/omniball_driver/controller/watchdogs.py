"""The master's watches: a drive silent too long is lost, a setpoint too old is zero.

Threads: the control loop calls each method once per cycle, with the table's lock held;
the lock guards the counts here too. What the drives themselves watch (the master's
heartbeat, its RPDOs) is their business: the control loop feeds it.
"""

from __future__ import annotations

import logging

from omniball_driver.controller.drive_table import DriveTable
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.controller.stop_policy import StopPolicy

logger = logging.getLogger(__name__)


class Watchdogs:
    """Heartbeat watch (``heartbeat_timeout``) and setpoint age watch (``setpoint_timeout``).

    A drive's heartbeat, its guard responses or, for a drive with neither, its TPDOs reset
    ``last_heartbeat`` in its record; the watch only compares.

    :param table: the drives, and the lock.
    :param settings: the two timeouts.
    :param policy: told when a drive is lost.
    """

    def __init__(self, table: DriveTable, settings: ControllerSettings,
                 policy: StopPolicy) -> None:
        self._table = table
        self._settings = settings
        self._policy = policy
        #: Times a setpoint stream was lost (went stale while moving) and zero replaced it.
        self.setpoint_timeouts = 0
        #: The velocity_time of the setpoint this watch zeroed last, per node id: a stale
        #: torque behind it belongs to a lost stream, not to a stop.
        self._zeroed_velocity: dict[int, float] = {}

    def excuse(self, unobserved: float, now: float) -> None:
        """Excuse ``unobserved`` seconds in which this process could not receive.

        The heartbeat watch resumes where it stood (lock held). The drives' heartbeats of that
        time wait in the receive queue, or, with the drives emulated in this process, were not
        sent because they stalled too: either way no silence was observed. A drive really gone
        is found one heartbeat timeout later. The caller excuses only time in which no frame at
        all was received (:class:`~omniball_driver.bus.statistics.ReceiveGapMeter`): a control
        thread that is merely late while frames come in excuses nothing.
        """
        for drive in self._table.drives:
            drive.last_heartbeat = min(now, drive.last_heartbeat + unobserved)

    def watch_heartbeats(self, now: float) -> None:
        """Declare each operational drive silent for over ``heartbeat_timeout`` lost.

        Both drives stop, and the supervisor tries it again after its back-off (lock held).
        Until then the lost drive is still sent a zero target and a quick stop each cycle: one
        whose transmitter died may still be listening.
        """
        for drive in self._table.operational():
            silent = now - drive.last_heartbeat
            if silent > self._settings.heartbeat_timeout:
                # The silence as it was, not as excused: that is what the user must know.
                drive.lose(f'no heartbeat for {now - drive.heard_at:.2f} s', now)
                self._policy.fault(f'{drive.name} lost: {drive.problem}')

    def watch_setpoints(self, now: float) -> None:
        """Replace each setpoint older than ``setpoint_timeout`` by zero (lock held).

        The drives stay enabled, holding the rollers at rest.

        A velocity stream lost while non-zero is a fault the user must see: a WARN, counted
        in ``setpoint_timeouts`` once per drive, also when its torque offset (which comes
        after it) goes stale a cycle later. A stream whose last velocity was zero ended at a
        stop (the commander stopped the robot, then went quiet): only the torque offset
        computed for that stop is left, and it is zeroed with an INFO, not counted. A torque
        offset gone stale while the velocity setpoints go on is a lost stream of its own.
        """
        timeout = self._settings.setpoint_timeout
        for drive in self._table.drives:
            lost = False
            velocity_old = drive.velocity_setpoint != 0.0 and now - drive.velocity_time > timeout
            torque_old = drive.torque_setpoint != 0.0 and now - drive.torque_time > timeout
            if velocity_old or torque_old:
                drive.forget_lines()
            if velocity_old:
                drive.velocity_setpoint = 0.0
                self._zeroed_velocity[drive.node_id] = drive.velocity_time
                lost = True
            if torque_old:
                torque, drive.torque_setpoint = drive.torque_setpoint, 0.0
                if drive.velocity_setpoint != 0.0:
                    lost = True                    # the torques stopped, the setpoints not
                elif lost:
                    pass                           # the velocity's loss, counted once
                elif self._zeroed_velocity.get(drive.node_id) == drive.velocity_time:
                    logger.info('node 0x%02X: torque offset %.3g N·m of the lost setpoint '
                                'stream zeroed', drive.node_id, torque)
                else:
                    logger.info('node 0x%02X: setpoints ended at zero velocity: torque offset '
                                '%.3g N·m zeroed after %.2f s (a stop, not a lost stream)',
                                drive.node_id, torque, timeout)
            if lost:
                self.setpoint_timeouts += 1
                logger.warning('node 0x%02X: no setpoint for %.2f s: commanding zero',
                               drive.node_id, timeout)
