"""A canopen Network that shows every frame it sends and receives, and its bus failures.

Transmitted frames are reported from :meth:`send_message` (the one path every SDO, NMT,
PDO, SYNC and heartbeat frame of the driver takes), received ones from a listener on the
bus notifier. This works on every python-can interface: none has to support
``receive_own_messages`` (the virtual bus does, but then canopen would also dispatch the
driver's own RPDOs back to itself).
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import can
from canopen import Network

from omniball_common.thread_names import show_to_os

FrameObserver = Callable[[can.Message], None]
ErrorObserver = Callable[[Exception], None]


class _ReceiveTap(can.Listener):
    """Hands received frames and receive errors to the network's observers.

    Its :meth:`stop` does nothing: the notifier stops its listeners on every disconnect,
    and the tap must survive reconnects.
    """

    def __init__(self, network: ObservedNetwork) -> None:
        self._network = network

    def on_message_received(self, msg: can.Message) -> None:
        self._network.on_frame(msg)

    def on_error(self, exc: Exception) -> None:
        # Handled, so the notifier thread keeps running until the driver reconnects; the
        # wait keeps a dead bus (whose recv fails at once) from spinning it.
        self._network.on_error(exc)
        self._network.receive_errors_paused.wait(self._network.NOTIFIER_CYCLE)

    def stop(self) -> None:
        """Nothing to release (see the class docstring)."""


class ObservedNetwork(Network):
    """canopen's Network with observers of every frame (``msg.is_rx`` gives the direction).

    :param bus: the python-can bus (injected; replace it with :meth:`reconnect`).
    :param on_frame: called with each frame sent or received.
    :param on_error: called when receiving fails (the interface vanished, …).
    :param channel: the channel name recorded with transmitted frames.
    """

    #: The notifier's receive timeout bounds how long a disconnect waits for its thread.
    NOTIFIER_CYCLE = 0.1

    def __init__(self, bus: can.BusABC | None, on_frame: FrameObserver,
                 on_error: ErrorObserver, channel: str | None = None) -> None:
        super().__init__(bus)
        self.channel = channel
        self.on_frame = on_frame
        self.on_error = on_error
        #: Set while disconnecting, so a failing receive thread ends without delay.
        self.receive_errors_paused = threading.Event()
        self.listeners.append(_ReceiveTap(self))

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        """Send one frame and report it.

        canopen's version, made safe against a bus that another thread is replacing: the
        bus is only swapped under ``send_lock``.

        :raises RuntimeError: while no bus is connected.
        :raises can.CanError: if the bus refuses the frame.
        """
        self._send(can.Message(is_extended_id=can_id > 0x7FF, arbitration_id=can_id,
                               data=data, is_remote_frame=remote))

    def send_remote_request(self, can_id: int, dlc: int) -> None:
        """Send a remote frame asking for ``dlc`` bytes (a node guard request asks for one)."""
        self._send(can.Message(is_extended_id=can_id > 0x7FF, arbitration_id=can_id,
                               is_remote_frame=True, dlc=dlc))

    def _send(self, msg: can.Message) -> None:
        with self.send_lock:
            if self.bus is None:
                raise RuntimeError('Not connected to CAN bus')
            self.bus.send(msg)
        self.check()
        # The bus has its copy; this one becomes the record of the transmission.
        msg.timestamp = time.time()
        msg.is_rx = False
        msg.channel = self.channel
        self.on_frame(msg)

    def connect(self) -> ObservedNetwork:  # type: ignore[override]
        """Start receiving on the current bus."""
        self.receive_errors_paused.clear()
        before = set(threading.enumerate())
        super().connect()
        # The threads connecting started are the notifier's receive threads.
        for thread in set(threading.enumerate()) - before:
            show_to_os(thread, 'can-notifier')
        return self

    def disconnect(self) -> None:
        """Stop receiving and shut the bus down; errors of a dead bus are not raised."""
        self.receive_errors_paused.set()
        # No receive callback sends, so holding the send lock while the notifier thread
        # is joined cannot deadlock; it keeps senders from seeing a half-closed bus.
        with self.send_lock:
            try:
                super().disconnect()
            except Exception:  # noqa: BLE001 - whatever broke the bus, it is being closed
                # The exception the receive thread met, re-raised by check().
                pass
            finally:
                self.bus = None
                self.notifier = None

    def reconnect(self, bus: can.BusABC) -> None:
        """Receive on a freshly opened bus (after :meth:`disconnect`)."""
        with self.send_lock:
            self.bus = bus
        self.connect()
