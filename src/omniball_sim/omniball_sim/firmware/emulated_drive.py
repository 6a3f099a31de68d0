"""One emulated CiA 402 drive: a real CANopen slave on a python-can bus.

canopen's :class:`~canopen.LocalNode` provides the object dictionary (from the drive's EDS,
:mod:`omniball_sim.firmware.eds_files`), the SDO server, the NMT slave with boot-up and heartbeat
producer, and the EMCY producer. Around it the drive is split as firmware is, one module
per job; :class:`EmulatedDrive` is the facade that wires them and routes frames and time to
them:

- :mod:`~omniball_sim.firmware.object_dictionary`: the node of the current boot and its values,
  every value stored checked by :mod:`~omniball_sim.firmware.sdo_rules`;
  :mod:`~omniball_sim.firmware.live_objects`: the values computed on read;
- :mod:`~omniball_sim.firmware.sdo_server`: which SDO requests reach canopen's server;
- :mod:`~omniball_sim.firmware.pdo_engine`: PDO channels, RPDO reception and deadline, TPDOs on
  SYNC and event timer;
- :mod:`~omniball_sim.firmware.nmt_services`: boot-up, heartbeat producer and consumers, node and
  life guarding;
- :mod:`~omniball_sim.firmware.device_control`: the CiA 402 state machine
  (:mod:`~omniball_sim.firmware.cia402_state_machine`) fed from 0x6040, 0x60FF, 0x6060, 0x60C2;
- :mod:`~omniball_sim.firmware.motor_coupling`: power stage, feedback, position counter
  (:mod:`~omniball_sim.firmware.position_counter`), torques per mille of 0x6076;
- :mod:`~omniball_sim.firmware.error_handling`: 0x1001, 0x603F, EMCY, the reaction to a lost
  master.

Frames reach the drive through :meth:`EmulatedDrive.on_frame`, each checked (length,
content) by the part it is for, which ignores and counts a bad one and never raises; NMT
through :meth:`~EmulatedDrive.on_nmt` and guard requests through
:meth:`~EmulatedDrive.on_guard_request`. A lost master (RPDO deadline, heartbeat, life
guarding) raises EMCY 0x8250 / 0x8130 and the reaction of 0x6007 (default quick stop).
Power loss silences the drive at once; power return boots it from the default OD.

Any EDS with :data:`~omniball_sim.firmware.eds_files.REQUIRED_OBJECTS` runs; the rest may be
absent, and then the drive does without: no 0x6007, a fixed quick stop on a lost master; no 0x60B2,
no feedforward; no 0x6076, the motor's rated torque as the base of the per mille; no 0x1016,
0x1017, 0x100C/0x100D or PDO records, none of those services.

The drive sits at the motor: it talks to the physics in SI units at the motor shaft
(:meth:`~EmulatedDrive.power_stage`, :meth:`~EmulatedDrive.set_feedback`) and to the bus in
increments and per mille.

Not thread-safe, and none of its parts is: the owner (VirtualRobot) serialises every call
under one lock, which is what makes the parts' calls into one another safe.
"""

from __future__ import annotations

import logging
from collections import Counter

import canopen

from omniball_common import cia301
from omniball_sim.firmware import nmt_services, pdo_engine
from omniball_sim.firmware.cia402_state_machine import DeviceStateMachine
from omniball_sim.firmware.device_control import DeviceControl
from omniball_sim.firmware.eds_files import load_drive_dictionary
from omniball_sim.firmware.error_handling import DriveErrors
from omniball_sim.firmware.frame_faults import RejectedFrames
from omniball_sim.firmware.live_objects import LiveObjects
from omniball_sim.firmware.motor_coupling import MotorCoupling
from omniball_sim.firmware.nmt_protocol import OPERATIONAL
from omniball_sim.firmware.nmt_services import NmtServices
from omniball_sim.firmware.object_dictionary import DriveObjects
from omniball_sim.firmware.pdo_engine import PdoEngine
from omniball_sim.firmware.sdo_server import SdoServer

logger = logging.getLogger(__name__)

#: Objects whose write rebuilds the PDO channels, heartbeat consumers, guarding or SYNC id.
COMMUNICATION_OBJECTS = pdo_engine.CONFIGURATION_OBJECTS | nmt_services.CONFIGURATION_OBJECTS


class EmulatedDrive:
    """A CiA 402 profile-velocity drive on ``network`` with node id ``node_id``.

    :param node_id: CANopen node id, 1–127.
    :param network: the canopen network used to send (its bus); the owner routes received
        frames to :meth:`on_frame`, :meth:`on_sync_frame` and :meth:`on_nmt`.
    :param eds: path of the drive's EDS
        (:func:`omniball_sim.firmware.eds_files.resolve_drive_eds`); every boot starts from its
        defaults.
    :param encoder_increments_per_rev: encoder increments per motor revolution.
    :param rated_torque: the motor's rated torque [N·m]: the default of a writable 0x6076
        [mN·m], the drive being commissioned for its motor; a read-only 0x6076 keeps the
        EDS value, and the per mille follow whatever 0x6076 holds.
    :raises omniball_sim.firmware.eds_files.DriveEdsError: an EDS the drive cannot run.
    """

    def __init__(self, node_id: int, network: canopen.Network, eds: str,
                 encoder_increments_per_rev: int, rated_torque: float) -> None:
        if not 1 <= node_id <= 127:
            raise ValueError(f'node id must be 1..127, got {node_id}')
        self.node_id = node_id
        dictionary = load_drive_dictionary(eds, node_id)
        self.eds = dictionary.path
        self.rejected: RejectedFrames = Counter()
        self.powered = False
        self._objects = DriveObjects(node_id, dictionary, network)
        self._errors = DriveErrors(self._objects)
        self._control = DeviceControl(self._objects, fault_reset=self._errors.clear)
        self._coupling = MotorCoupling(self._objects, encoder_increments_per_rev,
                                       rated_torque)
        self._live = LiveObjects(self._control, self._coupling, self._errors)
        self._nmt = NmtServices(self._objects, network, self.rejected,
                                master_lost=self._master_lost,
                                master_heard=self._errors.clear)
        self._pdos = PdoEngine(self._objects, network, self.rejected,
                               master_lost=self._master_lost,
                               master_heard=self._errors.clear,
                               act_on_written=self._act_on_written)
        self._sdo = SdoServer(self._objects, network, self.rejected,
                              before_serving=self._nmt.prepare_for_access)
        self._listen_ids: frozenset[int] = frozenset()

    # -- power ----------------------------------------------------------------------------
    def power_on(self) -> None:
        """Power returns: boot from the default OD, send boot-up, enter PRE-OPERATIONAL."""
        if self.powered:
            return
        self.powered = True
        self._control.reset()
        self._errors.reset()
        self._boot(keep_application=False)

    def power_off(self) -> None:
        """Power is lost: silence at once; the motor terminals go open."""
        if not self.powered:
            return
        self.powered = False
        self._nmt.stop_heartbeat()
        self._objects.shut_down()
        self._listen_ids = frozenset()
        self._control.reset()

    def _boot(self, keep_application: bool) -> None:
        """Boot: INITIALISING → boot-up message → PRE-OPERATIONAL (CiA 301 Fig. 48)."""
        self._nmt.stop_heartbeat()
        self._objects.boot(keep_application, read_live=self._live.read)
        self._nmt.restart_guarding()
        # A boot starts every watch afresh: a deadline armed before it must not fire after.
        self._configure_communication(fresh=True)
        self._control.load_settings()
        self._coupling.load_torque_settings()
        self.device.finish_initialisation()
        self._nmt.announce_boot()
        logger.info('drive 0x%02X %s (%s)', self.node_id,
                    'reset its communication' if keep_application else 'booted',
                    self.nmt_state)

    def join_threads(self) -> None:
        """Wait for the heartbeat threads of earlier boots (each ends within one period)."""
        self._nmt.join_threads()

    # -- state seen from outside ----------------------------------------------------------
    @property
    def device(self) -> DeviceStateMachine:
        """The CiA 402 state machine (a new one after power-on and NMT reset node)."""
        return self._control.device

    @property
    def nmt_state(self) -> str:
        """NMT state name as canopen spells it ('OFF' while unpowered)."""
        return self._objects.nmt_state

    @property
    def statusword(self) -> int:
        return self._live.statusword()

    @property
    def sync_cob_id(self) -> int:
        """COB-ID this drive takes as SYNC (0x1005)."""
        return self._pdos.sync_cob_id

    @property
    def listen_ids(self) -> frozenset[int]:
        """CAN ids this drive consumes besides NMT (empty while unpowered)."""
        return self._listen_ids

    def value(self, index: int, subindex: int = 0) -> int | str | bytes:
        """Return current value of an OD entry, as an SDO upload would return it."""
        return self._objects.value(index, subindex)

    # -- physics interface ----------------------------------------------------------------
    def power_stage(self, dt: float) -> tuple[bool, float, float]:
        """(powered, velocity demand [rad/s], feedforward torque [N·m]) at the motor."""
        if not self.powered:
            return False, 0.0, 0.0
        return self._coupling.power_stage(self.device, dt)

    def set_feedback(self, angle: float, velocity: float, torque: float,
                     current_limited: bool) -> None:
        """Motor shaft angle [rad], speed [rad/s], torque [N·m] after a physics step."""
        self._coupling.set_feedback(angle, velocity, torque, current_limited)

    def preset_position(self, increments: int) -> None:
        """Make 0x6064 read ``increments`` now (a homing offset, e.g. to test the wrap)."""
        self._coupling.preset_position(increments)

    # -- frames ---------------------------------------------------------------------------
    def on_nmt(self, command: int, target: int) -> None:
        """Handle an NMT frame for all nodes (``target`` 0) or one.

        Checked by the owner (broadcast).
        """
        if not self.powered or target not in (0, self.node_id) or \
                command not in cia301.NMT_COMMANDS:
            return
        if command == cia301.NMT_RESET_NODE:
            self._control.reset()
            self._errors.reset()
            self._boot(keep_application=False)
            return
        if command == cia301.NMT_RESET_COMMUNICATION:
            self._errors.abort_connection(self.device, report=None)
            self._boot(keep_application=True)
            return
        was_operational = self.nmt_state == OPERATIONAL
        self._nmt.change_state(command)
        if command == cia301.NMT_STOP:
            # CiA 402: entering STOPPED is one of the events 0x6007 reacts to.
            self._errors.abort_connection(self.device, report=None)
        if was_operational and self.nmt_state != OPERATIONAL:
            self._pdos.disarm()

    def on_sync_frame(self, data: bytes, now: float) -> None:
        """SYNC (length checked by the owner, it is broadcast).

        Sample and send the synchronous TPDOs, then apply the synchronous RPDOs received since
        the last one; in cyclic synchronous velocity the target and the torque offset of the
        coming period are taken then, whenever their RPDOs came.
        """
        if self.powered:
            self._pdos.on_sync(data, now)
            self.device.on_sync()
            self._coupling.on_sync(self.device)

    def on_frame(self, can_id: int, data: bytes, now: float) -> None:
        """Handle a frame with one of :attr:`listen_ids` (SYNC goes to :meth:`on_sync_frame`)."""
        if not self.powered:
            return
        if can_id == self._pdos.sync_cob_id:
            self.on_sync_frame(data, now)
        elif can_id == self._sdo.rx_cob_id:
            self._sdo.on_request(data)
            self._act_on_written()
        elif self._nmt.consumes(can_id):
            self._nmt.on_heartbeat(can_id, data, now)
        else:
            self._pdos.on_rpdo(can_id, data, now)

    def on_guard_request(self, dlc: int, now: float) -> bool:
        """Answer a remote frame on 0x700 + node id (node guarding).

        Unanswered where the drive produces a heartbeat, which CiA 301 makes exclusive of
        guarding; False while unpowered (the frame reached no drive).
        """
        if not self.powered:
            return False
        self._nmt.on_guard_request(dlc, now)
        return True

    # -- periodic checks ------------------------------------------------------------------
    def service(self, now: float) -> None:
        """Deadlines and event timers; called often (every frame and a slow timer)."""
        if not self.powered:
            return
        self._nmt.service(now)
        self._pdos.service(now)

    def skip_unobserved(self, seconds: float, now: float) -> None:
        """Skip ``seconds`` up to ``now`` in which the drive did not run (its process stalled).

        That time does not count towards the RPDO deadlines, the heartbeat consumers and the
        life guarding.
        """
        self._pdos.skip_unobserved(seconds, now)
        self._nmt.skip_unobserved(seconds, now)

    # -- faults ---------------------------------------------------------------------------
    def inject_fault(self, code: int, persistent: bool) -> None:
        """Inject a drive fault: EMCY, 0x603F, 0x1001, fault reaction then FAULT."""
        if self.powered:
            self._errors.raise_fault(self.device, code, persistent)

    def set_quick_stop_input(self, asserted: bool) -> None:
        """Set the drive's quick-stop input (an emergency-stop chain, STO).

        Asserted, the drive quick-stops by itself, with no EMCY, and cannot be enabled until it
        is released.
        """
        self._control.set_quick_stop_input(asserted)

    def clear_fault_condition(self) -> None:
        """Clear a persistent fault's cause: the next fault reset succeeds."""
        self.device.clear_fault_condition()

    def _master_lost(self, code: int) -> None:
        self._errors.communication_lost(self.device, code)

    # -- written objects ------------------------------------------------------------------
    def _act_on_written(self) -> None:
        """Act on the objects the last SDO request or RPDO stored."""
        indices = self._objects.take_written()
        if indices & COMMUNICATION_OBJECTS:
            self._configure_communication()
        for index in indices - COMMUNICATION_OBJECTS:
            self._control.on_written(index)
            self._coupling.on_written(index)

    def _configure_communication(self, fresh: bool = False) -> None:
        """Rebuild PDO channels, heartbeat consumers, guarding and the SYNC id from the OD.

        And the CAN ids the drive listens to with them. ``fresh`` forgets what the channels
        and consumers had counted and armed (a boot), else unchanged ones keep it.
        """
        self._pdos.configure(fresh)
        self._nmt.configure(fresh)
        self._listen_ids = frozenset({self._sdo.rx_cob_id, self._pdos.sync_cob_id} |
                                     self._pdos.rpdo_ids | self._nmt.heartbeat_ids)
