"""Configuring one CiA 402 drive by SDO (DESIGN §4).

From what its dictionary offers (:mod:`omniball_driver.drive.capabilities`) to what the drive
accepts.

The drive is left PRE-OPERATIONAL, quick-stopped, in the velocity mode asked (cyclic
synchronous velocity with its interpolation period at the SYNC period, or profile velocity;
a drive that refuses the first runs the second, degraded), with its PDOs mapped
(:mod:`omniball_driver.drive.pdo_mapping`), and set to watch the master. Outcomes:

- a refused optional setting costs its feature, with the drive's abort as the reason;
- a refused required setting raises :class:`IncompatibleDrive` (retrying cannot help);
- no answer raises :class:`~omniball_driver.errors.SdoFailure` (the caller retries).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Callable

from canopen import RemoteNode
from canopen.sdo import SdoVariable

from omniball_common import cia301, cia402
from omniball_driver.drive.capabilities import DriveCapabilities, MasterWatch, PdoLayout
from omniball_driver.drive.dictionary import ABORT_CONNECTION_QUICK_STOP, CIA402_PROFILE
from omniball_driver.drive.pdo_mapping import PdoMapper
from omniball_driver.errors import BootError, IncompatibleDrive, SdoAbort

logger = logging.getLogger(__name__)

#: Sub-index of an RPDO's communication record that holds its deadline [ms].
RPDO_DEADLINE_SUBINDEX = 5
#: Poll interval while waiting for 0x6061 to show the new mode [s].
MODE_POLL_INTERVAL = 0.01
UINT8_MAX = 255


@dataclass(frozen=True)
class ConfigurationSettings:
    """How a drive is configured.

    :param producer_heartbeat_ms: 0x1017 of the drive.
    :param master_node_id: node id of the master's own heartbeat.
    :param master_timeout_ms: how soon the drive must notice a silent master (0x1016, or
        guard time × life time factor); 0: its RPDO deadline alone.
    :param guard_time_ms: 0x100C when the drive is life-guarded.
    :param mode_timeout: how long 0x6061 may take to show the mode [s].
    :param rated_torque_mnm: 0x6076 [mN·m], the base of every torque per mille.
    :param velocity_mode: 0x6060 asked: cyclic synchronous or profile velocity.
    :param interpolation_period: 0x60C2 in cyclic synchronous velocity mode: the SYNC
        period [s].
    """

    producer_heartbeat_ms: int
    master_node_id: int
    master_timeout_ms: int
    guard_time_ms: int
    mode_timeout: float
    rated_torque_mnm: int
    velocity_mode: int = cia402.CYCLIC_SYNC_VELOCITY_MODE
    interpolation_period: float = 0.01


@dataclass(frozen=True)
class DriveSetup:
    """What a configured drive runs with.

    :param rpdo2: the torque offset PDO, None without feedforward.
    :param tpdo2: position and/or torque actual, None without either.
    :param rated_torque_mnm: 0x6076 as the drive holds it: the base of its per mille.
    :param master_watch: how the drive watches the master.
    :param guard_time: the master sends a guard request this often [s]; 0: none.
    :param heartbeat: the drive produces a heartbeat (else the master knows it is there
        by its guard responses, or by its TPDOs).
    :param features: feature → how it works on this drive (diagnostics).
    :param warnings: one line per degradation, logged once at configuration.
    :param degraded: the features that work otherwise than DESIGN §4 has them.
    :param interpolating: it runs cyclic synchronous velocity: it goes to each target in a
        line over the SYNC period (profile velocity: each target a step).
    """

    rpdo1: PdoLayout
    tpdo1: PdoLayout
    rpdo2: PdoLayout | None
    tpdo2: PdoLayout | None
    rated_torque_mnm: int
    master_watch: MasterWatch
    guard_time: float
    heartbeat: bool
    features: dict[str, str]
    warnings: tuple[str, ...]
    degraded: tuple[str, ...]
    interpolating: bool = False

    def carries(self, index: int) -> bool:
        """Return whether the object comes in a TPDO."""
        return any(index in layout.indices() for layout in (self.tpdo1, self.tpdo2)
                   if layout is not None)


def _absent(error: SdoAbort) -> bool:
    return error.code in cia301.SDO_ABSENT_OBJECT_ABORTS


class DriveConfiguration:
    """One configuration attempt of one drive (blocking SDO: a worker thread's job).

    :param node: canopen's RemoteNode of the drive, on its dictionary.
    :param capabilities: what that dictionary offers.
    :param settings: see :class:`ConfigurationSettings`.
    """

    def __init__(self, node: RemoteNode, capabilities: DriveCapabilities,
                 settings: ConfigurationSettings) -> None:
        self._node = node
        self._sdo = node.sdo
        self._capabilities = capabilities
        self._settings = settings
        self._name = f'node 0x{node.id:02X}'
        self._features: dict[str, str] = {}
        self._warnings: list[str] = []
        self._degraded: list[str] = []
        self._pdos = PdoMapper(self._sdo, node.id, capabilities.missing, self._degrade)

    def run(self) -> DriveSetup:
        """Configure the drive; see the module docstring for what it raises."""
        capabilities = self._capabilities
        self._node.nmt.state = 'PRE-OPERATIONAL'   # SDO works, PDOs stop while re-mapped
        self._required('check the device type', self._check_device_type)
        # Stopped before anything changes (a drive left by an earlier master, or still running
        # after a bus failure, may not be): quick stop ramps a moving drive to rest and takes
        # any other to SWITCH ON DISABLED, where disable voltage would let a moving one coast.
        self._required('quick stop', lambda: self._write(
            cia402.CONTROLWORD, cia402.CONTROLWORDS[cia402.Command.QUICK_STOP]))
        mode = self._select_mode()
        self._verify_mode(mode)
        rated = self._rated_torque()
        for layout in (capabilities.rpdo1, capabilities.tpdo1):
            self._required(f'map {layout.name}', lambda layout=layout: self._pdos.map(layout))
        self._rpdo_deadline(capabilities.rpdo1)
        rpdo2 = self._pdos.feedforward(capabilities.rpdo2,
                                       at_sync=mode == cia402.CYCLIC_SYNC_VELOCITY_MODE)
        tpdo2 = self._pdos.feedback(capabilities.tpdo2)
        for receive, number in capabilities.unused_pdos:
            self._pdos.switch_off(receive, number)
        watch, guard_time = self._watch_master()
        heartbeat = self._heartbeat_producer(guarded=watch is MasterWatch.LIFE_GUARDING)
        self._lost_master_reaction()
        self._describe(rpdo2, tpdo2, rated)
        for warning in self._warnings:
            logger.warning('%s', warning)
        return DriveSetup(capabilities.rpdo1, capabilities.tpdo1, rpdo2, tpdo2, rated, watch,
                          guard_time, heartbeat, dict(self._features), tuple(self._warnings),
                          tuple(self._degraded),
                          interpolating=mode == cia402.CYCLIC_SYNC_VELOCITY_MODE)

    # -- SDO --------------------------------------------------------------------------------
    def _entry(self, index: int, subindex: int):
        """Return canopen's SDO variable for an object of the dictionary (records by sub-index)."""
        entry = self._sdo[index]
        return entry if isinstance(entry, SdoVariable) else entry[subindex]

    def _write(self, index: int, value: int, subindex: int = 0) -> None:
        self._entry(index, subindex).raw = value

    def _read(self, index: int, subindex: int = 0) -> int:
        return self._entry(index, subindex).raw

    def _required(self, what: str, step: Callable[[], None]) -> None:
        """Run a step that motion needs: a refusal means this drive cannot be driven as it is."""
        try:
            step()
        except SdoAbort as error:
            raise IncompatibleDrive(f'{error} (needed to {what})') from error

    def _degrade(self, feature: str, how: str) -> None:
        self._features[feature] = how
        self._warnings.append(f'{self._name}: {feature}: {how}')
        if feature not in self._degraded:
            self._degraded.append(feature)

    # -- steps ------------------------------------------------------------------------------
    def _check_device_type(self) -> None:
        device_type = int.from_bytes(self._sdo.upload(cia301.DEVICE_TYPE, 0)[:4], 'little')
        if device_type & 0xFFFF != CIA402_PROFILE:
            # Some drives name a vendor profile there and implement CiA 402 all the same:
            # what counts is that the objects motion needs answer, which the steps check.
            self._degrade('device type', f'0x{device_type:08X} names no CiA '
                          f'{CIA402_PROFILE} drive; configured by its CiA 402 objects')

    def _select_mode(self) -> int:
        """Write 0x6060 (and 0x60C2 for cyclic synchronous velocity); return the mode set."""
        if self._settings.velocity_mode == cia402.CYCLIC_SYNC_VELOCITY_MODE:
            try:
                self._write(cia402.MODES_OF_OPERATION, cia402.CYCLIC_SYNC_VELOCITY_MODE)
                self._interpolation_period()
                self._features['velocity mode'] = (
                    'cyclic synchronous velocity (9): targets interpolated over each SYNC '
                    'period')
                return cia402.CYCLIC_SYNC_VELOCITY_MODE
            except SdoAbort as error:
                self._degrade('velocity mode', f'profile velocity (3), each target a step: '
                              f'cyclic synchronous velocity refused ({error})')
        self._required('select profile velocity mode', lambda: self._write(
            cia402.MODES_OF_OPERATION, cia402.PROFILE_VELOCITY_MODE))
        self._features.setdefault('velocity mode', 'profile velocity (3)')
        return cia402.PROFILE_VELOCITY_MODE

    def _interpolation_period(self) -> None:
        """0x60C2 to the SYNC period; a drive without it interpolates over its own."""
        digits, power = cia402.interpolation_period_digits(self._settings.interpolation_period)
        if cia402.INTERPOLATION_TIME_PERIOD not in self._capabilities.has:
            # Refusing the mode would cost more than a period the drive chose: it still
            # interpolates, and CiA 402 has it default to the communication cycle.
            self._degrade('interpolation period', 'the drive\'s own (no 0x60C2 in the '
                          'dictionary)')
            return
        self._write(cia402.INTERPOLATION_TIME_PERIOD, digits, 1)
        self._write(cia402.INTERPOLATION_TIME_PERIOD, power, 2)

    def _verify_mode(self, wanted: int) -> None:
        deadline = time.monotonic() + self._settings.mode_timeout
        while True:
            mode = self._read(cia402.MODES_OF_OPERATION_DISPLAY)
            if mode == wanted:
                return
            if time.monotonic() > deadline:
                raise BootError(
                    f'{self._name}: 0x6061 shows mode {mode}, not {wanted}, '
                    f'{self._settings.mode_timeout} s after writing 0x6060')
            time.sleep(MODE_POLL_INTERVAL)

    def _rated_torque(self) -> int:
        """0x6076 set to the parameter where the drive lets us.

        Else the drive's own value, since its per mille refers to that [mN·m].
        """
        wanted = self._settings.rated_torque_mnm
        if cia402.RATED_TORQUE not in self._capabilities.has:
            self._degrade('torque unit', f'{wanted} mN·m, the rated_torque parameter (no '
                          '0x6076 in the dictionary)')
            return wanted
        try:
            self._write(cia402.RATED_TORQUE, wanted)
            return wanted
        except SdoAbort as error:
            if _absent(error):
                self._degrade('torque unit', f'{wanted} mN·m, the rated_torque parameter '
                              f'({error})')
                return wanted
            if error.code != cia301.SDO_ABORT_READ_ONLY:
                raise IncompatibleDrive(f'{error} (setting the rated torque)') from error
        actual = self._read(cia402.RATED_TORQUE)
        if actual != wanted:
            self._degrade('torque unit', f'{actual} mN·m, the drive\'s read-only 0x6076 (the '
                          f'rated_torque parameter says {wanted} mN·m)')
        return actual

    def _download(self, index: int, subindex: int, value: int, size: int) -> None:
        self._sdo.download(index, subindex, value.to_bytes(size, 'little'))

    def _rpdo_deadline(self, layout: PdoLayout) -> None:
        """Set RPDO1's deadline (0x1400:05, CiA 301 event timer) to ``master_timeout``.

        The event timer is UNSIGNED16. It is set so that the drive stops when the configured
        time says, not at its own default (a 250 ms default would stop a drive whose master
        is merely late); by raw SDO, since many dictionaries (the generic one too) do not
        list sub-index 5.
        Left as the drive has it where master_timeout is 0 (then it is the only watch).
        """
        timeout_ms = self._settings.master_timeout_ms
        if timeout_ms:
            self._try_download(layout.communication, RPDO_DEADLINE_SUBINDEX, timeout_ms, 2)

    def _watch_master(self) -> tuple[MasterWatch, float]:
        """0x1016 if the drive has it, else life guarding; (watch, guard request period).

        Each watch counts only as read back from the drive: one that takes a value and keeps
        another (or 0, "not used") would leave it blind to a dead master.
        """
        settings = self._settings
        has = self._capabilities.has
        if not settings.master_timeout_ms:
            if cia301.CONSUMER_HEARTBEAT_TIME in has:
                self._try_download(cia301.CONSUMER_HEARTBEAT_TIME, 1, 0, 4)  # no old watch
            return self._rpdo_deadline_watch()
        tried = []
        for watch in self._capabilities.master_watches:
            try:
                if watch is MasterWatch.HEARTBEAT:
                    wanted = settings.master_node_id << 16 | settings.master_timeout_ms
                    self._download(cia301.CONSUMER_HEARTBEAT_TIME, 1, wanted, 4)
                    if self._upload_u32(cia301.CONSUMER_HEARTBEAT_TIME, 1) != wanted:
                        tried.append(f'0x1016:01 reads back another value than 0x{wanted:08X}')
                        continue
                    self._features['master watch'] = (
                        f'{watch.value}: master 0x{settings.master_node_id:02X}, '
                        f'{settings.master_timeout_ms} ms')
                    return watch, 0.0
                factor = min(UINT8_MAX, max(1, math.ceil(settings.master_timeout_ms /
                                                         settings.guard_time_ms)))
                self._write(cia301.GUARD_TIME, settings.guard_time_ms)
                self._write(cia301.LIFE_TIME_FACTOR, factor)
                if (self._read(cia301.GUARD_TIME), self._read(cia301.LIFE_TIME_FACTOR)) != (
                        settings.guard_time_ms, factor):
                    tried.append('0x100C/0x100D read back other values than written')
                    continue
                self._features['master watch'] = (
                    f'{watch.value}: guard time {settings.guard_time_ms} ms × life time '
                    f'factor {factor}')
                return watch, settings.guard_time_ms / 1000.0
            except SdoAbort as error:
                if not _absent(error) and error.code != cia301.SDO_ABORT_READ_ONLY:
                    raise IncompatibleDrive(f'{error} (setting the master watch)') from error
                tried.append(str(error))
        self._features['master watch'] = 'none: neither 0x1016 nor 0x100C/0x100D' + (
            f' ({"; ".join(tried)})' if tried else '')
        return MasterWatch.NONE, 0.0

    def _rpdo_deadline_watch(self) -> tuple[MasterWatch, float]:
        """With master_timeout 0 the drive's RPDO1 deadline (0x1400:05) is its only watch.

        Read back, whatever the dictionary says, since 0 there means "not used" (CiA 301) and
        many drives power up so.
        """
        rpdo1 = self._capabilities.rpdo1.communication
        try:
            deadline_ms = self._upload_u32(rpdo1, RPDO_DEADLINE_SUBINDEX) & 0xFFFF
        except SdoAbort as error:
            if not _absent(error):
                raise
            self._features['master watch'] = (f'none: master_timeout is 0 and the drive has '
                                              f'no RPDO deadline ({error})')
            return MasterWatch.NONE, 0.0
        if not deadline_ms:
            self._features['master watch'] = (
                f'none: master_timeout is 0 and the RPDO deadline 0x{rpdo1:04X}:05 is 0 (not '
                'used)')
            return MasterWatch.NONE, 0.0
        self._features['master watch'] = (f'{MasterWatch.RPDO_DEADLINE.value}: '
                                          f'0x{rpdo1:04X}:05 = {deadline_ms} ms')
        return MasterWatch.RPDO_DEADLINE, 0.0

    def _upload_u32(self, index: int, subindex: int) -> int:
        """Return an UNSIGNED32 (or shorter) object by raw SDO, whatever the dictionary lists."""
        return int.from_bytes(self._sdo.upload(index, subindex)[:4], 'little')

    def _heartbeat_producer(self, guarded: bool) -> bool:
        """0x1017: the drive's heartbeat, or 0 when it is guarded (CiA 301: one or the other).

        True when the drive now sends a heartbeat.
        """
        if cia301.PRODUCER_HEARTBEAT_TIME not in self._capabilities.has:
            return False
        period = 0 if guarded else self._settings.producer_heartbeat_ms
        return self._try_write(cia301.PRODUCER_HEARTBEAT_TIME, period) and period > 0

    def _lost_master_reaction(self) -> None:
        if cia402.ABORT_CONNECTION_OPTION in self._capabilities.has and self._try_write(
                cia402.ABORT_CONNECTION_OPTION, ABORT_CONNECTION_QUICK_STOP):
            self._features['lost master reaction'] = 'quick stop (0x6007 = 3)'
        else:
            self._features['lost master reaction'] = "the drive's own (no 0x6007)"

    def _try_write(self, index: int, value: int, subindex: int = 0) -> bool:
        """Write an optional object; False if the drive does not have it."""
        return self._optional_step(lambda: self._write(index, value, subindex))

    def _try_download(self, index: int, subindex: int, value: int, size: int) -> bool:
        """:meth:`_download` of an optional object; False if the drive does not have it."""
        return self._optional_step(lambda: self._download(index, subindex, value, size))

    @staticmethod
    def _optional_step(step: Callable[[], None]) -> bool:
        try:
            step()
            return True
        except SdoAbort as error:
            if _absent(error):
                return False
            raise

    def _describe(self, rpdo2: PdoLayout | None, tpdo2: PdoLayout | None, rated: int) -> None:
        if rpdo2 is not None:
            bits = rpdo2.entries[0].bits
            timing = ('at the next SYNC' if rpdo2.transmission_type
                      <= cia301.LAST_SYNCHRONOUS_TRANSMISSION else 'on reception')
            self._features['feedforward'] = (f'torque offset 0x60B2 in RPDO2 ({bits} bits, '
                                             f'{timing})')
        for index, feature, text in (
                (cia402.POSITION_ACTUAL, 'position', 'position actual 0x6064 in TPDO2'),
                (cia402.TORQUE_ACTUAL, 'effort', 'torque actual 0x6077 in TPDO2')):
            if tpdo2 is not None and index in tpdo2.indices():
                self._features[feature] = text
        self._features.setdefault('torque unit', f'{rated} mN·m (0x6076)')
