"""Writing one drive's PDO layouts to it by SDO, as CiA 301 re-maps a PDO (DESIGN §4).

The step of :mod:`omniball_driver.drive.configuration` that maps RPDO1/TPDO1 (required),
RPDO2 (feedforward) and TPDO2 (position and torque feedback), and switches off the PDOs it
does not use. The sequence is CiA 301's: COB-ID bit 31 set, sub 0 = 0, the entries, sub 0 =
n, COB-ID valid again, keeping the bits the drive reports for RTR and frame format. A drive
that refuses an optional PDO, or one of its entries, costs the feature it carries.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

from canopen.sdo import SdoClient

from omniball_common import cia301
from omniball_driver.drive.capabilities import OPTIONAL_FEEDBACK, PdoLayout
from omniball_driver.errors import SdoAbort


class PdoMapper:
    """Maps the PDOs of one drive (blocking SDO, within its configuration attempt).

    :param sdo: the drive's SDO client.
    :param node_id: the drive's node id, which its predefined COB-IDs add.
    :param missing: feature → why the dictionary does not offer it
        (:attr:`~omniball_driver.drive.capabilities.DriveCapabilities.missing`).
    :param degrade: told (feature, how it works instead) for each feature lost.
    """

    def __init__(self, sdo: SdoClient, node_id: int, missing: dict[str, str],
                 degrade: Callable[[str, str], None]) -> None:
        self._sdo = sdo
        self._node_id = node_id
        self._missing = missing
        self._degrade = degrade

    def map(self, layout: PdoLayout) -> None:
        """Re-map one PDO as CiA 301 does; the drive's own COB-ID bits 29 and 30 are kept.

        By raw SDO with the types CiA 301 gives these records (COB-ID and entries
        UNSIGNED32, the rest UNSIGNED8): many EDS files list only some of their entries.
        """
        communication, mapping = layout.communication, layout.mapping
        current = int.from_bytes(self._sdo.upload(communication, 1)[:4], 'little')
        kept = cia301.RTR_NOT_ALLOWED | cia301.COB_ID_EXTENDED
        cob_id = layout.cob_id(self._node_id) | current & kept
        self._download(communication, 1, cob_id | cia301.PDO_INVALID, 4)
        self._download(communication, 2, layout.transmission_type, 1)
        self._download(mapping, 0, 0, 1)
        for subindex, entry in enumerate(layout.entries, start=1):
            self._download(mapping, subindex, entry.mapping, 4)
        self._download(mapping, 0, len(layout.entries), 1)
        self._download(communication, 1, cob_id, 4)

    def optional(self, layout: PdoLayout | None, feature: str) -> PdoLayout | None:
        """Map a PDO that only ``feature`` needs; None, the feature lost, if it cannot be."""
        if layout is None:
            self._degrade(feature, self._missing[feature])
            return None
        try:
            self.map(layout)
            return layout
        except SdoAbort as error:
            return self._lost(layout, feature, error)

    def _lost(self, layout: PdoLayout, feature: str, error: SdoAbort) -> None:
        """Switch off a PDO the drive refused to map, and say ``feature`` is lost; None."""
        self.switch_off(layout.receive, layout.number)
        self._degrade(feature, f'unavailable ({error})')

    def feedforward(self, layout: PdoLayout | None, at_sync: bool) -> PdoLayout | None:
        """RPDO2 (0x60B2); with ``at_sync``, synchronous: it takes effect at the next SYNC.

        An interpolating drive's torque offset belongs to the line the next SYNC starts. A
        drive that applies 0x60B2 as it is written (asynchronous RPDO2) would put a torque
        sent between SYNCs on the line it is still drawing, for the rest of that period;
        some firmware latches it at SYNC in cyclic synchronous modes (the emulated drive
        does), CiA 301 has every drive do so for a synchronous RPDO. A drive that refuses
        a synchronous RPDO2 gets it asynchronous, and says so.
        """
        if layout is None or not at_sync:
            return self.optional(layout, 'feedforward')
        synchronous = dataclasses.replace(layout,
                                          transmission_type=cia301.TRANSMISSION_EVERY_SYNC)
        try:
            self.map(synchronous)
            return synchronous
        except SdoAbort as error:
            if (error.index, error.subindex) != (layout.communication, 2):
                return self._lost(layout, 'feedforward', error)
            mapped = self.optional(layout, 'feedforward')
            if mapped is not None:
                self._degrade('feedforward', f'each torque offset applies on reception, '
                              f'within the line before its SYNC (synchronous RPDO2 refused: '
                              f'{error})')
            return mapped

    def feedback(self, layout: PdoLayout | None) -> PdoLayout | None:
        """TPDO2 with what of 0x6064 and 0x6077 the drive maps.

        An entry it refuses is dropped (its abort names the sub-index) and the rest mapped
        again.
        """
        for index, (feature, without) in OPTIONAL_FEEDBACK.items():
            if layout is None or index not in layout.indices():
                self._degrade(feature, self._missing.get(feature, f'{without} (no TPDO2)'))
        while layout is not None:
            try:
                self.map(layout)
                return layout
            except SdoAbort as error:
                refused = (layout.entries[error.subindex - 1].index
                           if error.index == layout.mapping and
                           1 <= error.subindex <= len(layout.entries) else None)
                if refused is None:
                    dropped, layout = layout.indices(), None
                else:
                    dropped, layout = (refused,), layout.without(refused)
                for index in dropped:
                    feature, without = OPTIONAL_FEEDBACK[index]
                    self._degrade(feature, f'{without} ({error})')
        self.switch_off(False, 2)
        return None

    def switch_off(self, receive: bool, number: int) -> None:
        """Mark a PDO not valid; a drive that cannot is left as it is (nothing maps it)."""
        communication, _ = cia301.pdo_records(receive, number)
        try:
            current = int.from_bytes(self._sdo.upload(communication, 1)[:4], 'little')
            self._download(communication, 1, current | cia301.PDO_INVALID, 4)
        except SdoAbort:
            pass

    def _download(self, index: int, subindex: int, value: int, size: int) -> None:
        # Raw bytes of the size CiA 301 gives, not the dictionary's type (it may not list it).
        self._sdo.download(index, subindex, value.to_bytes(size, 'little'))
