"""One control process and driver_node's ends of its channels.

:class:`ControlChannel` starts ``python -m omniball_driver.control_process.main`` and holds
this side's ends: the command connection (a Unix socket, requests answered within
:data:`ANSWER_TIMEOUT`), the shared rings with a wake-up pipe each way, and the socket the
control process sends its log records on. Its relay thread hands each feedback set to
``on_feedback`` and logs each record as this process's own, until the control process ends.
:class:`~omniball_driver.control_process.proxy.ControlProcess` starts one after another.
"""

from __future__ import annotations

import itertools
import logging
import os
import pickle
import select
import socket
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Connection
from typing import Callable, Sequence

from omniball_common.thread_names import show_to_os
from omniball_driver.bus.connection import BusSettings
from omniball_driver.bus.embedded_simulator import GroundTruth, Simulation
from omniball_driver.control_process.shared_rings import SetpointKind, SharedRings
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.controller.status import Feedback

logger = logging.getLogger(__name__)

#: How long a command waits for the control process's answer [s].
ANSWER_TIMEOUT = 1.0


class ControlChannel:
    """One control process and this side's ends of its channels.

    :param process: the control process.
    :param commands: the command connection.
    :param rings: this side's map of the shared rings.
    :param wake_in: write end of the setpoint wake-up pipe.
    :param wake_out: read end of the feedback wake-up pipe.
    :param log: this side's end of the socket the control process sends its log records on.
    :param on_feedback: called with each feedback set, on the relay thread.
    :param on_truth: called with each ground truth of the embedded simulator in it, before
        the feedback set of the same SYNC.
    """

    def __init__(self, process: subprocess.Popen, commands: Connection, rings: SharedRings,
                 wake_in: int, wake_out: int, log: socket.socket,
                 on_feedback: Callable[[Feedback], None] | None,
                 on_truth: Callable[[GroundTruth], None] | None = None) -> None:
        self.process = process
        self.started = time.monotonic()
        self._commands = commands
        self._rings = rings
        self._wake_in = wake_in
        self._wake_out = wake_out
        self._log = log
        self._on_feedback = on_feedback
        self._on_truth = on_truth
        self._requests = itertools.count()
        self._reader = threading.Thread(target=self._relay, name='control-process-relay',
                                        daemon=True)
        self._reader.start()
        show_to_os(self._reader)

    @classmethod
    def spawn(cls, settings: ControllerSettings, bus: BusSettings | None,
              simulation: Simulation | None,
              on_feedback: Callable[[Feedback], None] | None = None,
              on_truth: Callable[[GroundTruth], None] | None = None) -> ControlChannel:
        """Start a control process on ``bus``, or on the embedded ``simulation`` it runs."""
        joints = len(settings.node_ids)
        rings = SharedRings.create(joints)
        ours, theirs = socket.socketpair()
        wake_in_read, wake_in_write = os.pipe()
        wake_out_read, wake_out_write = os.pipe()
        log_ours, log_theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        passed = [theirs.fileno(), rings.fd, wake_in_read, wake_out_write, log_theirs.fileno()]
        arguments = [sys.executable, '-m', 'omniball_driver.control_process.main',
                     '--commands', str(theirs.fileno()), '--rings', str(rings.fd),
                     '--joints', str(joints), '--wake-in', str(wake_in_read),
                     '--wake-out', str(wake_out_write), '--log', str(log_theirs.fileno())]
        try:
            process = subprocess.Popen(arguments, pass_fds=passed, close_fds=True)
        finally:
            # The control process holds its ends now: a side that ends is seen by the other.
            theirs.close()
            log_theirs.close()
            os.close(wake_in_read)
            os.close(wake_out_write)
        os.set_blocking(wake_in_write, False)
        commands = Connection(ours.detach())
        commands.send((settings, bus, simulation))
        logger.info('control process %d started', process.pid)
        return cls(process, commands, rings, wake_in_write, wake_out_read, log_ours,
                   on_feedback, on_truth)

    def put(self, kind: SetpointKind, values: Sequence[float | None],
            stamp: int | None = None) -> None:
        """Write a setpoint record and wake the intake (one writer at a time)."""
        self._rings.put_setpoints(kind, values, time.monotonic(), stamp)
        try:
            os.write(self._wake_in, b'\0')
        except (BlockingIOError, OSError):
            pass                        # wake-ups pending (it reads the whole ring), or ended

    def ask(self, *command: object) -> object:
        """Return the answer to ``command`` (one caller at a time).

        :raises RuntimeError: why there is none (unreachable, or no answer in time).
        """
        request = next(self._requests)
        try:
            self._commands.send((request, *command))
            deadline = time.monotonic() + ANSWER_TIMEOUT
            while self._commands.poll(max(0.0, deadline - time.monotonic())):
                answered, answer = self._commands.recv()
                if answered != request:
                    continue            # the late answer to a request that timed out
                if isinstance(answer, Exception):
                    raise RuntimeError(f'control process refused {command[0]}: {answer}')
                return answer
        except (OSError, EOFError) as error:
            raise RuntimeError(f'control process unreachable: {error}') from error
        raise RuntimeError(f'control process {self.process.pid} did not answer in '
                           f'{ANSWER_TIMEOUT:.1f} s')

    def stop(self, timeout: float) -> None:
        """Have the control process stop the drives and end (killed after ``timeout``)."""
        try:
            self._commands.send((next(self._requests), 'stop'))
            self._commands.poll(timeout)
        except OSError:
            pass
        self.close(timeout)

    def close(self, timeout: float) -> None:
        """Wait for the process (killed after ``timeout``), then close this side's ends."""
        try:
            self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            logger.error('control process %d did not end in %.1f s: killed',
                         self.process.pid, timeout)
            self.process.kill()
            self.process.wait()
        self._commands.close()
        os.close(self._wake_in)
        self._reader.join()             # ends at the end of file of the ended process's pipe
        os.close(self._wake_out)
        self._log.close()
        self._rings.close()

    def _relay(self) -> None:
        """Hand on each feedback set and log record until the control process has ended."""
        sources = [self._wake_out, self._log]
        while sources:
            ready, _, _ = select.select(sources, [], [])
            if self._log in ready and not self._relay_log():
                sources.remove(self._log)
            if self._wake_out in ready:
                if not os.read(self._wake_out, 4096):
                    sources.remove(self._wake_out)
                truths = self._rings.truth.take()
                if truths and self._on_truth is not None:
                    self._on_truth(SharedRings.truth_of(truths[-1]))
                for record in self._rings.feedback.take():
                    if self._on_feedback is not None:
                        self._on_feedback(SharedRings.feedback_of(record))

    def _relay_log(self) -> bool:
        """Log one record of the control process's as this process's; False at its end."""
        try:
            datagram = self._log.recv(65536)
        except OSError:
            return False
        if not datagram:
            return False
        level, name, message = pickle.loads(datagram)
        logging.getLogger(name).log(level, message)
        return True
