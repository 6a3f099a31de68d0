"""The control process: the drive controller where no executor shares its interpreter lock.

Started by :class:`~omniball_driver.control_process.proxy.ControlProcess` (driver_node's
side) as ``python -m omniball_driver.control_process.main``, with descriptors: the
command connection, the shared rings, a wake-up pipe each way and, on the embedded
simulator, this process's end of the socket pair to the emulated drives. It owns the bus,
the control loop with its SYNC, the PDOs, the drive supervisor and the watchdogs, exactly as
the controller runs inside driver_node when ``control_process`` is false.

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
import signal
import socket
import sys
import threading
from multiprocessing.connection import Connection

from omniball_common.thread_names import SWITCH_INTERVAL, show_to_os
from omniball_driver.bus.connection import BusSettings, open_bus
from omniball_driver.bus.socket_pair_bus import SocketPairBus
from omniball_driver.control_process.shared_rings import SetpointKind, SharedRings
from omniball_driver.controller.drive_controller import DriveController
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.errors import BusUnavailable, DriverError

logger = logging.getLogger('omniball_driver.control_process')

#: What the process writes to stderr (the driver's console or launch log).
LOG_FORMAT = '[%(levelname)s] [%(created).9f] [control process %(process)d]: %(message)s'


class ControlSide:
    """The controller and the two channels that feed it.

    :param commands: the command connection to the ROS side.
    :param rings: the shared memory.
    :param wake_in: read end of the pipe the ROS side writes a byte to after a setpoint.
    :param wake_out: write end of the pipe this side writes a byte to after a feedback set.
    """

    def __init__(self, commands: Connection, rings: SharedRings, wake_in: int, wake_out: int,
                 simulated_bus: socket.socket | None) -> None:
        self._commands = commands
        self._rings = rings
        self._wake_in = wake_in
        self._wake_out = wake_out
        os.set_blocking(wake_out, False)
        settings, bus_settings = commands.recv()
        self._settings: ControllerSettings = settings
        bus, reopen = self._bus(bus_settings, simulated_bus)
        try:
            self.controller = DriveController(bus, reopen, settings, self._on_feedback)
        except DriverError as error:
            # Only the CAN log can fail here: drive without it rather than not at all.
            logger.error('%s; running without a CAN log', error)
            self.controller = DriveController(
                bus, reopen, dataclasses.replace(settings, can_log_file=''), self._on_feedback)
        self._intake = threading.Thread(target=self._take_setpoints, name='setpoint-intake',
                                        daemon=True)

    @staticmethod
    def _bus(bus_settings: BusSettings | None, simulated_bus: socket.socket | None):
        if simulated_bus is not None:
            # One wire to the emulated drives: reopening after a failure means this one
            # again (its end is kept: the bus closes its own duplicate).
            def reopen():
                return SocketPairBus(simulated_bus.dup(), 'embedded simulator')
            return reopen(), reopen

        def reopen_real():
            return open_bus(bus_settings)
        try:
            return open_bus(bus_settings), reopen_real
        except BusUnavailable as error:
            logger.error('%s; retrying with back-off', error)
            return None, reopen_real

    def run(self) -> None:
        """Run until the ROS side says stop or ends; the drives are stopped either way."""
        self.controller.start()
        self._intake.start()
        show_to_os(self._intake)
        try:
            self._answer_commands()
        finally:
            self.controller.stop()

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
                kind, values, written = SharedRings.setpoint_values(record)
                try:
                    if kind is SetpointKind.REFUSED:
                        self.controller.refuse_setpoints(now=written)
                    elif kind is SetpointKind.TORQUE:
                        self.controller.set_torque_offsets(values, now=written)
                    else:
                        self.controller.set_velocity_setpoints(values, now=written)
                except ValueError as error:   # the ROS side checks them first: say so
                    logger.error('setpoint from shared memory refused: %s', error)

    def _on_feedback(self, feedback) -> None:
        self._rings.put_feedback(feedback)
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
    parser.add_argument('--simulated-bus', type=int)
    args = parser.parse_args(argv)
    # The driver's own messages, as driver_node logs them; canopen's only from WARN up.
    logging.basicConfig(level=logging.WARNING, format=LOG_FORMAT, stream=sys.stderr)
    logging.getLogger('omniball_driver').setLevel(logging.INFO)
    sys.setswitchinterval(SWITCH_INTERVAL)
    # Ctrl-C reaches the whole process group: the ROS side decides when this side stops.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    simulated = (socket.socket(fileno=args.simulated_bus)
                 if args.simulated_bus is not None else None)
    side = ControlSide(Connection(args.commands), SharedRings.attach(args.rings, args.joints),
                       args.wake_in, args.wake_out, simulated)
    signal.signal(signal.SIGTERM, _end)
    side.run()
    return 0


if __name__ == '__main__':
    sys.exit(main())
