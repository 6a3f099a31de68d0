"""A CAN bus between the processes of one machine, on Unix datagram sockets: ``omniball_local``.

python-can's ``virtual`` interface joins the buses of one process only, and a SocketCAN
vcan needs a kernel module and the right to create it. With this interface driver_node and
sim_node (or any python-can program) share a bus from separate processes without either:

    can.Bus(interface='omniball_local', channel='robot1')

Every bus of a channel binds a datagram socket in the channel's folder (under
``$XDG_RUNTIME_DIR``, else the system's temporary folder, readable by its user only), and a
frame sent goes to every other socket there. Nothing leaves the machine.

As on a CAN bus, the sender never waits for a receiver: a receiver that does not keep up
loses the frames its socket has no room for (counted in :attr:`UnixSocketBus.dropped`),
and a socket whose process died is removed by the first sender that finds nobody reading
it. The room is the kernel's: ``net.unix.max_dgram_qlen`` datagrams per socket (10 on a
stock Linux, so a reader more than about ten frames behind loses the next ones, where a
SocketCAN socket buffers hundreds); ``sysctl net.unix.max_dgram_qlen=512`` as root gives
sockets created after it more.

Each frame carries its send time on the wall clock, as SocketCAN's kernel stamp does, so a
receiver's ``Message.timestamp`` says when the frame was on the bus, however late its
reader got to it. Classic CAN frames only (no CAN FD).

The interface is registered with python-can (entry point ``can.interface``) by this
package's installation.
"""

from __future__ import annotations

import itertools
import os
import secrets
import select
import socket
import struct
import tempfile
import time
from pathlib import Path

import can

#: Interface name, as ``can_interface`` and ``can.Bus(interface=...)`` take it.
INTERFACE = 'omniball_local'
#: One frame: send time [s since the epoch], identifier, flags, DLC, eight data bytes.
FRAME = struct.Struct('<dIBB8s')
EXTENDED, REMOTE, ERROR = 0x01, 0x02, 0x04
_numbers = itertools.count()


def channel_folder(channel: str) -> Path:
    """Return the folder whose sockets make up ``channel``."""
    base = os.environ.get('XDG_RUNTIME_DIR') or tempfile.gettempdir()
    return Path(base) / f'omniball-can-{os.getuid()}' / channel


class UnixSocketBus(can.BusABC):
    """One node's connection to a channel of ``omniball_local``.

    :param channel: the channel's name (letters, digits, ``-``, ``_``, ``.``).
    :param receive_own_messages: whether this bus also receives what it sends.
    :raises can.CanInitializationError: a name that is no channel, or a socket that cannot
        be made.
    """

    def __init__(self, channel: str = 'can0', receive_own_messages: bool = False,
                 **kwargs: object) -> None:
        name = str(channel)
        if not name or name.startswith('.') or not all(c.isalnum() or c in '-_.' for c in name):
            raise can.CanInitializationError(
                f'{INTERFACE} channel {name!r}: use letters, digits, -, _ and . only')
        self._folder = channel_folder(name)
        #: This bus's socket, one file of the channel's folder.
        # The random part: a process id of a dead process may come back, its file still there.
        self.socket_path = (self._folder /
                            f'{os.getpid()}-{next(_numbers)}-{secrets.token_hex(4)}.sock')
        try:
            self._folder.parent.mkdir(mode=0o700, exist_ok=True)
            self._folder.mkdir(mode=0o700, exist_ok=True)
            self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            self._socket.bind(str(self.socket_path))
            self._socket.setblocking(False)
        except OSError as error:
            raise can.CanInitializationError(
                f'{INTERFACE} channel {name!r} in {self._folder}: {error}') from error
        self._channel = name
        self._receive_own = receive_own_messages
        self._peers: list[str] = []
        self._listed: int | None = None
        #: Frames a receiver had no room for (each receiver counted once per frame).
        self.dropped = 0
        self.channel_info = f'{INTERFACE} {name} ({self._folder})'
        super().__init__(channel=name, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send ``msg`` to every other bus of the channel (``timeout`` is not needed: never waits).

        :raises can.CanOperationError: a CAN FD frame, or a bus already shut down.
        """
        if msg.is_fd or msg.dlc > 8:
            raise can.CanOperationError(f'{INTERFACE} carries classic CAN frames only')
        flags = ((EXTENDED if msg.is_extended_id else 0) | (REMOTE if msg.is_remote_frame else 0)
                 | (ERROR if msg.is_error_frame else 0))
        frame = FRAME.pack(time.time(), msg.arbitration_id, flags, msg.dlc, bytes(msg.data))
        if self._socket.fileno() < 0:
            raise can.CanOperationError(f'{INTERFACE} {self.channel_info}: bus shut down')
        for peer in self._current_peers():
            try:
                self._socket.sendto(frame, peer)
            except BlockingIOError:
                self.dropped += 1          # its queue is full: it loses this frame
            except ConnectionRefusedError:
                self._remove(peer)         # nobody reads it: its process is gone
            except FileNotFoundError:
                self._listed = None        # gone meanwhile: list again next time

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            ready, _, _ = select.select([self._socket], [], [], timeout)
            if not ready:
                return None, False
            data = self._socket.recv(FRAME.size)
        except BlockingIOError:
            return None, False             # another reader took it
        except (OSError, ValueError) as error:
            raise can.CanOperationError(f'{INTERFACE} receive failed: {error}') from error
        stamp, arbitration_id, flags, dlc, payload = FRAME.unpack(data)
        return can.Message(timestamp=stamp, arbitration_id=arbitration_id,
                           is_extended_id=bool(flags & EXTENDED),
                           is_remote_frame=bool(flags & REMOTE),
                           is_error_frame=bool(flags & ERROR), dlc=dlc,
                           data=b'' if flags & REMOTE else payload[:dlc],
                           channel=self._channel, is_rx=True), False

    def shutdown(self) -> None:
        """Leave the channel: the socket closes and its file goes."""
        super().shutdown()
        self._socket.close()
        try:
            self.socket_path.unlink()
        except FileNotFoundError:
            pass

    def _current_peers(self) -> list[str]:
        """Every socket of the channel but this bus's own (unless it hears itself).

        Listed again when the folder changed (a bus joined or left).
        """
        try:
            changed = os.stat(self._folder).st_mtime_ns
        except FileNotFoundError:
            return []
        if changed != self._listed:
            self._listed = changed
            own = self.socket_path.name
            self._peers = [str(self._folder / entry) for entry in os.listdir(self._folder)
                           if entry.endswith('.sock') and (self._receive_own or entry != own)]
        return self._peers

    def _remove(self, peer: str) -> None:
        try:
            os.unlink(peer)
        except FileNotFoundError:
            pass
        self._listed = None
