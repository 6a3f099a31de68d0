"""The object dictionary of one emulated drive as it runs.

canopen's LocalNode of the current boot, the values in it, and the check of every value stored
by SDO or RPDO.

canopen's :class:`~canopen.LocalNode` holds the values (its data store over the EDS
defaults) and serves them; each boot builds a new one, since a boot starts from the
defaults. A reset of communication keeps the application area (0x2000 and above) and
returns only the communication profile area to its defaults (CiA 301).

Every value about to be stored passes :class:`~omniball_sim.firmware.sdo_rules.SdoRules` (canopen's
write callback, which aborts the SDO or refuses the RPDO with SdoAbortedError) and is then
recorded, so that the drive acts on what was written once the request or RPDO is complete
(:meth:`DriveObjects.take_written`). Values the drive computes rather than stores come from
the read callback given at boot (:class:`omniball_sim.firmware.live_objects.LiveObjects`).

Not thread-safe by itself, like the rest of the drive: its owner serialises every call.
"""

from __future__ import annotations

from typing import Callable

import canopen
from canopen import objectdictionary

from omniball_sim.firmware.eds_files import DriveDictionary
from omniball_sim.firmware.nmt_protocol import OFF
from omniball_sim.firmware.sdo_rules import SdoRules

#: First index of the application area, which a reset of communication keeps.
APPLICATION_AREA = 0x2000

#: canopen's read callback: the value of a live object, None for a stored one.
ReadLive = Callable[..., int | None]


class DriveObjects:
    """The values of one drive (node ``node_id``) from its EDS, across its boots.

    :param node_id: CANopen node id.
    :param dictionary: the drive's EDS as
        :func:`~omniball_sim.firmware.eds_files.load_drive_dictionary` imported it.
    :param network: the network each boot's node joins.
    """

    def __init__(self, node_id: int, dictionary: DriveDictionary,
                 network: canopen.Network) -> None:
        self.node_id = node_id
        self.od = dictionary.od
        self.rules = SdoRules(self.od, self.value, dictionary.quirks)
        self._network = network
        #: canopen's node of the current boot; None while unpowered.
        self.node: canopen.LocalNode | None = None
        self._written: set[int] = set()

    # -- life cycle -----------------------------------------------------------------------
    def boot(self, keep_application: bool, read_live: ReadLive) -> None:
        """Make a new node from the EDS defaults, joined to the network in place of the old one.

        :param keep_application: a reset of communication: the application area keeps its
            values.
        :param read_live: the read callback of the objects the drive computes.
        """
        old_store = self.node.data_store if self.node is not None else {}
        self.shut_down()
        node = canopen.LocalNode(self.node_id, self.od)
        if keep_application:
            node.data_store.update({index: values for index, values in old_store.items()
                                    if index >= APPLICATION_AREA})
        node.add_read_callback(read_live)
        node.add_write_callback(self._check_write)
        self._network[self.node_id] = node
        self.node = node

    def shut_down(self) -> None:
        """Leave the network (power lost, or a boot replaces the node)."""
        if self.node is None:
            return
        self.node = None
        if self.node_id in self._network:
            del self._network[self.node_id]

    @property
    def nmt_state(self) -> str:
        """NMT state name as canopen spells it.

        :data:`~omniball_sim.firmware.nmt_protocol.OFF` while unpowered.
        """
        return self.node.nmt.state if self.node is not None else OFF

    # -- values ---------------------------------------------------------------------------
    def entry(self, index: int, subindex: int = 0) -> objectdictionary.ODVariable:
        """Return the EDS entry of ``index``:``subindex`` (KeyError where the EDS lacks it)."""
        entry = self.od[index]
        if isinstance(entry, objectdictionary.ODVariable):
            return entry
        return entry[subindex]

    def has(self, index: int, subindex: int = 0) -> bool:
        """Whether the drive's EDS defines ``index``:``subindex``."""
        if index not in self.od:
            return False
        entry = self.od[index]
        return isinstance(entry, objectdictionary.ODVariable) or subindex in entry

    def value(self, index: int, subindex: int = 0) -> int | str | bytes:
        """Return current value of an OD entry, as an SDO upload would return it.

        :raises RuntimeError: the drive is not powered.
        """
        node = self._powered_node()
        return self.entry(index, subindex).decode_raw(node.get_data(index, subindex))

    def value_or(self, default: int, index: int, subindex: int = 0) -> int:
        """Return the value of an optional object, ``default`` where the EDS lacks it."""
        return self.value(index, subindex) if self.has(index, subindex) else default

    def encoded(self, index: int, subindex: int) -> bytes:
        """Return the encoded value, as a TPDO carries it.

        :raises RuntimeError: the drive is not powered.
        """
        return self._powered_node().get_data(index, subindex)

    def store(self, index: int, subindex: int, data: bytes) -> None:
        """Store an encoded value received in an RPDO.

        :raises canopen.sdo.SdoAbortedError: the value is refused (:class:`SdoRules`).
        """
        self._powered_node().set_data(index, subindex, data)

    def take_written(self) -> set[int]:
        """Return the indices stored since the last call, to act on."""
        written, self._written = self._written, set()
        return written

    def _powered_node(self) -> canopen.LocalNode:
        if self.node is None:
            raise RuntimeError(f'drive 0x{self.node_id:02X} is not powered')
        return self.node

    def _check_write(self, index: int, subindex: int, od: objectdictionary.ODVariable,
                     data: bytes) -> None:
        """Refuse, as canopen's write callback, what a real drive refuses.

        :raises SdoAbortedError: for a write a real drive refuses.
        """
        self.rules.check_write(index, subindex, od, data, self.nmt_state)
        self._written.add(index)
