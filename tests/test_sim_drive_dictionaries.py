"""The emulated drives on each shipped dictionary, as strict as firmware (issue 11).

A canopen RemoteNode with the drive's own EDS is the master, on the in-process virtual
channel of sim_support; node and life guarding are checked over CAN and, where only the
clock matters, on the pure logic. Expected values come from CiA 301 / CiA 402 and the EDS
files, worked by hand beside each assert.
"""

from __future__ import annotations

import configparser
import math
import struct
import time
import uuid

import can
import canopen
import pytest
from canopen.sdo import SdoAbortedError
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter

from omniball_common.cia402 import State
from omniball_sim.firmware.eds_files import (SHIPPED_DICTIONARIES, DriveEdsError, eds_path,
                                             eds_paths_for, load_drive_dictionary,
                                             resolve_drive_eds)
from omniball_sim.firmware.emulated_drive import EmulatedDrive
from omniball_sim.firmware.node_guarding import NodeGuarding
from omniball_sim.physics.simulator_records import SimulatorConfig
from omniball_sim.robot.parameters import DRIVE_EDS_PARAMETER
from omniball_sim.robot.virtual_robot import VirtualRobot
from omniball_sim.ros.sim_node import SimNode
from sim_support import ENABLE_SEQUENCE, Rig, send_rpdo1, tpdo1, wait_state
from support import FrameRecorder, Inbox, status_values, wait_for

SHIPPED = tuple(SHIPPED_DICTIONARIES)
#: 8 rad/s at the roller → round(8 × 4 × 4096 / 2π) = round(20860.7) increments/s at the motor.
TARGET_INCREMENTS = 20861
#: Torque constant of the default motor [N·m/A] (dc_motor.MotorParameters).
TORQUE_CONSTANT = 0.030
GUARD = 0x700
EMCY = 0x080
SDO_RESPONSE = 0x580
#: Seconds a master waits for an SDO answer, and a test for any event: generous, for this
#: machine may be loaded (its physics falling behind real time).
SDO_TIMEOUT = 5.0
WAIT = 10.0
#: RPDO1 deadline [ms] while driving, where the drive has one: 0x1400:05 (250 ms in the
#: EDS) long enough that a loaded machine delaying the master's SYNC thread is no master loss.
RELAXED_RPDO_DEADLINE = 2000


def dictionary_rig(name: str, drive_eds: str | tuple[str, ...], **robot_options) -> Rig:
    """Robot and master on a fresh channel; each master node loads its drive's EDS.

    Both drives booted (their boot-up frames seen: the minimal drive sends no heartbeat).
    """
    channel = f'dict-{name}-{uuid.uuid4().hex[:8]}'
    robot_bus = can.Bus(interface='virtual', channel=channel, receive_own_messages=False)
    master_bus = can.Bus(interface='virtual', channel=channel, receive_own_messages=False)
    frames = FrameRecorder()
    network = canopen.Network(master_bus)
    network.NOTIFIER_CYCLE = 0.1
    network.listeners.append(frames)
    network.connect()
    node_ids = (1, 2)
    nodes = {node_id: network.add_node(node_id, path)
             for node_id, path in zip(node_ids, eds_paths_for(drive_eds, len(node_ids)))}
    for node in nodes.values():
        node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT
    robot = VirtualRobot(robot_bus, node_ids, drive_eds=drive_eds, **robot_options)
    rig = Rig(robot, network, nodes, frames, channel, robot_bus)
    robot.start()
    for node_id in node_ids:
        frames.wait_for(GUARD + node_id, lambda m: bytes(m.data) == b'\x00', timeout=WAIT,
                        what='boot-up')
    return rig


@pytest.fixture
def rigs(request):
    """Call with a drive_eds value; every rig made is closed after the test."""
    made: list[Rig] = []

    def make(drive_eds, **robot_options) -> Rig:
        made.append(dictionary_rig(request.node.name, drive_eds, **robot_options))
        return made[-1]
    yield make
    for rig in made:
        rig.close()


def abort_code(action) -> int:
    with pytest.raises(SdoAbortedError) as error:
        action()
    return error.value.code


def start_and_enable(rig: Rig, node_id: int, velocity: int = 0) -> canopen.RemoteNode:
    """Start and enable a drive: profile velocity mode, PDOs read back, NMT start, enable.

    Profile velocity mode, PDOs read back, NMT start (seen in the first TPDO1: a drive
    without heartbeat says nothing else), then the enable sequence by RPDO1.
    """
    node = rig.nodes[node_id]
    if 5 in node.object_dictionary[0x1400]:
        node.sdo[0x1400][5].raw = RELAXED_RPDO_DEADLINE
    node.sdo[0x6060].raw = 3
    node.rpdo.read()
    node.tpdo.read()
    start = time.monotonic()
    node.nmt.state = 'OPERATIONAL'
    rig.start_sync()
    rig.frames.wait_for(0x180 + node_id, since=start, timeout=WAIT,
                        what='TPDO1 in OPERATIONAL')
    for controlword, state in zip(ENABLE_SEQUENCE, (State.READY_TO_SWITCH_ON,
                                                    State.SWITCHED_ON,
                                                    State.OPERATION_ENABLED)):
        start = time.monotonic()
        send_rpdo1(node, controlword, velocity)
        wait_state(rig, node_id, state, since=start, timeout=WAIT)
    return node


def guard_answer(rig: Rig, node_id: int) -> int:
    """Send one guard request (a remote frame of DLC 1, as CiA 301 has it); its answer."""
    start = time.monotonic()
    rig.master_bus().send(can.Message(arbitration_id=GUARD + node_id, is_remote_frame=True,
                                      dlc=1, is_extended_id=False))
    return rig.frames.wait_for(GUARD + node_id, since=start, timeout=WAIT,
                               what='guard answer').data[0]


# -- the dictionaries ---------------------------------------------------------------------

@pytest.mark.parametrize('name', SHIPPED)
def test_shipped_eds_succeeds_listing_exactly_the_objects_it_defines(name):
    eds = configparser.RawConfigParser()
    eds.optionxform = str
    eds.read(eds_path(name))
    defined = {int(section, 16) for section in eds.sections()
               if len(section) == 4 and all(c in '0123456789ABCDEFabcdef' for c in section)}
    listed = set()
    for group in ('MandatoryObjects', 'OptionalObjects', 'ManufacturerObjects'):
        count = int(eds.get(group, 'SupportedObjects'))
        listed |= {int(eds.get(group, str(n)), 16) for n in range(1, count + 1)}
    assert listed == defined
    od = canopen.import_od(eds_path(name), 1)
    assert set(od.keys()) == defined
    # Every default mapping is one a master could write: mappable objects, exact lengths.
    for mapping in [index for index in od if 0x1600 <= index <= 0x1603 or
                    0x1A00 <= index <= 0x1A03]:
        entries = [od[mapping][n].default for n in range(1, od[mapping][0].default + 1)]
        assert sum(entry & 0xFF for entry in entries) <= 64
        for entry in entries:
            target = od[entry >> 16]
            assert target.pdo_mappable and len(target) == entry & 0xFF, hex(entry)


def test_shipped_eds_succeed_differing_where_their_drives_do():
    generic, minimal, vendor = (canopen.import_od(eds_path(name), 1) for name in SHIPPED)
    # The generic drive has every object DESIGN §4 names, and PDOs 3 and 4 besides.
    assert {0x1000, 0x1001, 0x1016, 0x1017, 0x1018, 0x1400, 0x1401, 0x1600, 0x1601, 0x1800,
            0x1801, 0x1A00, 0x1A01, 0x603F, 0x6007, 0x6040, 0x6041, 0x605A, 0x6060, 0x6061,
            0x6064, 0x606C, 0x6076, 0x6077, 0x6084, 0x6085, 0x60B2, 0x60FF} <= set(generic)
    assert {0x1402, 0x1403, 0x1802, 0x1803} <= set(generic)
    # PDOs 3 and 4 exist but are off: COB-ID bit 31 (0x80000000) set.
    assert generic[0x1402][1].default == 0x80000400 + 1
    assert generic[0x1803][1].default == 0x80000480 + 1
    assert not {0x60B2, 0x1016, 0x6007, 0x6077, 0x1017} & set(minimal)
    assert {0x100C, 0x100D} <= set(minimal)
    assert [minimal[0x1A01][n].default for n in range(minimal[0x1A01][0].default + 1)] == \
        [1, 0x60640020]
    assert vendor[0x60B2].data_type == 0x0004            # INTEGER32
    assert vendor[0x6076].access_type == 'ro' and vendor[0x6076].default == 150
    assert not {0x1402, 0x1403, 0x1802, 0x1803} & set(vendor) and 0x1016 in vendor
    assert vendor[0x1800][1].default == 0x40000180 + 1  # bit 30: RTR not allowed


def test_drive_eds_succeeds_resolving_names_paths_and_counts(tmp_path):
    assert resolve_drive_eds('vendor').endswith('omniball_drive_vendor.eds')
    copy = tmp_path / 'mine.eds'
    copy.write_text(open(eds_path('minimal')).read())
    assert resolve_drive_eds(copy) == str(copy)
    generic = eds_path()
    assert eds_paths_for([], 2) == (generic, generic)
    assert eds_paths_for('minimal', 2) == (eds_path('minimal'),) * 2
    assert eds_paths_for(['generic', str(copy)], 2) == (generic, str(copy))


def test_drive_eds_fails_for_unknown_names_missing_files_and_bad_dictionaries(tmp_path):
    with pytest.raises(DriveEdsError, match="'vendr' is no shipped drive dictionary"):
        resolve_drive_eds('vendr')
    with pytest.raises(DriveEdsError, match='no such file'):
        resolve_drive_eds(str(tmp_path / 'absent.eds'))
    with pytest.raises(DriveEdsError, match='3 entries for 2 drives'):
        eds_paths_for(['generic'] * 3, 2)
    garbage = tmp_path / 'garbage.eds'
    garbage.write_text('this is no EDS\n')
    with pytest.raises(DriveEdsError, match='cannot import it'):
        load_drive_dictionary(str(garbage), 1)
    # A dictionary without target velocity cannot run profile velocity.
    without = tmp_path / 'no_60ff.eds'
    without.write_text(open(eds_path()).read().replace('[60FF]', '[2FFF]'))
    with pytest.raises(DriveEdsError, match='needs 0x60FF'):
        load_drive_dictionary(str(without), 1)
    # A PDO without its transmission type (CiA 301 makes sub-index 2 mandatory).
    no_type = tmp_path / 'no_type.eds'
    no_type.write_text(open(eds_path()).read().replace('[1400sub2]', '[1400sub7]'))
    with pytest.raises(DriveEdsError, match='0x1400 lacks its COB-ID'):
        load_drive_dictionary(str(no_type), 1)
    typo = tmp_path / 'typo.eds'
    typo.write_text(open(eds_path('vendor')).read().replace('ReadOnlyTpdoCobIdBits',
                                                            'ReadOnlyTpdoCobIdBit'))
    with pytest.raises(DriveEdsError, match="no key 'ReadOnlyTpdoCobIdBit'"):
        load_drive_dictionary(str(typo), 1)
    assert load_drive_dictionary(eds_path('vendor'), 1).quirks.read_only_tpdo_cob_id_bits == \
        0x40000000


def test_virtual_robot_succeeds_loading_one_eds_per_node_id(rigs):
    rig = rigs(('minimal', 'vendor'))
    assert rig.robot.drive(1).eds == eds_path('minimal')
    assert rig.robot.drive(2).eds == eds_path('vendor')
    assert rig.nodes[1].sdo[0x1008].raw == 'omniball emulated minimal CiA 402 velocity drive'
    assert rig.nodes[2].sdo[0x6076].raw == 150


def test_virtual_robot_fails_for_a_drive_eds_it_cannot_use():
    bus = can.Bus(interface='virtual', channel=f'dict-bad-{uuid.uuid4().hex[:8]}')
    try:
        with pytest.raises(DriveEdsError, match="'vendr'"):
            VirtualRobot(bus, (1, 2), drive_eds='vendr')
    finally:
        bus.shutdown()


# -- every shipped drive drives ---------------------------------------------------------------

@pytest.mark.parametrize('name', SHIPPED)
def test_shipped_drive_succeeds_enabling_and_turning_the_motor(rigs, name):
    assert round(8.0 * 4 * 4096 / (2 * math.pi)) == TARGET_INCREMENTS
    rig = rigs(name)
    nodes = [start_and_enable(rig, node_id) for node_id in (1, 2)]
    for node in nodes:
        send_rpdo1(node, 0x0F, TARGET_INCREMENTS)
    for node_id in (1, 2):
        # The PI loop leaves no steady error: velocity actual settles on 0x60FF.
        rig.frames.wait_for(0x180 + node_id,
                            lambda m: abs(tpdo1(m)[1] - TARGET_INCREMENTS) <= 2, timeout=WAIT,
                            what=f'velocity actual {TARGET_INCREMENTS}')
    # Both rollers at 8 rad/s: vx = R cos α (w1 + w2) = 0.025 × 0.70711 × 16 = 0.28284 m/s.
    wait_for(lambda: abs(rig.robot.ground_truth().vx - 0.28284) < 1e-3, WAIT,
             'vx = 0.28284 m/s')


# -- strict SDO ----------------------------------------------------------------------------------

def test_pdo_mapping_fails_in_operational_and_while_the_pdo_is_valid(rigs):
    rig = rigs('generic')
    sdo = rig.nodes[1].sdo
    # PRE-OPERATIONAL, TPDO1 valid: its mapping is locked.
    assert abort_code(lambda: sdo.download(0x1A00, 0, b'\x00')) == 0x08000022
    sdo.download(0x1800, 1, struct.pack('<L', 0x80000181))   # TPDO1 invalid (bit 31)
    rig.nodes[1].nmt.state = 'OPERATIONAL'
    rig.frames.wait_for(0x701, lambda m: m.data[0] == 0x05, timeout=WAIT, what='OPERATIONAL')
    # OPERATIONAL: locked as well, invalid PDO or not.
    assert abort_code(lambda: sdo.download(0x1A00, 0, b'\x00')) == 0x08000022
    rig.nodes[1].nmt.state = 'PRE-OPERATIONAL'
    rig.frames.wait_for(0x701, lambda m: m.data[0] == 0x7F, timeout=WAIT,
                        what='PRE-OPERATIONAL')
    sdo.download(0x1A00, 0, b'\x00')                           # now it is taken
    # Entries while sub-index 0 is not 0 are refused the same way.
    sdo.download(0x1A00, 1, struct.pack('<L', 0x60410010))
    sdo.download(0x1A00, 0, b'\x01')
    assert abort_code(lambda: sdo.download(0x1A00, 2, struct.pack('<L', 0x606C0020))) == \
        0x08000022


def test_pdo_mapping_fails_with_the_generic_length_on_the_vendor_torque_offset(rigs):
    rig = rigs('vendor')
    sdo = rig.nodes[1].sdo
    sdo.download(0x1401, 1, struct.pack('<L', 0x80000301))   # RPDO2 invalid
    sdo.download(0x1601, 0, b'\x00')
    # 0x60B2 is INTEGER32 here: 16 bits (0x60B20010, CiA 402's length) cannot be mapped.
    assert abort_code(lambda: sdo.download(0x1601, 1, struct.pack('<L', 0x60B20010))) == \
        0x06040041
    sdo.download(0x1601, 1, struct.pack('<L', 0x60B20020))   # its own 32 bits can
    sdo.download(0x1601, 0, b'\x01')
    sdo.download(0x1401, 1, struct.pack('<L', 0x00000301))


def test_pdo_mapping_fails_for_objects_the_minimal_drive_lacks(rigs):
    rig = rigs('minimal')
    sdo = rig.nodes[1].sdo
    sdo.download(0x1601, 0, b'\x00')                         # RPDO2 is invalid by default
    assert abort_code(lambda: sdo.download(0x1601, 1, struct.pack('<L', 0x60B20010))) == \
        0x06040041
    sdo.download(0x1801, 1, struct.pack('<L', 0x80000281))   # TPDO2 invalid
    sdo.download(0x1A01, 0, b'\x00')
    assert abort_code(lambda: sdo.download(0x1A01, 2, struct.pack('<L', 0x60770010))) == \
        0x06040041


@pytest.mark.parametrize('index', [0x60B2, 0x6077, 0x1016, 0x1017, 0x6007])
def test_minimal_drive_fails_every_access_to_an_object_it_lacks(rigs, index):
    rig = rigs('minimal')
    sdo = rig.nodes[1].sdo
    assert abort_code(lambda: sdo.upload(index, 0)) == 0x06020000
    assert abort_code(lambda: sdo.download(index, 0, b'\x00\x00')) == 0x06020000


def test_sdo_fails_for_missing_sub_indices_and_read_only_objects(rigs):
    rig = rigs('generic')
    sdo = rig.nodes[1].sdo
    assert abort_code(lambda: sdo.upload(0x1400, 3)) == 0x06090011      # RPDO: no inhibit
    assert abort_code(lambda: sdo.download(0x1400, 3, b'\x00\x00')) == 0x06090011
    assert abort_code(lambda: sdo.download(0x1018, 1, struct.pack('<L', 1))) == 0x06010002
    # Segmented, the refusal comes at the initiate: one answer, the abort, no segment taken.
    start = time.monotonic()
    assert abort_code(lambda: sdo.download(0x1018, 1, struct.pack('<L', 1),
                                           force_segment=True)) == 0x06010002
    answers = rig.frames.matching(SDO_RESPONSE + 1, since=start)
    assert [m.data[0] for m in answers] == [0x80]


def test_sdo_fails_for_downloads_of_the_wrong_size(rigs):
    rig = rigs('generic')
    sdo = rig.nodes[1].sdo
    # 0x60FF is INTEGER32, 4 bytes. Expedited with one byte: canopen's length mismatch.
    assert abort_code(lambda: sdo.download(0x60FF, 0, b'\x01')) == 0x06070010
    # Segmented, the announced size is checked at the initiate: 8 > 4 too high, 2 < 4 low.
    assert abort_code(lambda: sdo.download(0x60FF, 0, bytes(8))) == 0x06070012
    assert abort_code(lambda: sdo.download(0x60FF, 0, b'\x01\x00',
                                           force_segment=True)) == 0x06070013
    sdo.download(0x60FF, 0, struct.pack('<i', 1234), force_segment=True)  # 4 bytes fit
    assert sdo[0x60FF].raw == 1234


def test_sdo_fails_reading_a_write_only_object(rigs, tmp_path):
    # A dictionary of the user's own (a path): the generic one with a write-only controlword.
    text = open(eds_path()).read()
    text = text.replace('ParameterName=Controlword\nObjectType=0x7\nDataType=0x0006\n'
                        'AccessType=rw', 'ParameterName=Controlword\nObjectType=0x7\n'
                        'DataType=0x0006\nAccessType=wo')
    path = tmp_path / 'write_only_controlword.eds'
    path.write_text(text)
    rig = rigs(str(path))
    sdo = rig.nodes[1].sdo
    assert abort_code(lambda: sdo.upload(0x6040, 0)) == 0x06010001
    sdo.download(0x6040, 0, b'\x06\x00')                       # and it is still written


def test_vendor_tpdo_cob_id_fails_clearing_its_fixed_bit_30(rigs):
    rig = rigs('vendor')
    sdo = rig.nodes[1].sdo
    assert sdo[0x1800][1].raw == 0x40000181
    sdo.download(0x1800, 1, struct.pack('<L', 0xC0000181))   # invalid, bit 30 kept: taken
    # Bit 30 cleared (what canopen's PdoMap.save writes for a map it did not read back).
    assert abort_code(lambda: sdo.download(0x1800, 1, struct.pack('<L', 0x80000181))) == \
        0x06090030
    sdo.download(0x1800, 1, struct.pack('<L', 0x40000181))   # valid again
    # The generic drive keeps no COB-ID bit: the same write is taken there.
    generic = rigs('generic').nodes[1].sdo
    generic.download(0x1800, 1, struct.pack('<L', 0x80000181))
    generic.download(0x1800, 1, struct.pack('<L', 0xC0000181))


# -- rated torque -----------------------------------------------------------------------------

def test_vendor_rated_torque_fails_to_be_written_and_scales_the_torques(rigs):
    rig = rigs('vendor')
    node = rig.nodes[1]
    assert abort_code(lambda: node.sdo.download(0x6076, 0, struct.pack('<L', 120))) == \
        0x06010002
    # The drive keeps its EDS value, not the simulator's rated_torque of 120 mN·m.
    assert node.sdo[0x6076].raw == 150
    rig.robot.set_ball_stuck(True)
    start_and_enable(rig, 1)
    # Ball stuck, target 0: the motor current is the feedforward alone. 250 ‰ of
    # 150 mN·m = 0.0375 N·m = 0.030 N·m/A × 1.25 A (1.0 A had 0x6076 been 120).
    node.rpdo[2]['Torque offset'].raw = 250
    start = time.monotonic()
    node.rpdo[2].transmit()
    msg = rig.frames.wait_for(0x281, lambda m: struct.unpack('<ih', bytes(m.data))[1] == 250,
                              since=start, timeout=WAIT, what='torque actual 250 per mille')
    # 0x6077 = 1000 × 0.0375 / 0.150 = 250 ‰, which a master reading 0x6076 = 150 back
    # turns into the 0.0375 N·m the motor really gives.
    assert struct.unpack('<ih', bytes(msg.data))[0] == 0
    with rig.robot.locked():
        current = rig.robot.simulator.motor_state(0).current
    assert current == pytest.approx(0.0375 / TORQUE_CONSTANT, rel=1e-3)
    assert current * TORQUE_CONSTANT == pytest.approx(250 / 1000 * 0.150, rel=1e-3)


def test_generic_rated_torque_succeeds_taking_the_motor_value(rigs):
    # Commissioned for its motor: 0x6076 powers up with rated_torque (0.2 N·m → 200 mN·m).
    rig = rigs('generic', config=SimulatorConfig(rated_torque=0.2))
    assert rig.nodes[1].sdo[0x6076].raw == 200


# -- node guarding ------------------------------------------------------------------------------

def test_node_guarding_succeeds_with_the_nmt_state_and_an_alternating_toggle(rigs):
    rig = rigs('minimal')
    node = rig.nodes[1]
    # State in bits 0-6 (0x7F pre-operational, 0x05 operational, 0x04 stopped), bit 7 the
    # toggle: 0 in the first answer after boot-up, then 1, 0, 1 …
    assert [guard_answer(rig, 1) for _ in range(2)] == [0x7F, 0xFF]
    node.nmt.state = 'OPERATIONAL'           # NMT and RTR arrive in the order sent
    assert [guard_answer(rig, 1) for _ in range(2)] == [0x05, 0x85]
    node.nmt.state = 'STOPPED'
    assert [guard_answer(rig, 1) for _ in range(3)] == [0x04, 0x84, 0x04]
    # Reset communication: boot-up, and the toggle starts again from 0.
    start = time.monotonic()
    node.nmt.state = 'RESET COMMUNICATION'
    rig.frames.wait_for(0x701, lambda m: bytes(m.data) == b'\x00', since=start,
                        timeout=WAIT, what='boot-up')
    assert guard_answer(rig, 1) == 0x7F
    assert guard_answer(rig, 2) == 0x7F       # node 2 kept its own toggle from 0
    # canopen's NmtMaster reads the answers as the state: PRE-OPERATIONAL.
    assert node.nmt.state == 'PRE-OPERATIONAL'


def test_node_guarding_fails_to_be_answered_while_the_heartbeat_runs(rigs):
    rig = rigs('generic')
    sdo = rig.nodes[1].sdo

    def two_guard_requests() -> None:
        for _ in range(2):
            rig.master_bus().send(can.Message(arbitration_id=0x701, is_remote_frame=True,
                                              dlc=1, is_extended_id=False))
    sdo[0x1017].raw = 0                       # heartbeat off: guarding is answered
    start = time.monotonic()
    two_guard_requests()
    # The answers are 0x7F, 0xFF (the toggle at 1 in the second; a heartbeat that left
    # just before 0x1017 took effect is 0x7F).
    rig.frames.wait_for(0x701, lambda m: m.data[0] == 0xFF, since=start, timeout=WAIT,
                        what='second guard answer')
    sdo[0x1017].raw = 100                     # heartbeat on: no more answers (CiA 301)
    start = time.monotonic()
    two_guard_requests()
    assert sdo[0x1000].raw == 0x00020192      # answered after both requests were handled
    # Answers would now be 0x7F (the toggle back at 0) and 0xFF: a heartbeat is never
    # 0xFF, and only 0x7F heartbeats came.
    assert all(m.data[0] == 0x7F for m in rig.frames.matching(0x701, since=start))
    assert rig.robot.rejected_frames() == {}


def test_life_guarding_succeeds_quick_stopping_then_clearing_when_guarded_again(rigs):
    rig = rigs('minimal')
    node = rig.nodes[1]
    # Life time 50 ms × 10 = 500 ms: a guard request may come late on a loaded machine (the
    # master's sending thread waits for the GIL) without being missed.
    node.sdo[0x100C].raw = 50                 # guard time [ms]
    node.sdo[0x100D].raw = 10                 # life time factor
    node.nmt.start_node_guarding(0.05)        # canopen's master: an RTR every 50 ms
    try:
        rig.frames.wait_for(0x701, timeout=WAIT, what='first guard answer')
        start_and_enable(rig, 1)
        start = time.monotonic()
        send_rpdo1(node, 0x0F, TARGET_INCREMENTS)
        rig.frames.wait_for(0x181, lambda m: tpdo1(m)[1] > 20000, since=start,
                            timeout=WAIT, what='running')
        stopped = time.monotonic()
        node.nmt.stop_node_guarding()
        emcy = rig.frames.wait_for(EMCY + 1, since=stopped, timeout=WAIT, what='EMCY 0x8130')
        code, register = struct.unpack_from('<HB', emcy.data)
        assert code == 0x8130                 # life guard or heartbeat error
        assert register == 0x11               # generic + communication (CiA 301 Table 47)
        last_answer = max(m.timestamp for m in rig.frames.matching(0x701)
                          if m.timestamp < emcy.timestamp)
        # Not before the life time (500 ms, less 10 ms for the drive's own processing).
        assert emcy.timestamp - last_answer >= 0.49
        # No 0x6007 on this drive: its fixed reaction, a quick stop (0x605A = 2: ramp, then
        # SWITCH ON DISABLED).
        wait_state(rig, 1, State.SWITCH_ON_DISABLED, since=stopped, timeout=WAIT)
        wait_for(lambda: abs(rig.robot.drive(1).value(0x606C)) < 200, WAIT, 'standstill')
        resumed = time.monotonic()
        node.nmt.start_node_guarding(0.05)
        reset = rig.frames.wait_for(EMCY + 1, since=resumed, timeout=WAIT,
                                    what='EMCY error reset')
        assert bytes(reset.data[:3]) == b'\x00\x00\x00'   # code 0, error register clear
    finally:
        node.nmt.stop_node_guarding()
    start_and_enable(rig, 1)                  # and it can be enabled again


def _expedited_download(index: int, subindex: int, data: bytes) -> bytes:
    """Return an SDO initiate download frame, expedited with its size (CiA 301 §7.2.4.3.3)."""
    command = 0x23 | (4 - len(data)) << 2
    return struct.pack('<BHB', command, index, subindex) + data.ljust(4, b'\x00')


def test_life_guarding_succeeds_discounting_a_stall_of_the_drive():
    # The drive alone, on its own clock: life time 50 ms × 3 = 150 ms.
    bus = can.Bus(interface='virtual', channel=f'dict-stall-{uuid.uuid4().hex[:8]}')
    try:
        drive = EmulatedDrive(1, canopen.Network(bus), eds_path('minimal'), 4096, 0.12)
        drive.power_on()
        drive.on_frame(0x601, _expedited_download(0x100C, 0, struct.pack('<H', 50)), 0.0)
        drive.on_frame(0x601, _expedited_download(0x100D, 0, b'\x03'), 0.0)
        drive.service(5.0)
        assert drive.value(0x1001) == 0       # not armed before the first request
        assert drive.on_guard_request(0, 5.0)  # canopen's request has DLC 0
        # Stalled from 5.0 to 6.1 (VirtualRobot calls skip_unobserved with the stall less
        # its tolerance): the request counts as heard at 6.0, so 6.1 is 100 ms after it …
        drive.skip_unobserved(1.0, 6.1)
        drive.service(6.1)
        assert drive.value(0x1001) == 0
        # … and 6.2 is 200 ms > 150 ms: the life guard event.
        drive.service(6.2)
        assert drive.value(0x1001) == 0x11 and drive.value(0x603F) == 0x8130
        assert drive.on_guard_request(1, 6.3)
        assert drive.value(0x1001) == 0
        drive.power_off()
    finally:
        bus.shutdown()


def test_guarding_logic_succeeds_with_toggle_arming_and_deadline():
    guarding = NodeGuarding()
    assert [guarding.answer('PRE-OPERATIONAL', 0.0) for _ in range(3)] == [0x7F, 0xFF, 0x7F]
    assert not guarding.check(100.0)           # 0x100C = 0: no life guarding
    guarding.configure(100, 2)                 # life time 200 ms, armed by the next request
    assert guarding.life_time == pytest.approx(0.2)
    assert not guarding.check(200.0)
    assert guarding.answer('OPERATIONAL', 200.0) == 0x85   # the toggle went on: 1
    assert not guarding.check(200.2)           # exactly the life time: still alive
    assert guarding.check(200.21) and guarding.lost
    assert not guarding.check(300.0)           # raised once
    guarding.answer('OPERATIONAL', 300.0)
    assert not guarding.lost
    guarding.configure(100, 0)                 # factor 0: disarmed
    assert not guarding.check(1000.0)


def test_guard_request_fails_counted_with_a_wrong_length(rigs):
    rig = rigs('minimal')
    rig.master_bus().send(can.Message(arbitration_id=0x701, is_remote_frame=True, dlc=8,
                                      is_extended_id=False))
    rig.master_bus().send(can.Message(arbitration_id=0x77F, is_remote_frame=True, dlc=1,
                                      is_extended_id=False))   # node 127 is not here
    wait_for(lambda: rig.robot.rejected_frames() == {'wrong length': 1, 'remote frame': 1},
             WAIT, 'one wrong length, one remote frame')
    assert guard_answer(rig, 1) == 0x7F      # the first answer since boot-up


# -- sim_node ---------------------------------------------------------------------------------

def test_drive_eds_parameter_fails_refused_with_the_reason():
    assert DRIVE_EDS_PARAMETER.reason_invalid([]) is None
    assert DRIVE_EDS_PARAMETER.reason_invalid(['minimal', 'vendor']) is None
    assert "'vendr' is no shipped drive dictionary" in \
        DRIVE_EDS_PARAMETER.reason_invalid(['vendr'])
    assert '3 entries for 2 drives' in DRIVE_EDS_PARAMETER.reason_invalid(['generic'] * 3)
    assert 'not a list of strings' in DRIVE_EDS_PARAMETER.reason_invalid(7)


def test_sim_node_succeeds_loading_drive_eds_and_refusing_a_bad_one(ros):
    channel = f'dict-simnode-{uuid.uuid4().hex[:8]}'
    common = [Parameter('can_interface', value='virtual'),
              Parameter('can_channel', value=channel)]
    node = SimNode(context=ros.context, parameter_overrides=common + [
        Parameter('drive_eds', value=['minimal', 'vendor'])])
    ros.add(node)
    wait_for(lambda: node.robot is not None, WAIT, 'bus open')
    assert [node.robot.drive(n).eds for n in (1, 2)] == [eds_path('minimal'),
                                                         eds_path('vendor')]
    result = node.set_parameters([Parameter('drive_eds', value=['generic'])])[0]
    assert not result.successful and 'read once at start' in result.reason
    node.stop_safely()
    # A name that is none: refused at declare time, the default (generic) used instead.
    refused = SimNode(context=ros.context, parameter_overrides=common + [
        Parameter('drive_eds', value=['vendr'])])
    ros.add(refused)
    assert list(refused.get_parameter('drive_eds').value) == ['generic']
    wait_for(lambda: refused.robot is not None, WAIT, 'bus open')
    assert refused.robot.drive(1).eds == eds_path()


def test_sim_node_fails_to_run_drives_on_a_dictionary_they_cannot_use(ros, tmp_path):
    # A file that exists is a drive_eds value; that the emulated drives cannot run it (no
    # 0x60FF) is found when they start: the node stays up, says why and runs no drives.
    without = tmp_path / 'no_60ff.eds'
    without.write_text(open(eds_path()).read().replace('[60FF]', '[2FFF]'))
    node = SimNode(context=ros.context, parameter_overrides=[
        Parameter('can_interface', value='virtual'),
        Parameter('can_channel', value=f'dict-unusable-{uuid.uuid4().hex[:8]}'),
        Parameter('drive_eds', value=[str(without)])])
    ros.add(node)
    assert list(node.get_parameter('drive_eds').value) == [str(without)]
    diagnostics = Inbox(ros.node('probe'), DiagnosticArray, '/diagnostics')
    diagnostics.wait_for(
        lambda m: 'needs 0x60FF' in status_values(m, 'emulated drives').get('_message', ''),
        WAIT, 'the reason in /diagnostics')
    assert node.robot is None
