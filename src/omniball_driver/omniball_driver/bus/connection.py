"""Opening the CAN bus, and the back-off between attempts to reopen it."""

from __future__ import annotations

from dataclasses import dataclass

import can

from omniball_driver.errors import BusUnavailable


@dataclass(frozen=True)
class BusSettings:
    """A python-can interface, channel and bit rate.

    The parameters ``can_interface``, ``can_channel``, ``can_bitrate``.
    """

    interface: str
    channel: str
    bitrate: int

    def __str__(self) -> str:
        return f'{self.interface} {self.channel} at {self.bitrate} bit/s'


def open_bus(settings: BusSettings) -> can.BusABC:
    """Open the bus; the driver sees only frames of other nodes (no own-message echo).

    :raises BusUnavailable: with python-can's or the kernel's reason (no such interface,
        address family not supported, driver library missing, a setting the interface
        needs and was not given, …).
    """
    try:
        return can.Bus(interface=settings.interface, channel=settings.channel,
                       bitrate=settings.bitrate, receive_own_messages=False)
    # TypeError: an interface missing a required argument (socketcand without its host).
    except (can.CanError, OSError, ValueError, ImportError, TypeError) as error:
        raise BusUnavailable(f'cannot open {settings}: {error}') from error


class Backoff:
    """Delays growing geometrically from ``initial`` to ``maximum`` until :meth:`reset`.

    :param initial: first delay [s].
    :param maximum: longest delay [s].
    :param factor: growth per attempt.
    """

    def __init__(self, initial: float, maximum: float, factor: float = 2.0) -> None:
        if not 0 < initial <= maximum or factor < 1:
            raise ValueError('need 0 < initial <= maximum and factor >= 1')
        self._initial = initial
        self._maximum = maximum
        self._factor = factor
        self._next = initial

    def next_delay(self) -> float:
        """Return the delay before the next attempt; each call lengthens the following one."""
        delay = self._next
        self._next = min(self._maximum, self._next * self._factor)
        return delay

    def reset(self) -> None:
        """Start again from ``initial``: an attempt succeeded."""
        self._next = self._initial
