"""The VirtualRobot as a whole: PDOs over the coupled physics, fault injection.

Expected values follow DESIGN §4's unit conversions, worked by hand beside each assert.
"""

from __future__ import annotations

import math
import struct
import time

import can
import pytest

from omniball_common.cia402 import State, state_from_statusword
from omniball_driver.ros.driver_node import DriverNode
from omniball_driver.shared_config import shared_config_path
from omniball_dynamics.ros.dynamics_node import DynamicsNode
from omniball_sim.firmware.position_counter import wrap_int32
from omniball_sim.robot.malformed_frames import frames_towards_drives
from sim_support import (ENABLE_SEQUENCE, TIMEOUT, enable, make_rig, operational, send_rpdo1,
                         tpdo1)
from support import REPO, FrameRecorder, wait_for

#: 1 rad/s at the roller in increments/s at the motor: 4 × 4096 / 2π.
INCREMENTS_PER_ROLLER_RADIAN = 4.0 * 4096 / (2 * math.pi)


@pytest.fixture
def rig(request):
    rig = make_rig(request.node.name)
    yield rig
    rig.close()


def test_pdo_velocity_succeeds_moving_the_platform_as_kinematics_says(rig):
    # Sideways left at 0.5 m/s: w1 = −w2 = −0.5 / (√2 × 0.025) = −14.1421 rad/s
    # → ∓14.1421 × 2607.59 = ∓36877 increments/s.
    w = 0.5 / (math.sqrt(2) * 0.025)
    increments = round(w * INCREMENTS_PER_ROLLER_RADIAN)
    assert increments == 36877
    nodes = [enable(rig, node_id) for node_id in (1, 2)]
    send_rpdo1(nodes[0], 0x0F, -increments)
    send_rpdo1(nodes[1], 0x0F, increments)

    # The two RPDO1s reach their drives a moment apart, so vx goes through a transient whose
    # size depends on that moment: wait for the settled motion (both axes at once), which a
    # wrong kinematics or unit never reaches.
    def sideways(truth) -> bool:
        return abs(truth.vy - 0.5) < 1e-4 and abs(truth.vx) < 1e-4
    wait_for(lambda: sideways(rig.robot.ground_truth()), TIMEOUT, 'vy = 0.5 m/s, vx = 0')
    assert not rig.robot.ground_truth().slipping
    # The PI loop leaves no steady error: velocity actual settles on the target.
    rig.frames.wait_for(0x181, lambda m: abs(tpdo1(m)[1] + increments) <= 1,
                        what='velocity actual −36877')


def test_torque_offset_succeeds_in_the_torque_actual_of_tpdo2(rig):
    # Ball stuck, target 0: the velocity loop sees no error, so the motor current is the
    # feedforward alone: 250 ‰ of 0.12 N·m = 0.03 N·m (1 A), reported as 250 ‰ in 0x6077.
    rig.robot.set_ball_stuck(True)
    node = enable(rig, 1)
    node.rpdo[2]['Torque offset'].raw = 250
    start = time.monotonic()
    node.rpdo[2].transmit()
    msg = rig.frames.wait_for(0x281, lambda m: struct.unpack('<ih', bytes(m.data))[1] == 250,
                              since=start, what='torque actual 250 per mille')
    assert struct.unpack('<ih', bytes(msg.data))[0] == 0   # nothing turned
    with rig.robot.locked():
        assert rig.robot.simulator.motor_state(0).current == pytest.approx(1.0, rel=1e-3)


def test_position_succeeds_wrapping_at_int32_like_a_real_counter(rig):
    node = enable(rig, 1)
    rig.robot.preset_position(1, 2 ** 31 - 1000)
    start = time.monotonic()
    send_rpdo1(node, 0x0F, 100000)        # 100000 increments/s: 1000 increments in 10 ms
    msg = rig.frames.wait_for(0x281, lambda m: struct.unpack('<ih', bytes(m.data))[0] < 0,
                              since=start, what='position past +2³¹')
    position = struct.unpack('<ih', bytes(msg.data))[0]
    assert -2 ** 31 <= position < -2 ** 31 + 200000
    assert wrap_int32(2 ** 31) == -2 ** 31 and wrap_int32(-2 ** 31 - 1) == 2 ** 31 - 1


def _sync(rig, hold: float = 0.0) -> tuple[float, can.Message, can.Message]:
    """Send one SYNC; return its send time (wall clock) and drive 1's TPDO1 and TPDO2 for it.

    ``hold`` [s]: the drives' thread is kept from reading the SYNC this long after it went
    out (the delay being modelled: a reader descheduled or waiting for the GIL).
    """
    with rig.robot.locked():
        start = time.monotonic()
        before = time.time()
        rig.master_bus().send(can.Message(arbitration_id=0x80, data=b'', is_extended_id=False))
        sent = (before + time.time()) / 2
        time.sleep(hold)
    # No SYNC producer runs, so the first TPDOs from here on answer this SYNC.
    return (sent, rig.frames.wait_for(0x181, since=start, what='TPDO1 of the SYNC'),
            rig.frames.wait_for(0x281, since=start, what='TPDO2 of the SYNC'))


def test_a_sync_read_late_succeeds_sampling_the_roller_when_it_was_on_the_bus():
    # A drive latches its feedback as the SYNC crosses the wire, whatever its firmware is
    # busy with; the emulated drives, read late by their thread, integrate the physics to
    # the frame's stamp first. The roller turns at 100000 increments/s: a sample 40 ms late
    # would put 4000 increments more between two SYNCs than their send times say.
    rig = make_rig('late-sync')
    try:
        node = operational(rig, 1, sync=False)
        for controlword in ENABLE_SEQUENCE:
            send_rpdo1(node, controlword, 100000)
            _sync(rig)
        deadline = time.monotonic() + TIMEOUT
        while True:
            _, status, _ = _sync(rig)
            if abs(tpdo1(status)[1] - 100000) <= 1:
                break
            assert time.monotonic() < deadline, 'roller never settled at 100000 increments/s'
        assert state_from_statusword(tpdo1(status)[0]) is State.OPERATION_ENABLED
        first, _, sample = _sync(rig)
        second, _, late_sample = _sync(rig, hold=0.04)
        turned = struct.unpack('<ih', bytes(late_sample.data))[0] - \
            struct.unpack('<ih', bytes(sample.data))[0]
        # The PI holds the speed within 1 increment/s; the send times are known to a few µs.
        assert turned == pytest.approx(100000 * (second - first), abs=20)
    finally:
        rig.close()


def test_power_loss_succeeds_with_the_motor_coasting_and_the_other_drive_running(rig):
    nodes = [enable(rig, node_id) for node_id in (1, 2)]
    for node in nodes:
        send_rpdo1(node, 0x0F, 100000)
    wait_for(lambda: rig.robot.ground_truth().roller_speeds[0] > 38.0, TIMEOUT, 'running')
    rig.robot.power_off(1)

    def bridge_off() -> bool:
        with rig.robot.locked():
            state = rig.robot.simulator.motor_state(0)
        return state.mean_current == 0.0 and state.voltage == 0.0
    wait_for(bridge_off, TIMEOUT, 'no current, no voltage on motor 1')
    # Coasting, roller 1 slows only through the platform coupling and rolling resistance.
    wait_for(lambda: rig.robot.ground_truth().roller_speeds[0] < 38.0, TIMEOUT, 'coasting')
    assert rig.robot.cia402_state(2) is State.OPERATION_ENABLED


def test_master_loss_succeeds_bringing_the_platform_to_rest(rig):
    nodes = [enable(rig, node_id) for node_id in (1, 2)]
    for node in nodes:
        send_rpdo1(node, 0x0F, 100000)
    wait_for(lambda: rig.robot.ground_truth().vx > 1.3, TIMEOUT, 'moving')
    rig.network.sync.stop()               # the master goes silent
    rig.sync_running = False
    wait_for(lambda: abs(rig.robot.ground_truth().vx) < 1e-3, TIMEOUT, 'at rest')
    # The quick stop ends in SWITCH ON DISABLED (0x605A = 2) on the drive's next service
    # tick after standstill, not necessarily by the instant the platform is at rest.
    wait_for(lambda: all(rig.robot.cia402_state(n) is State.SWITCH_ON_DISABLED
                         for n in (1, 2)), TIMEOUT, 'both drives switched off after the stop')


def test_slipping_floor_succeeds_diverging_from_kinematics(rig):
    rig.robot.set_floor_traction(0.05)
    nodes = [enable(rig, node_id) for node_id in (1, 2)]
    for node in nodes:
        send_rpdo1(node, 0x0F, 100000)    # 38.35 rad/s: 1.356 m/s by kinematics
    # The asserts read the one sample that first had the rollers up: the platform, pushed
    # only through the slipping contact, then still lags far behind them.
    samples = []

    def rollers_up() -> bool:
        samples.append(rig.robot.ground_truth())
        return samples[-1].roller_speeds[0] > 38.0
    wait_for(rollers_up, TIMEOUT, 'rollers up')
    truth = samples[-1]
    assert truth.slipping and truth.vx < 0.5 and truth.traction_margin <= 0.0


def test_stuck_ball_succeeds_holding_the_rollers_at_zero(rig):
    rig.robot.set_ball_stuck(True)
    node = enable(rig, 2)
    start = time.monotonic()
    send_rpdo1(node, 0x0F, 100000)
    msg = rig.frames.wait_for(0x182, lambda m: tpdo1(m)[0] & 0x0800, since=start,
                              what='internal limit active (bit 11)')
    assert tpdo1(msg)[1] == 0
    assert rig.robot.ground_truth().roller_speeds == (0.0, 0.0)


def test_malformed_frame_catalogue_succeeds_counted_by_reason(rig):
    enable(rig, 1)
    catalogue = frames_towards_drives(rig.robot.node_ids)
    for frame in catalogue:
        rig.master_bus().send(frame.message)
    expected: dict[str, int] = {}
    for frame in catalogue:
        expected[frame.expected.value] = expected.get(frame.expected.value, 0) + 1
    wait_for(lambda: rig.robot.rejected_frames() == expected, TIMEOUT, f'counts {expected}')
    assert rig.robot.cia402_state(1) is State.OPERATION_ENABLED


def test_malformed_frames_towards_the_master_succeed_reaching_it(rig):
    recorder = FrameRecorder(rig.channel)
    try:
        sent = rig.robot.send_malformed_frames()
        wait_for(lambda: recorder.count() >= len(sent), TIMEOUT, 'all frames received')
    finally:
        recorder.close()
    received = {(m.arbitration_id, bytes(m.data), m.is_remote_frame, m.is_error_frame)
                for _, m in recorder.frames}
    for frame in sent:
        m = frame.message
        assert (m.arbitration_id, bytes(m.data), m.is_remote_frame, m.is_error_frame) in received
    assert rig.robot.rejected_frames() == {}   # the drives' own bus does not hear them


def test_fault_injection_fails_for_unknown_drives_and_codes(rig):
    with pytest.raises(ValueError, match='no drive with node id 9'):
        rig.robot.inject_fault(9, 0x2310)
    with pytest.raises(ValueError, match='EMCY code'):
        rig.robot.inject_fault(1, 0)


def test_plant_params_file_succeeds_in_the_embedded_simulator_and_not_in_dynamics_node(ros):
    # As bringup starts them: the shared configuration (11 kg, no friction) for both nodes,
    # and the shipped plant file on the command line for both. The embedded simulator's
    # plant takes it (Table 1's 14.1 + 0.5 + 0.4 = 15 kg, b = 0.001, c = 0.04); dynamics_node
    # does not declare plant_params_file, so its model stays the configured one.
    plant_file = REPO / 'src/omniball_sim/config/plant_table1_friction.yaml'
    cli_args = ['--ros-args', '--params-file', str(shared_config_path()),
                '-p', 'can_interface:=virtual', '-p', f'plant_params_file:={plant_file}']
    driver = ros.add(DriverNode(context=ros.context, cli_args=cli_args))
    dynamics = ros.add(DynamicsNode(context=ros.context, cli_args=cli_args))
    wait_for(lambda: driver.simulator is not None, TIMEOUT, 'the embedded simulator')
    plant = driver.simulator.robot.simulator.model.parameters
    assert (plant.mass_platform, plant.mass_active_wheel, plant.mass_passive_wheels) == \
        (14.1, 0.5, 0.4)
    assert (plant.roller_viscous_friction, plant.roller_coulomb_friction) == (0.001, 0.04)
    assert driver.get_parameter('mass_platform').value == 10.1   # the node's own value
    model = dynamics._feedforward.model.parameters
    assert model.total_mass == pytest.approx(11.0)
    assert (model.roller_viscous_friction, model.roller_coulomb_friction) == (0.0, 0.0)
    assert not dynamics.has_parameter('plant_params_file')
