"""The control process: the drive controller where no executor shares its interpreter lock.

Started by :class:`~omniball_driver.control_process.proxy.ControlProcess` (driver_node's
side) as ``python -m omniball_driver.control_process.main``, with descriptors: the
command connection, the shared rings, a wake-up pipe each way and a socket for its log
records. It owns the bus, the control loop with its SYNC, the PDOs, the drive supervisor and
the watchdogs, exactly as the controller runs inside driver_node when ``control_process`` is
false. On the embedded simulator the emulated robot runs here too, on this process's
virtual channel as it would in driver_node's: a stall of this process then stops the
drives' clock with the master's, and is excused as one, where in two processes scheduled
apart the master would take a simulator that fell behind for drives gone silent.
driver_node asks for its ground truth and sets its floor over the command connection.

Threads here: the controller's own (control loop, supervisor, the bus notifier, which also
writes each feedback set into its ring and wakes the ROS side), the setpoint intake (woken
by the ROS side; it hands each new setpoint to the controller, which sends it at once as it
would from the executor) and the main thread, which answers commands. The ROS side ending in
any way (exit, crash, SIGKILL) closes the command connection: the drives are stopped (quick
stop, disable, pre-operational) and the process ends. A setpoint the ROS side wrote and then
fell silent after is a setpoint stream that stopped: the controller's setpoint watchdog,
which dates each setpoint by when the ROS side wrote it, replaces it by zero.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import pickle
import signal
import socket
import sys
import threading
from multiprocessing.connection import Connection

from omniball_common.thread_names import SWITCH_INTERVAL, show_to_os
from omniball_driver.bus.connection import BusSettings, open_bus
from omniball_driver.bus.embedded_simulator import EmbeddedSimulator
from omniball_driver.control_process.shared_rings import SetpointKind, SharedRings
from omniball_driver.controller.drive_controller import drive_controller
from omniball_driver.errors import BusUnavailable

logger = logging.getLogger('omniball_driver.control_process')

#: What driver_node may ask of the emulated robot here (VirtualRobot's methods).
SIMULATOR_COMMANDS = frozenset({'imu_truth', 'set_floor', 'set_platform'})
#: What the process writes to stderr where the ROS side cannot take it.
LOG_FORMAT = '[%(levelname)s] [%(created).9f] [control process %(process)d]: %(message)s'


class ToRosSide(logging.Handler):
    """Hands each log record to driver_node, which logs it as its own (to /rosout too).

    A record that cannot go (the ROS side ended, or is not reading) is written to stderr.
    """

    def __init__(self, sock: socket.socket) -> None:
        super().__init__(logging.INFO)
        self._socket = sock
        self._socket.setblocking(False)
        self._stderr = logging.StreamHandler(sys.stderr)
        self._stderr.setFormatter(logging.Formatter(LOG_FORMAT))

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self._socket.send(pickle.dumps((record.levelno, record.name, record.getMessage())))
        except OSError:
            self._stderr.emit(record)


class ControlSide:
    """The controller and the channels that feed it.

    :param commands: the command connection to the ROS side; its first message is the
        controller's settings, the bus (None on the embedded simulator) and the
        :class:`~omniball_driver.bus.embedded_simulator.Simulation` (None on a bus).
    :param rings: the shared memory.
    :param wake_in: read end of the pipe the ROS side writes a byte to after a setpoint.
    :param wake_out: write end of the pipe this side writes a byte to after a feedback set.
    """

    def __init__(self, commands: Connection, rings: SharedRings, wake_in: int,
                 wake_out: int) -> None:
        self._commands = commands
        self._rings = rings
        self._wake_in = wake_in
        self._wake_out = wake_out
        os.set_blocking(wake_out, False)
        settings, bus_settings, simulation = commands.recv()
        self.simulator: EmbeddedSimulator | None = None
        if simulation is not None:
            self.simulator = simulation.make()
            self.simulator.start()
            settings = dataclasses.replace(settings, can_channel=self.simulator.channel)
            bus, reopen = self.simulator.open_bus(), self.simulator.open_bus
        else:
            bus, reopen = self._bus(bus_settings)
        self.controller = drive_controller(bus, reopen, settings, self._on_feedback)
        self._intake = threading.Thread(target=self._take_setpoints, name='setpoint-intake',
                                        daemon=True)

    @staticmethod
    def _bus(bus_settings: BusSettings):
        def reopen():
            return open_bus(bus_settings)
        try:
            return open_bus(bus_settings), reopen
        except BusUnavailable as error:
            logger.error('%s; retrying with back-off', error)
            return None, reopen

    def run(self) -> None:
        """Run until the ROS side says stop or ends; the drives are stopped either way."""
        self.controller.start()
        self._intake.start()
        show_to_os(self._intake)
        try:
            self._answer_commands()
        finally:
            self.controller.stop()
            if self.simulator is not None:
                self.simulator.stop()

    def _answer_commands(self) -> None:
        while True:
            try:
                request, command, *arguments = self._commands.recv()
            except (EOFError, OSError):
                logger.warning('the ROS side of driver_node ended: stopping the drives')
                return
            if command == 'stop':
                self.controller.stop()
                self._commands.send((request, 'stopped'))
                return
            if command == 'status':
                answer = self.controller.status()
            elif command == 'enable':
                answer = self.controller.request_enable(*arguments)
            elif command == 'reset_faults':
                answer = self.controller.reset_faults()
            elif self.simulator is not None and command in SIMULATOR_COMMANDS:
                try:
                    answer = getattr(self.simulator.robot, command)(*arguments)
                except Exception as error:  # noqa: BLE001 - a bad request must not end it
                    answer = error
            else:
                answer = ValueError(f'unknown command {command!r}')
            try:
                self._commands.send((request, answer))
            except OSError:
                logger.warning('the ROS side of driver_node ended: stopping the drives')
                return

    def _take_setpoints(self) -> None:
        while True:
            try:
                woken = os.read(self._wake_in, 4096)
            except OSError:
                return
            if not woken:
                return                  # the ROS side ended: the main thread stops the drives
            for record in self._rings.setpoints.take():
                kind, values, written, stamp = SharedRings.setpoint_values(record)
                try:
                    if kind is SetpointKind.REFUSED:
                        self.controller.refuse_setpoints(now=written)
                    elif kind is SetpointKind.TORQUE:
                        self.controller.set_torque_offsets(values, now=written, stamp=stamp)
                    elif kind is SetpointKind.HOLD_TORQUE:
                        self.controller.set_hold_torques(values, stamp)
                    else:
                        self.controller.set_velocity_setpoints(values, now=written,
                                                               stamp=stamp)
                except ValueError as error:   # the ROS side checks them first: say so
                    logger.error('setpoint from shared memory refused: %s', error)

    def _on_feedback(self, feedback) -> None:
        self._rings.put_feedback(feedback)
        if self.simulator is not None:
            # The truth of the same instant rides along: driver_node publishes it with the
            # set and compares odometry with it, without asking for it.
            self._rings.put_truth(self.simulator.robot.ground_truth())
        try:
            os.write(self._wake_out, b'\0')
        except BlockingIOError:
            pass                        # the ROS side has wake-ups pending: it reads the ring


def _end(*_: object) -> None:
    """End on SIGTERM (a launch system ending the process group); ``run`` stops the drives."""
    raise SystemExit(0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--commands', type=int, required=True)
    parser.add_argument('--rings', type=int, required=True)
    parser.add_argument('--joints', type=int, required=True)
    parser.add_argument('--wake-in', type=int, required=True)
    parser.add_argument('--wake-out', type=int, required=True)
    parser.add_argument('--log', type=int, required=True)
    args = parser.parse_args(argv)
    # The driver's own messages, as driver_node logs them; canopen's only from WARN up.
    logging.basicConfig(level=logging.WARNING,
                        handlers=[ToRosSide(socket.socket(fileno=args.log))])
    logging.getLogger('omniball_driver').setLevel(logging.INFO)
    logging.getLogger('omniball_sim').setLevel(logging.INFO)
    sys.setswitchinterval(SWITCH_INTERVAL)
    # Ctrl-C reaches the whole process group: the ROS side decides when this side stops.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    side = ControlSide(Connection(args.commands), SharedRings.attach(args.rings, args.joints),
                       args.wake_in, args.wake_out)
    signal.signal(signal.SIGTERM, _end)
    side.run()
    return 0


if __name__ == '__main__':
    sys.exit(main())
