"""The emulated drives as a CANopen master sees them over a python-can virtual bus.

A canopen RemoteNode (the drive's EDS) talks to the VirtualRobot on the same in-process
channel; expected values come from CiA 301 / CiA 402 and the EDS defaults, not from the
simulator's code.
"""

from __future__ import annotations

import statistics
import struct
import time

import can
import canopen
import pytest
from canopen.sdo import SdoAbortedError

from omniball_common.cia402 import State, state_from_statusword
from sim_support import (ENABLE_SEQUENCE, MASTER_TIMEOUT_MS, SDO_TIMEOUT, TIMEOUT, enable,
                         make_rig, operational, send_rpdo1, tpdo1, wait_state)
from support import wait_for


@pytest.fixture
def rig(request):
    rig = make_rig(request.node.name)
    yield rig
    rig.close()


def sdo_abort_code(action) -> int:
    with pytest.raises(SdoAbortedError) as error:
        action()
    return error.value.code


# -- boot, NMT, SDO ------------------------------------------------------------------------

def test_boot_succeeds_with_bootup_frame_then_pre_operational_heartbeat(request):
    rig = make_rig(request.node.name, start=False)
    try:
        rig.robot.start()
        for node_id in (1, 2):
            bootup = rig.frames.wait_for(0x700 + node_id, what='boot-up')
            # CiA 301: the boot-up message is the heartbeat COB-ID with one byte 0x00.
            assert bytes(bootup.data) == b'\x00'
            heartbeats = [m for m in rig.frames.matching(0x700 + node_id)]
            rig.frames.wait_for(0x700 + node_id, lambda m: m.data[0] == 0x7F,
                                what='PRE-OPERATIONAL heartbeat')
            heartbeats = rig.frames.matching(0x700 + node_id)
            assert heartbeats[0].data[0] == 0x00  # boot-up comes first
            assert all(m.data[0] == 0x7F for m in heartbeats[1:])  # 127 = PRE-OPERATIONAL
        # No PDO leaves a drive before NMT start.
        assert rig.frames.matching(0x181) == [] and rig.frames.matching(0x182) == []
    finally:
        rig.close()


def test_sdo_read_succeeds_with_identity_and_eds_defaults(rig):
    node = rig.nodes[2]
    assert node.sdo[0x1000].raw == 0x00020192       # CiA 402 profile, servo drive
    assert node.sdo[0x1018][2].raw == 0x00000402
    assert node.sdo[0x1018][4].raw == 0x4F420000 + 2  # serial carries the node id
    assert node.sdo[0x1014].raw == 0x80 + 2           # EMCY COB-ID of node 2
    assert node.sdo[0x1400][1].raw == 0x200 + 2
    assert node.sdo[0x1801][1].raw == 0x280 + 2
    assert node.sdo[0x1600][1].raw == 0x60400010      # controlword, 16 bits
    assert node.sdo[0x1600][2].raw == 0x60FF0020      # target velocity, 32 bits
    assert node.sdo[0x1A01][1].raw == 0x60640020      # position actual, 32 bits
    assert node.sdo[0x1A01][2].raw == 0x60770010      # torque actual, 16 bits
    assert node.sdo[0x6076].raw == 120                # 0.12 N·m rated torque in mN·m
    # A 40-character string needs a segmented upload.
    assert node.sdo[0x1008].raw == 'omniball emulated CiA 402 velocity drive'
    state = state_from_statusword(node.sdo[0x6041].raw)
    assert state is State.SWITCH_ON_DISABLED


def test_sdo_write_succeeds_and_reads_back(rig):
    node = rig.nodes[1]
    node.sdo[0x6085].raw = 123456
    node.sdo[0x1017].raw = 50
    node.sdo[0x6060].raw = 3
    assert node.sdo[0x6085].raw == 123456
    assert node.sdo[0x1017].raw == 50
    assert node.sdo[0x6061].raw == 3  # the display follows the mode at once


@pytest.mark.parametrize('index, subindex, value, code', [
    (0x6041, 0, 5, 0x06010002),        # statusword is read-only
    (0x1000, 0, 1, 0x06010002),        # device type is read-only
    (0x6060, 0, 1, 0x06090030),        # profile position: not supported
    (0x605A, 0, 3, 0x06090030),        # quick stop option 3 (current limit) not supported
    (0x6076, 0, 0, 0x06090032),        # rated torque below its LowLimit 1
    (0x6007, 0, 4, 0x06090031),        # abort connection option above its HighLimit 3
    (0x1400, 2, 250, 0x06090030),      # reserved RPDO transmission type
    (0x1600, 1, 0x60410010, 0x08000022),  # mapping while RPDO1 is valid
])
def test_sdo_write_fails_with_abort_code(rig, index, subindex, value, code):
    variable = rig.nodes[1].sdo[index] if subindex == 0 else rig.nodes[1].sdo[index][subindex]
    assert sdo_abort_code(lambda: setattr(variable, 'raw', value)) == code


def test_sdo_access_fails_with_abort_for_missing_objects_and_wrong_length(rig):
    sdo = rig.nodes[1].sdo
    assert sdo_abort_code(lambda: sdo.upload(0x2345, 0)) == 0x06020000  # no such object
    assert sdo_abort_code(lambda: sdo.upload(0x1018, 9)) == 0x06090011  # no such sub-index
    # 0x6040 is UNSIGNED16: four bytes do not match its length.
    assert sdo_abort_code(lambda: sdo.download(0x6040, 0, b'\x06\x00\x00\x00')) == 0x06070010


def test_pdo_mapping_fails_with_abort_for_unmappable_or_oversized_entries(rig):
    sdo = rig.nodes[1].sdo
    sdo[0x1400][1].raw = 0x80000000 | 0x201   # invalidate RPDO1 first (CiA 301 procedure)
    sdo[0x1600][0].raw = 0
    # The statusword cannot be received, the device type is not mappable, a wrong length.
    for entry in (0x60410010, 0x10000020, 0x60FF0010):
        assert sdo_abort_code(lambda e=entry: setattr(sdo[0x1600][1], 'raw', e)) == 0x06040041
    for sub in range(1, 4):
        sdo[0x1600][sub].raw = 0x60FF0020     # three 32-bit objects = 96 bits > 64
    assert sdo_abort_code(lambda: setattr(sdo[0x1600][0], 'raw', 3)) == 0x06040042
    sdo[0x1600][0].raw = 2                    # 64 bits fit


def test_nmt_succeeds_through_start_stop_pre_operational(rig):
    node = rig.nodes[1]
    for command, state_byte in (('OPERATIONAL', 0x05), ('STOPPED', 0x04),
                                ('PRE-OPERATIONAL', 0x7F)):
        start = time.monotonic()
        node.nmt.state = command
        rig.frames.wait_for(0x701, lambda m, s=state_byte: m.data[0] == s, since=start,
                            what=f'heartbeat state {state_byte:#x}')
        assert rig.robot.nmt_state(1) == command
    assert rig.robot.nmt_state(2) == 'PRE-OPERATIONAL'  # addressed to node 1 only


def test_sdo_fails_silently_while_stopped(rig):
    node = rig.nodes[1]
    node.nmt.state = 'STOPPED'
    rig.frames.wait_for(0x701, lambda m: m.data[0] == 0x04, what='STOPPED')
    node.sdo.RESPONSE_TIMEOUT = 0.2
    with pytest.raises(canopen.SdoCommunicationError):
        node.sdo[0x1000].raw
    # Neither an answer nor an abort for 0x1000 (bytes 1-2 of an SDO frame: the index).
    assert [m for m in rig.frames.matching(0x581) if m.data[1:3] == b'\x00\x10'] == []


def test_nmt_reset_node_succeeds_with_bootup_and_default_dictionary(rig):
    node = rig.nodes[1]
    node.sdo[0x6085].raw = 1000          # application parameter
    node.sdo[0x1017].raw = 40            # communication parameter
    start = time.monotonic()
    node.nmt.state = 'RESET'
    rig.frames.wait_for(0x701, lambda m: m.data[0] == 0x00, since=start, what='boot-up')
    assert node.sdo[0x6085].raw == 200000  # EDS default
    assert node.sdo[0x1017].raw == 100


def test_nmt_reset_communication_succeeds_keeping_application_parameters(rig):
    node = rig.nodes[1]
    node.sdo[0x6085].raw = 1000
    node.sdo[0x1017].raw = 40
    start = time.monotonic()
    node.nmt.state = 'RESET COMMUNICATION'
    rig.frames.wait_for(0x701, lambda m: m.data[0] == 0x00, since=start, what='boot-up')
    assert node.sdo[0x6085].raw == 1000  # 0x6000 area kept
    assert node.sdo[0x1017].raw == 100   # 0x1000 area back to defaults


# -- PDOs and the state machine --------------------------------------------------------------

def test_tpdos_succeed_on_sync_only_in_operational(rig):
    node = rig.nodes[1]
    for _ in range(5):
        rig.network.sync.transmit()
    node.sdo[0x1000].raw  # the answer comes after the drive handled the five SYNCs
    assert rig.frames.matching(0x181) == []  # PRE-OPERATIONAL: no TPDO
    node.nmt.state = 'OPERATIONAL'
    rig.start_sync()
    msg = rig.frames.wait_for(0x181, what='TPDO1')
    tpdo2 = rig.frames.wait_for(0x281, what='TPDO2')
    assert len(msg.data) == 6 and len(tpdo2.data) == 6  # 16+32 and 32+16 bits
    word, velocity = tpdo1(msg)
    assert state_from_statusword(word) is State.SWITCH_ON_DISABLED and velocity == 0


def test_tpdo_succeeds_every_nth_sync_with_transmission_type_n(request):
    rig = make_rig(request.node.name)
    try:
        node = rig.nodes[1]
        node.tpdo.read()
        node.tpdo[1].trans_type = 4
        node.tpdo[1].save()
        node.nmt.state = 'OPERATIONAL'
        rig.frames.wait_for(0x701, lambda m: m.data[0] == 0x05, what='OPERATIONAL')
        start = time.monotonic()
        for _ in range(40):
            sent = time.monotonic()
            rig.network.sync.transmit()
            rig.frames.wait_for(0x281, since=sent, what='TPDO2 on each SYNC')
        # 40 SYNCs with type 4: exactly one TPDO1 per four SYNCs; TPDO2 (type 1) on all.
        assert len(rig.frames.matching(0x181, since=start)) == 10
        assert len(rig.frames.matching(0x281, since=start)) == 40
    finally:
        rig.close()


def test_state_machine_succeeds_through_enable_sequence_and_velocity_follows(rig):
    node = enable(rig, 1, velocity=0)
    start = time.monotonic()
    send_rpdo1(node, 0x0F, 50000)
    msg = rig.frames.wait_for(0x181, lambda m: abs(tpdo1(m)[1] - 50000) < 1000, since=start,
                              what='velocity actual near 50000 increments/s')
    word, _ = tpdo1(msg)
    assert word & 0x0400                  # bit 10: target reached
    assert word & 0x0200                  # bit 9: remote
    assert rig.robot.cia402_state(2) is State.SWITCH_ON_DISABLED  # the other drive untouched
    start = time.monotonic()
    send_rpdo1(node, 0x07, 50000)         # disable operation → SWITCHED ON, power stage off
    wait_state(rig, 1, State.SWITCHED_ON, since=start)


def test_state_machine_fails_to_skip_steps(rig):
    node = operational(rig, 1)
    send_rpdo1(node, 0x0F)                # enable from SWITCH ON DISABLED: no transition
    assert state_from_statusword(node.sdo[0x6041].raw) is State.SWITCH_ON_DISABLED


def test_rpdo_remap_succeeds_and_is_honoured(rig):
    node = rig.nodes[1]
    node.rpdo.read()
    node.tpdo.read()
    # RPDO1: target velocity only; the controlword goes by SDO. TPDO1: statusword only.
    node.rpdo[1].clear()
    node.rpdo[1].add_variable(0x60FF)
    node.rpdo[1].save()
    node.tpdo[1].clear()
    node.tpdo[1].add_variable(0x6041)
    node.tpdo[1].save()
    assert node.sdo[0x1600][0].raw == 1 and node.sdo[0x1600][1].raw == 0x60FF0020
    node.sdo[0x6060].raw = 3
    node.nmt.state = 'OPERATIONAL'
    rig.start_sync()
    for controlword in ENABLE_SEQUENCE:
        node.sdo[0x6040].raw = controlword
    assert state_from_statusword(node.sdo[0x6041].raw) is State.OPERATION_ENABLED
    node.rpdo[1]['Target velocity'].raw = -30000
    start = time.monotonic()
    node.rpdo[1].transmit()
    wait_for(lambda: abs(node.sdo[0x606C].raw + 30000) < 1000, TIMEOUT, 'velocity −30000')
    assert all(len(m.data) == 2 for m in rig.frames.matching(0x181, since=start))
    # A frame of the old RPDO1 layout (6 bytes) no longer fits: ignored and counted.
    rig.master_bus().send(can.Message(arbitration_id=0x201, data=b'\x0f\x00\x10\x27\x00\x00',
                                      is_extended_id=False))
    wait_for(lambda: rig.robot.rejected_frames().get('wrong length') == 1, TIMEOUT,
             'the 6-byte RPDO1 counted')


def test_quick_stop_succeeds_with_quick_stop_deceleration_then_disables(rig):
    node = rig.nodes[1]
    # 150000 increments/s² = 57.5 rad/s² at the roller: 1.2 N·m with the default H =
    # 0.0210 kg·m², within the drive's 1.8 N·m, so the ramp, not the current, sets it.
    deceleration = 150000                 # increments/s² (0x6085)
    node.sdo[0x6085].raw = deceleration
    node = enable(rig, 1)
    start = time.monotonic()
    send_rpdo1(node, 0x0F, 200000)
    rig.frames.wait_for(0x181, lambda m: abs(tpdo1(m)[1] - 200000) < 1000, since=start,
                        what='at 200000 increments/s')
    stop = time.monotonic()
    send_rpdo1(node, 0x02, 200000)        # quick stop command (bit 2 cleared)
    wait_state(rig, 1, State.QUICK_STOP_ACTIVE, since=stop)
    # Option 2 (EDS default): ramp with 0x6085, then SWITCH ON DISABLED.
    wait_state(rig, 1, State.SWITCH_ON_DISABLED, since=stop)
    # Between 175000 and 25000 increments/s the speed follows the 0x6085 ramp: a line of
    # slope −150000 increments/s² through the TPDO1 samples, each at its bus timestamp (when
    # the drive sent it, not when this thread saw it). Loaded, the fit came within 0.1 %.
    ramp = [(m.timestamp, tpdo1(m)[1]) for t, m in rig.frames.frames
            if m.arbitration_id == 0x181 and t >= stop and 25000 <= tpdo1(m)[1] <= 175000]
    fit = statistics.linear_regression([t for t, _ in ramp], [v for _, v in ramp])
    assert -fit.slope == pytest.approx(deceleration, rel=0.1)


def test_halt_succeeds_holding_zero_with_profile_deceleration(rig):
    node = enable(rig, 1)
    start = time.monotonic()
    send_rpdo1(node, 0x0F, 100000)
    rig.frames.wait_for(0x181, lambda m: tpdo1(m)[1] > 99000, since=start, what='running')
    start = time.monotonic()
    send_rpdo1(node, 0x010F, 100000)      # bit 8 halt
    msg = rig.frames.wait_for(0x181, lambda m: tpdo1(m)[1] == 0, since=start, what='halted')
    assert state_from_statusword(tpdo1(msg)[0]) is State.OPERATION_ENABLED


# -- faults ---------------------------------------------------------------------------------

def test_fault_succeeds_with_emcy_and_reset_on_rising_edge(rig):
    node = enable(rig, 1)
    start = time.monotonic()
    rig.robot.inject_fault(1, 0x2310)
    emcy = rig.frames.wait_for(0x81, since=start, what='EMCY')
    code, register = struct.unpack_from('<HB', emcy.data)
    assert len(emcy.data) == 8 and code == 0x2310
    assert register == 0b11               # generic + current (CiA 301 error register)
    wait_state(rig, 1, State.FAULT, since=start)
    assert node.sdo[0x603F].raw == 0x2310
    assert node.sdo[0x1001].raw == 0b11
    # Bit 7 already high does not reset: only its rising edge does.
    send_rpdo1(node, 0x80)
    wait_state(rig, 1, State.SWITCH_ON_DISABLED, since=start)
    reset = rig.frames.wait_for(0x81, lambda m: m.data[0:2] == b'\x00\x00', since=start,
                                what='EMCY error reset')
    assert reset.data[2] == 0             # error register clear
    assert node.sdo[0x603F].raw == 0
    send_rpdo1(node, 0x80)                # held high: nothing more happens
    enable(rig, 1)                        # and the drive can be enabled again


def test_fault_reset_fails_while_a_persistent_fault_is_present(rig):
    node = enable(rig, 2)
    start = time.monotonic()
    rig.robot.inject_fault(2, 0x4210, persistent=True)
    wait_state(rig, 2, State.FAULT, since=start)
    send_rpdo1(node, 0x00)
    send_rpdo1(node, 0x80)
    assert state_from_statusword(node.sdo[0x6041].raw) is State.FAULT
    rig.robot.clear_fault(2)
    start = time.monotonic()
    send_rpdo1(node, 0x00)
    send_rpdo1(node, 0x80)
    wait_state(rig, 2, State.SWITCH_ON_DISABLED, since=start)


# -- master loss ----------------------------------------------------------------------------

def test_master_loss_succeeds_quick_stopping_on_rpdo_and_sync_silence(rig):
    node = enable(rig, 1)
    start = time.monotonic()
    send_rpdo1(node, 0x0F, 100000)
    rig.frames.wait_for(0x181, lambda m: tpdo1(m)[1] > 99000, since=start, what='running')
    lost = time.monotonic()
    rig.network.sync.stop()               # the master dies: no SYNC, no RPDO
    rig.sync_running = False
    emcy = rig.frames.wait_for(0x81, since=lost, what='EMCY RPDO timeout')
    assert struct.unpack_from('<H', emcy.data)[0] == 0x8250
    assert emcy.data[2] & 0x10            # communication error bit
    wait_for(lambda: rig.robot.cia402_state(1) is State.SWITCH_ON_DISABLED, TIMEOUT,
             'quick stop to SWITCH ON DISABLED')
    wait_for(lambda: abs(rig.robot.drive(1).value(0x606C)) < 200, TIMEOUT, 'standstill')


def test_master_loss_succeeds_quick_stopping_on_heartbeat_loss(rig):
    node = rig.nodes[2]
    master_id = 0x7F
    node.sdo[0x1016][1].raw = master_id << 16 | MASTER_TIMEOUT_MS   # watch node 127
    node.sdo[0x1400][5].raw = 0                        # RPDO deadline off: heartbeat only
    heartbeat = rig.network.send_periodic(0x700 + master_id, [0x05], 0.02)
    try:
        node = enable(rig, 2)
        rig.network.sync.stop()
        rig.sync_running = False
        quiet = time.monotonic()
        # 1.5 consumer times on the heartbeat alone: a heartbeat of the drive's own after
        # that shows it ran so long, and its SDO answer comes after its checks of then.
        rig.frames.wait_for(0x702, since=quiet + 1.5 * MASTER_TIMEOUT_MS / 1000,
                            what='past the consumer time')
        assert state_from_statusword(node.sdo[0x6041].raw) is State.OPERATION_ENABLED
        assert rig.frames.matching(0x82) == []
        lost = time.monotonic()
    finally:
        heartbeat.stop()
    emcy = rig.frames.wait_for(0x82, since=lost, what='EMCY heartbeat')
    assert struct.unpack_from('<H', emcy.data)[0] == 0x8130
    wait_for(lambda: rig.robot.cia402_state(2) is State.SWITCH_ON_DISABLED, TIMEOUT,
             'quick stop to SWITCH ON DISABLED')


# -- malformed frames and power ---------------------------------------------------------------

def test_malformed_frames_fail_to_disturb_the_drive_and_are_counted(rig):
    node = enable(rig, 1)
    bus = rig.master_bus()
    bad = [
        can.Message(arbitration_id=0x201, data=b'\x0f\x00', is_extended_id=False),   # short
        can.Message(arbitration_id=0x201, data=bytes(8), is_extended_id=False),      # long
        can.Message(arbitration_id=0x601, data=b'\x40\x00', is_extended_id=False),   # SDO
        can.Message(arbitration_id=0x000, data=b'\x01', is_extended_id=False),       # NMT
        can.Message(arbitration_id=0x080, data=bytes(3), is_extended_id=False),      # SYNC
        can.Message(arbitration_id=0x000, data=b'\x07\x01', is_extended_id=False),   # NMT cs
        can.Message(arbitration_id=0x6AB, data=bytes(8), is_extended_id=False),      # unknown
        can.Message(arbitration_id=0x601, is_remote_frame=True, dlc=8,
                    is_extended_id=False),
        can.Message(arbitration_id=0x18FF0001, data=bytes(8), is_extended_id=True),
    ]
    for msg in bad:
        bus.send(msg)
    expected = {'wrong length': 5, 'invalid content': 1, 'unknown id': 1, 'remote frame': 1,
                'extended id': 1}
    wait_for(lambda: rig.robot.rejected_frames() == expected, TIMEOUT, f'counts {expected}')
    assert rig.robot.cia402_state(1) is State.OPERATION_ENABLED
    assert node.sdo[0x1000].raw == 0x00020192   # and it still answers


def test_power_loss_succeeds_with_silence_then_bootup_and_default_dictionary(rig):
    node = rig.nodes[1]
    node.sdo[0x6085].raw = 4321
    rig.robot.power_off(1)
    off = time.time()                     # the clock of the frames' bus timestamps
    # Three heartbeat periods (100 ms) of silence, timed by the other drive, which lives on.
    # python-can stops a periodic task without waiting for its thread: a heartbeat already
    # under way may still go out, at most one.
    rig.frames.wait_for(0x702, lambda m: m.timestamp > off + 0.35,
                        what='the other drive beating on')
    late = [bytes(m.data) for m in rig.frames.matching(0x701) if m.timestamp > off]
    assert late in ([], [b'\x7f'])
    node.sdo.RESPONSE_TIMEOUT = 0.2
    with pytest.raises(canopen.SdoCommunicationError):
        node.sdo[0x1000].raw
    on = time.monotonic()
    rig.robot.power_on(1)
    bootup = rig.frames.wait_for(0x701, since=on, what='boot-up')
    assert bytes(bootup.data) == b'\x00'
    node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT
    assert node.sdo[0x6085].raw == 200000
    assert rig.robot.nmt_state(1) == 'PRE-OPERATIONAL'


def test_stop_succeeds_idempotently_and_restart_boots_again(rig):
    rig.robot.stop()
    rig.robot.stop()
    start = time.monotonic()
    rig.robot.start()
    rig.frames.wait_for(0x702, lambda m: m.data[0] == 0, since=start, what='boot-up')
