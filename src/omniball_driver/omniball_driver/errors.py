"""Exceptions of the driver library, each message naming the drive and the object concerned.

And the log of those no branch expected.

The SDO errors subclass canopen's own so that canopen's PDO code, which catches
``SdoAbortedError`` to work around drives with fixed mapping counts, still recognises them.
"""

from __future__ import annotations

import logging

from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from omniball_driver.fault_codes import describe_sdo_abort


class DriverError(Exception):
    """Base of every error the driver reports."""


class BusUnavailable(DriverError):
    """The CAN bus could not be opened, or failed while in use."""


class BootError(DriverError):
    """A drive could not be brought up (not found, refused a setting, wrong mode)."""


class IncompatibleDrive(DriverError):
    """The drive lacks, or refuses, something motion needs.

    Configuring it again cannot help until the drive changes (it boots again) or the user asks
    (``~/reset_faults``).
    """


class DictionaryError(DriverError):
    """A drive dictionary file that cannot be read."""


def _object(index: int, subindex: int) -> str:
    return f'0x{index:04X}:{subindex:02X}'


class SdoFailure(DriverError, SdoCommunicationError):
    """An SDO request got no (or no valid) answer, however often it was sent.

    :param operation: ``read`` or ``write``.
    :param reason: e.g. ``timed out after 3 tries``.
    """

    def __init__(self, node_id: int, operation: str, index: int, subindex: int,
                 reason: str) -> None:
        super().__init__(f'node 0x{node_id:02X}: SDO {operation} {_object(index, subindex)} '
                         f'{reason}')
        self.node_id = node_id
        self.index = index
        self.subindex = subindex


class SdoAbort(DriverError, SdoAbortedError):
    """A drive refused an SDO request with an abort code."""

    def __init__(self, node_id: int, operation: str, index: int, subindex: int,
                 code: int) -> None:
        DriverError.__init__(self, f'node 0x{node_id:02X}: SDO {operation} '
                             f'{_object(index, subindex)} aborted: {describe_sdo_abort(code)}')
        self.code = code
        self.node_id = node_id
        self.index = index
        self.subindex = subindex

    def __str__(self) -> str:
        return str(self.args[0])

    # SdoAbortedError compares by code (and so is unhashable); keep that meaning, and hash
    # the same way so the exception can sit in sets such as traceback's seen-set.
    def __eq__(self, other: object) -> bool:
        return isinstance(other, SdoAbortedError) and self.code == other.code

    def __hash__(self) -> int:
        return hash(self.code)


class UnexpectedErrors:
    """Exceptions no branch expected, caught by a thread that must go on.

    Such threads: the control loop (the drives watch its SYNC); the supervisor (it recovers
    the drives). Each is logged once per distinct text, with its traceback: a broken drive
    may raise the same one each cycle.

    :param where: the thread, named in each line.
    :param log: the logger of the module that catches them.
    """

    def __init__(self, where: str, log: logging.Logger) -> None:
        self._where = where
        self._log = log
        self._seen: set[str] = set()

    def report(self, error: Exception) -> None:
        text = f'{self._where}: {type(error).__name__}: {error}'
        if text not in self._seen:
            self._seen.add(text)
            self._log.error('%s', text, exc_info=error)
