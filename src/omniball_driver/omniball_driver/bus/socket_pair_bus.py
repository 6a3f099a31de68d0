"""A CAN bus between two processes of this machine: one end of a Unix socket pair each.

The control process (:mod:`omniball_driver.control_process`) owns the driver's bus.
With the embedded simulator, the emulated drives stay in driver_node's process, where the
tests and the simulator's topics reach them; a ``SOCK_SEQPACKET`` pair stands in for the
wire between the two. It keeps each frame whole and in order, reaches no network, and an
end whose process ended reads as end of file, which the driver takes as a bus gone down.

Each frame carries its sender's ``time.time()``: python-can's virtual bus stamps a frame
when it is sent too, and the emulated drives meet a SYNC at the time it was sent.
A full socket drops the frame with an error, as SocketCAN does when its queue is full.
"""

from __future__ import annotations

import select
import socket
import struct
import threading
import time

import can

#: timestamp [s], arbitration id, flags (below), DLC, data.
_FRAME = struct.Struct('<dIBB8s')
_EXTENDED, _REMOTE, _ERROR = 1, 2, 4


def socket_pair() -> tuple[socket.socket, socket.socket]:
    """Return the two connected ends, neither inherited by child processes by default."""
    return socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)


def encode(msg: can.Message) -> bytes:
    """Return the frame as one datagram, stamped now if it carries no time."""
    flags = ((_EXTENDED if msg.is_extended_id else 0) | (_REMOTE if msg.is_remote_frame else 0)
             | (_ERROR if msg.is_error_frame else 0))
    return _FRAME.pack(msg.timestamp or time.time(), msg.arbitration_id, flags, msg.dlc,
                       bytes(msg.data))


def decode(datagram: bytes, channel: str) -> can.Message:
    """Return the frame of one datagram.

    :raises can.CanOperationError: for a datagram of another length.
    """
    if len(datagram) != _FRAME.size:
        raise can.CanOperationError(f'socket pair: a datagram of {len(datagram)} bytes, '
                                    f'not {_FRAME.size}')
    stamp, arbitration_id, flags, dlc, data = _FRAME.unpack(datagram)
    remote = bool(flags & _REMOTE)
    return can.Message(timestamp=stamp, arbitration_id=arbitration_id,
                       is_extended_id=bool(flags & _EXTENDED), is_remote_frame=remote,
                       is_error_frame=bool(flags & _ERROR), dlc=dlc,
                       data=b'' if remote else data[:dlc], channel=channel, check=False)


class SocketPairBus(can.BusABC):
    """One end of :func:`socket_pair` as a python-can bus.

    :param sock: the end; the bus owns it (``shutdown`` closes it).
    :param channel: the name received frames carry.
    """

    def __init__(self, sock: socket.socket, channel: str = 'socket-pair', **kwargs) -> None:
        self._socket = sock
        self._socket.setblocking(False)
        self.channel_info = f'socket pair {channel}'
        super().__init__(channel=channel, **kwargs)
        self._channel = channel

    def fileno(self) -> int:
        return self._socket.fileno()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        try:
            self._socket.send(encode(msg))
        except BlockingIOError as error:
            raise can.CanOperationError('socket pair: the peer is not reading (queue full)'
                                        ) from error
        except OSError as error:
            raise can.CanOperationError(f'socket pair: {error}') from error

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            ready, _, _ = select.select([self._socket], [], [], timeout)
            if not ready:
                return None, False
            datagram = self._socket.recv(64)
        except BlockingIOError:
            return None, False
        except (OSError, ValueError) as error:
            raise can.CanOperationError(f'socket pair: {error}') from error
        if not datagram:
            raise can.CanOperationError('socket pair: the other end closed')
        return decode(datagram, self._channel), False

    def shutdown(self) -> None:
        super().shutdown()
        self._socket.close()


class ReattachableSocketBus(can.BusABC):
    """The emulated drives' end: a wire that one control process after another plugs into.

    While no control process is attached (between one ending and the next starting), frames
    sent are dropped, as on a bus with no other node, and receiving waits; an end whose
    process ended is let go. :meth:`attach` plugs in the next one.
    """

    def __init__(self, channel: str = 'socket-pair', **kwargs) -> None:
        self._socket: socket.socket | None = None
        self._attached = threading.Condition()
        self.channel_info = f'socket pair {channel} (emulated drives)'
        super().__init__(channel=channel, **kwargs)
        self._channel = channel
        #: Frames dropped because no control process read them.
        self.dropped = 0

    def attach(self, sock: socket.socket) -> None:
        """Plug in a control process's peer end (the bus owns it), letting go of the last."""
        sock.setblocking(False)
        with self._attached:
            old, self._socket = self._socket, sock
            self._attached.notify_all()
        if old is not None:
            old.close()

    def _detach(self, sock: socket.socket) -> None:
        with self._attached:
            if self._socket is sock:
                self._socket = None
        sock.close()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        sock = self._socket
        if sock is None:
            self.dropped += 1
            return
        try:
            sock.send(encode(msg))
        except BlockingIOError:
            self.dropped += 1
        except OSError:
            self.dropped += 1
            self._detach(sock)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        sock = self._socket
        if sock is None:
            with self._attached:
                self._attached.wait_for(lambda: self._socket is not None, timeout)
            return None, False
        try:
            ready, _, _ = select.select([sock], [], [], timeout)
            datagram = sock.recv(64) if ready else None
        except BlockingIOError:
            return None, False
        except (OSError, ValueError):
            self._detach(sock)
            return None, False
        if datagram is None:
            return None, False
        if not datagram:
            self._detach(sock)
            return None, False
        return decode(datagram, self._channel), False

    def shutdown(self) -> None:
        super().shutdown()
        with self._attached:
            sock, self._socket = self._socket, None
        if sock is not None:
            sock.close()
