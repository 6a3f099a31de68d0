"""Reliability of the CAN side.

The driver stalled or killed, the bus failing (error frames, bus-off, the interface vanishing),
SDO timeouts at boot, malformed frames.

Where a process must die or an interface must vanish, the emulated drives run in this test
process on a virtual channel served by a socketcand on loopback (reliability_support), and
driver_node opens it as it opens any bus (``can_interface: socketcand``, python-can's own
client). Elsewhere driver_node runs its embedded simulator. Hand numbers: 14 rad/s at the
roller is 14 × 2607.59 = 36 506 increments/s; the quick-stop ramp 0x6085 = 200 000
increments/s² at the motor is 76.7 rad/s² at the roller, so 14 rad/s stop in 0.18 s, where
coasting on rolling resistance alone (C_rr g = 0.196 m/s²) would take about 2.5 s per
0.5 m/s.
"""

from __future__ import annotations

import os
import signal
import time

import can
import pytest
from reliability_cases import bound
from reliability_support import (LENIENT_WATCH, UDP_ONLY, Probe, SocketcandServer, Stream,
                                 Suite, at_rest, overrides, target_velocities, unique_channel)
from support import FrameRecorder, start_executable, stop_process, wait_for

from omniball_common.cia402 import State
from omniball_common.ros import diagnostics
from omniball_driver.ros.driver_node import DriverNode
from omniball_sim.robot.malformed_frames import frames_towards_drives, frames_towards_master
from omniball_sim.robot.virtual_robot import VirtualRobot

SPEED = 14.0                      # rad/s at each roller (0.5 m/s straight ahead)
GEAR = 4.0
#: The EMCY codes of a drive that lost its master: heartbeat (0x1016), RPDO deadline.
MASTER_LOSS = {0x8130, 0x8250}
#: From the drives stopping to rest: the quick-stop ramp takes 14 rad/s to rest in 0.18 s.
QUICK_STOP_RAMP = 0.3
# The drives' frames reach the driver through socketcand served by this test process, whose
# relay can lag by a few hundred ms when the machine is loaded (the full suite on 2 cores);
# the default heartbeat_timeout of 0.35 s would then, rightly, find a drive lost. These
# tests are about the bus and the drives noticing a lost master, so the master is lenient.
# The drives keep the default master_timeout (0x1016 = 300 ms, and the RPDO deadline
# 0x1400:05 the driver sets to it) where a test checks its bound.
SOCKETCAND_DRIVER = {'can_interface': 'socketcand', 'can_channel': 'can0',
                     'fallback_to_sim': False, 'heartbeat_timeout': 1.0}


class Drives:
    """Emulated drives on a fresh virtual channel, served by socketcand.

    And a recorder of every frame on that channel.
    """

    def __init__(self, name: str, powered_off: tuple[int, ...] = ()) -> None:
        self.channel = unique_channel(name)
        self.bus = can.Bus(interface='virtual', channel=self.channel, receive_own_messages=False)
        self.robot = VirtualRobot(self.bus, (1, 2))
        self.robot.start()
        for node_id in powered_off:
            self.robot.power_off(node_id)
        self.wire = FrameRecorder(self.channel)
        self.server = SocketcandServer(self.channel)

    def states(self) -> list[State]:
        return [self.robot.cia402_state(n) for n in (1, 2)]

    def roller_speeds(self) -> list[float]:
        """Ground truth: the simulated motors' speeds at the roller [rad/s]."""
        with self.robot.locked():
            return [self.robot.simulator.motor_state(axis).velocity / GEAR for axis in (0, 1)]

    def close(self) -> None:
        self.server.close()
        self.wire.close()
        self.robot.stop()
        self.bus.shutdown()


@pytest.fixture
def drives(request):
    made: list[Drives] = []

    def make(**options) -> Drives:
        made.append(Drives(request.node.name[:24], **options))
        return made[-1]
    yield make
    for each in made:
        each.close()


def seconds_since(start: float, condition, timeout: float, what: str) -> float:
    """Poll ``condition`` (state of the emulated drives, changing on their threads).

    The time from ``start`` (the fault) until it held.
    """
    wait_for(condition, timeout, what)
    return time.monotonic() - start


def stopped_by_themselves(d: Drives, since: float) -> float:
    """Seconds from ``since`` until both drives had stopped for a lost master.

    Waits for them to leave OPERATION ENABLED, then takes the send stamp of each one's first
    EMCY 0x8130 / 0x8250, sent as it quick-stops (the test thread may see the state late).
    """
    wait_for(lambda: State.OPERATION_ENABLED not in d.states(), 5.0,
             'both drives leaving OPERATION ENABLED')

    def firsts() -> list[float]:
        return [min((t for t, m in d.wire.sent(0x80 + n, since)
                     if int.from_bytes(bytes(m.data[:2]), 'little') in MASTER_LOSS),
                    default=None) for n in (1, 2)]
    wait_for(lambda: None not in firsts(), 5.0, 'both drives\' master-loss EMCY recorded')
    return max(firsts()) - since


def wait_turning(speeds, probe: Probe, speed: float = SPEED) -> None:
    """Wait until ``speeds()`` (ground truth at the rollers) reach ``speed``.

    A Stream keeps the setpoints coming meanwhile.
    """
    wait_for(lambda: all(abs(s - speed) < 0.2 for s in speeds()), 10.0,
             f'rollers at {speed} rad/s', probe.joint_states.arrived)


def suite_speeds(suite: Suite):
    def speeds() -> list[float]:
        with suite.robot.locked():
            return [suite.robot.simulator.motor_state(a).velocity / GEAR for a in (0, 1)]
    return speeds


def emcy_codes(wire: FrameRecorder, node_id: int, since: float) -> set[int]:
    return {int.from_bytes(bytes(m.data[:2]), 'little')
            for m in wire.matching(0x80 + node_id, since)}


def longest_silences(server: SocketcandServer, since: float, count: int = 3
                     ) -> list[tuple[float, float]]:
    """Return the longest gaps between frames the relay received from the master after ``since``.

    As (start, length) in seconds.
    """
    times = server.arrival_times(since)
    gaps = sorted(((later - earlier, earlier - since)
                   for earlier, later in zip(times, times[1:])), reverse=True)[:count]
    return [(round(start, 3), round(length, 3)) for length, start in gaps]


# -- the driver stalls, then dies ---------------------------------------------------------------
def test_driver_stalled_or_killed_fails_to_keep_the_drives_running(ros, drives, record_property):
    d = drives()
    env = ros.env() | {'CAN_CONFIG': d.server.can_config()} | UDP_ONLY
    args = ['--ros-args']
    for name, value in SOCKETCAND_DRIVER.items():
        args += ['-p', f'{name}:={str(value).lower()}']
    process = start_executable('driver_node', args, env)
    outputs = []

    def enabled_by(driver) -> bool:
        assert driver.poll() is None, 'driver_node ended'
        return d.states() == [State.OPERATION_ENABLED] * 2
    probe = Probe(ros)
    try:
        ros.wait_for_subscribers(probe.setpoint_publisher)
        wait_for(lambda: enabled_by(process), 20.0, 'the driver process enabling the drives')
        with Stream(lambda: probe.setpoint(SPEED, SPEED)):
            wait_turning(d.roller_speeds, probe)
            # A stall of the driver's process while the drives run on (SIGSTOP) is a lost
            # master for them: each quick-stops by itself (0x1016 and 0x1400:05 300 ms).
            stalled = time.monotonic()
            os.kill(process.pid, signal.SIGSTOP)
            try:
                stop = stopped_by_themselves(d, stalled)
                wait_for(lambda: at_rest(d.roller_speeds()), 5.0, 'rollers at rest')
            finally:
                os.kill(process.pid, signal.SIGCONT)
            assert stop <= bound('driver_dies'), stop
            record_property('stalled driver: drives stopping [s]', round(stop, 3))
            # Back, the driver hears of it, stops, says why, and waits for reset and enable.
            status = probe.wait_status(
                'CAN bus', lambda v: 'EMCY' in v.get('stop reason', '')
                and v['enabled'] == 'False', 'the stop reason in /diagnostics')
            assert status['enable requested'] == 'False', status
            # The answer names the latched fault, not the error reset the drive sent after.
            response = probe.enable()
            assert not response.success and 'not reset (call reset_faults)' in response.message
            assert 'EMCY 0x8130' in response.message or 'EMCY 0x8250' in response.message
            assert 'EMCY 0x0000' not in response.message, response.message
            assert probe.reset_faults().success
            assert probe.enable().success
            wait_turning(d.roller_speeds, probe)

            # Killed: nothing said goodbye; the drives stop by themselves again.
            killed = time.monotonic()
            process.kill()
            rest = seconds_since(killed, lambda: at_rest(d.roller_speeds()), 5.0,
                                 'rollers at rest')
            stop = stopped_by_themselves(d, killed)
            outputs.append(process.communicate(timeout=10.0)[0])
            assert stop <= bound('driver_dies'), stop
            assert rest <= bound('driver_dies') + QUICK_STOP_RAMP, rest
            record_property('killed driver: drives stopping [s]', round(stop, 3))
            record_property('killed driver: rollers at rest [s]', round(rest, 3))
            wait_for(lambda: d.states() == [State.SWITCH_ON_DISABLED] * 2, 5.0,
                     'both drives disabled')

            # Recovery: a new driver process configures and enables them again.
            restarted = time.monotonic()
            process = start_executable('driver_node', args, env)
            try:
                wait_for(lambda: enabled_by(process), 20.0,
                         'the new driver process enabling the drives')
            except AssertionError as failure:
                # Silent master or slow relay? The driver's own SYNC timing tells them apart.
                raise AssertionError(
                    f'{failure}; longest silences of the master at the relay since the restart '
                    f'[s after it]: {longest_silences(d.server, restarted)}; bus status '
                    f'{probe.status("CAN bus")}') from failure
            # It reset both drives' communication first (what the killed one set up).
            resets = {bytes(m.data) for _, m in d.server.sent_by_master(0x000, restarted)}
            assert {b'\x82\x01', b'\x82\x02'} <= resets, resets
            try:
                try:
                    wait_turning(d.roller_speeds, probe)
                except AssertionError:
                    # A fresh process can be descheduled longer than master_timeout (seen:
                    # 0.33 s after it enabled, on a busy machine); the drives then stop, as
                    # they must, and the recovery is the documented one.
                    stop_reason = probe.status('CAN bus').get('stop reason', '')
                    if not any(f'EMCY 0x{code:04X}' in stop_reason for code in MASTER_LOSS):
                        raise
                    record_property('restarted driver: stalled, recovered by reset', True)
                    assert probe.reset_faults().success and probe.enable().success
                    wait_turning(d.roller_speeds, probe)
            except AssertionError as failure:
                # What the new driver sent and said: setpoints not heard, or not passed on?
                sent = target_velocities(d.wire, 1, restarted)
                raise AssertionError(
                    f'{failure}; RPDO1 target velocities since the restart: {sent[:5]} … '
                    f'{sent[-5:]} ({len(sent)}); bus status {probe.status("CAN bus")}; '
                    f'joint_states received {len(probe.joint_states.since(restarted))}'
                ) from failure
    finally:
        outputs.append(stop_process(process))
        print(outputs[-1])                     # shown by pytest if the test failed
    assert process.returncode == 0, outputs[-1]
    # The stopped driver, back, said why it stopped the drives (its log until the kill) ...
    assert 'stopping the drives: node 0x01: EMCY 0x8' in outputs[0], outputs[0]
    # ... and that it had been stalled longer than the drives wait for its heartbeat.
    assert 'control loop did not run for' in outputs[0], outputs[0]


def test_driver_stalled_while_starting_fails_to_hold_the_drives_off(ros, drives):
    # What a restarted driver can meet on a loaded machine: stalled once the drives are
    # configured and watching it, before it has enabled any.
    d = drives()
    env = ros.env() | {'CAN_CONFIG': d.server.can_config()}
    args = ['--ros-args']
    for name, value in (SOCKETCAND_DRIVER | {'enable_on_start': False}).items():
        args += ['-p', f'{name}:={str(value).lower()}']
    process = start_executable('driver_node', args, env)
    probe = Probe(ros)
    try:
        ros.wait_for_subscribers(probe.setpoint_publisher)
        wait_for(lambda: all(d.robot.nmt_state(n) == 'OPERATIONAL' for n in (1, 2)), 20.0,
                 'both drives configured and started')
        # Watching once they have heard the master's heartbeat and an RPDO since.
        started = time.monotonic()
        wait_for(lambda: d.wire.matching(0x77F, started) and d.wire.matching(0x202, started),
                 5.0, 'master heartbeat and RPDO1 to node 2 after the start')
        stalled = time.monotonic()
        os.kill(process.pid, signal.SIGSTOP)
        try:
            # Their watchdogs fire (0x1016 and the RPDO deadline 300 ms), stopping nothing.
            wait_for(lambda: all(MASTER_LOSS & emcy_codes(d.wire, n, stalled)
                                 for n in (1, 2)), 5.0, 'both drives reporting the master lost')
        finally:
            os.kill(process.pid, signal.SIGCONT)
        wait_for(lambda: all(0x0000 in emcy_codes(d.wire, n, stalled) for n in (1, 2)), 5.0,
                 'both drives hearing the master again (EMCY error reset)')
        assert d.states() == [State.SWITCH_ON_DISABLED] * 2
        # Nothing to acknowledge: enabled at the first request, and they turn.
        response = probe.enable()
        assert response.success, response.message
        with Stream(lambda: probe.setpoint(SPEED, SPEED)):
            wait_turning(d.roller_speeds, probe)
    finally:
        output = stop_process(process)
        print(output)                          # shown by pytest if the test failed
    assert 'before any drive was enabled: nothing stopped' in output, output
    assert 'stopping the drives' not in output, output


# -- bus errors -----------------------------------------------------------------------------------
def test_bus_errors_fail_to_move_the_robot_and_bus_off_recovers(ros, capfd, record_property):
    suite = Suite(ros, driver={}, truth=False)
    probe = suite.wait_ready()
    speeds = suite_speeds(suite)
    with Stream(lambda: probe.setpoint(SPEED, SPEED)):
        wait_turning(speeds, probe)
        # An error frame that is not bus-off (controller problems, 0x04): counted, WARN.
        suite.robot.send_frames([can.Message(is_error_frame=True, arbitration_id=0x04)])
        probe.wait_status('CAN bus', lambda v: v.get('error frames') == '1'
                          and v['_level'] == diagnostics.WARN, 'one error frame counted')
        assert suite.driver.controller.status().enabled
        wait_turning(speeds, probe)
        # Bus-off (SocketCAN's error class CAN_ERR_BUSOFF 0x40): stop, reopen, re-configure.
        failed = time.monotonic()
        suite.robot.send_frames([can.Message(is_error_frame=True, arbitration_id=0x40)])
        rest = seconds_since(failed, lambda: at_rest(speeds()), 5.0, 'rollers at rest')
        assert rest <= bound('bus_failure'), rest
        record_property('bus-off: rollers at rest [s]', round(rest, 3))
        status = probe.wait_status('CAN bus', lambda v: v.get('reconnects') == '1',
                                   'the reconnect in /diagnostics')
        assert status['last bus error'] == 'bus-off (error frame)'
        assert status['stop reason'] == 'CAN bus failed: bus-off (error frame)'
        controller = suite.driver.controller
        wait_for(lambda: all(d.configurations == 2 for d in controller.status().drives), 10.0,
                 'both drives configured again')
        assert suite.drive_states() == ['SWITCH ON DISABLED'] * 2   # and they stay disabled
        assert probe.enable().success
        wait_turning(speeds, probe)
    logs = capfd.readouterr().err
    assert 'stopping the drives: CAN bus failed: bus-off (error frame)' in logs
    assert 'CAN bus reopened (reconnect 1)' in logs


def test_interface_vanishing_fails_to_move_the_robot_and_recovers(ros, drives, monkeypatch,
                                                                  record_property):
    d = drives()
    monkeypatch.setenv('CAN_CONFIG', d.server.can_config())
    node = ros.add(DriverNode(context=ros.context,
                              parameter_overrides=overrides(SOCKETCAND_DRIVER)))
    try:
        probe = Probe(ros)
        ros.wait_for_subscribers(probe.setpoint_publisher)
        wait_for(lambda: node.controller.status().enabled, 10.0, 'drives enabled')
        with Stream(lambda: probe.setpoint(SPEED, SPEED)):
            wait_turning(d.roller_speeds, probe)
            connections = d.server.connections
            gone = time.monotonic()
            d.server.vanish()
            stop = stopped_by_themselves(d, gone)
            assert stop <= bound('bus_failure'), stop
            record_property('interface gone: drives stopping [s]', round(stop, 3))
            status = probe.wait_status('CAN bus', lambda v: v.get('_level') == diagnostics.ERROR
                                       and 'could not open bus' in v.get('_message', ''),
                                       'bus ERROR with the reason')
            assert status['_message'].startswith('disconnected: cannot open socketcand can0')
            # Reopening is retried with back-off (0.2 s, doubling): each gap between the
            # attempts at least its delay. A late relay cannot shorten a gap: an attempt
            # waits for the greeting the relay sends after recording its arrival (0.9: the
            # rounding of the waits). At most the delay twice over + 1 s (load: + 0.03 s).
            wait_for(lambda: d.server.connections >= connections + 4, 15.0,
                     'four reopen attempts')
            times = d.server.connection_times[connections:connections + 4]
            gaps = [b - a for a, b in zip(times, times[1:])]
            delays = [0.2 * 2 ** n for n in range(3)]
            assert all(0.9 * delay <= gap < 2 * delay + 1.0
                       for gap, delay in zip(gaps, delays)), gaps
            assert times[0] > gone
            record_property('interface gone: reopen gaps [s]', [round(g, 3) for g in gaps])
            d.server.restore()
            wait_for(lambda: node.controller.status().bus.reconnects == 1, 10.0, 'reconnected')
            wait_for(lambda: all(s.configurations == 2
                                 for s in node.controller.status().drives), 10.0,
                     'both drives configured again')
            assert not node.controller.status().enable_requested
            assert d.states() == [State.SWITCH_ON_DISABLED] * 2
            assert probe.enable().success
            wait_turning(d.roller_speeds, probe)
    finally:
        node.stop_safely()


# -- SDO timeouts at boot -------------------------------------------------------------------------
def test_sdo_timeout_at_boot_fails_naming_node_and_object_then_recovers(ros, drives, monkeypatch,
                                                                        record_property):
    d = drives(powered_off=(2,))
    monkeypatch.setenv('CAN_CONFIG', d.server.can_config())
    node = ros.add(DriverNode(context=ros.context,
                              parameter_overrides=overrides(SOCKETCAND_DRIVER | LENIENT_WATCH)))
    try:
        probe = Probe(ros)
        ros.wait_for_subscribers(probe.setpoint_publisher)
        problem = 'node 0x02: SDO read 0x1000:00 timed out after 3 tries'
        status = probe.wait_status('roller_2_joint drive', lambda v: problem in v.get(
            '_message', ''), 'roller_2 ERROR naming node and object')
        assert status['_level'] == diagnostics.ERROR
        probe.wait_status('roller_1_joint drive', lambda v: v.get('link') == 'operational',
                          'roller_1 configured meanwhile')
        response = probe.enable()
        assert not response.success and problem in response.message
        # Bounded retries: each attempt is 3 upload requests of 0x1000:00 (40 00 10 00) and
        # an abort 0x05040000 (SDO protocol timed out), to 0x602; attempts follow with
        # growing delays (0.2 s, doubling) while the node stays up. The next attempt begins
        # with a reset communication of node 2 (then waits for its boot-up): from each abort
        # to that reset, as the relay got them, at least half the delay. The relay reading
        # an abort late shortens a pause (by up to 0.1, 0.2, 0.4 s allowed); a back-off
        # that does not grow fails the last.
        wait_for(lambda: len(attempts(d.server)) >= 4, 15.0, 'four configuration attempts')
        for attempt in attempts(d.server)[:4]:
            frames = [bytes(m.data) for _, m in attempt]
            assert [f[:4] for f in frames[:-1]] == [b'\x40\x00\x10\x00'] * 3, frames
            assert frames[-1][0] == 0x80 and frames[-1][4:] == (0x05040000).to_bytes(4, 'little')
        aborts = [attempt[-1][0] for attempt in attempts(d.server)[:3]]
        resets = [t for t, m in d.server.sent_by_master(0x000) if bytes(m.data) == b'\x82\x02']
        pauses = [min(t for t in resets if t > abort) - abort for abort in aborts]
        delays = [0.2 * 2 ** n for n in range(3)]
        assert all(pause >= 0.5 * delay for pause, delay in zip(pauses, delays)), pauses
        record_property('SDO timeout: abort to next attempt [s]', [round(p, 3) for p in pauses])
        d.robot.power_on(2)
        wait_for(lambda: node.controller.status().enabled, 10.0, 'both enabled once node 2 is up')
        with Stream(lambda: probe.setpoint(SPEED, SPEED)):
            wait_turning(d.roller_speeds, probe)
    finally:
        node.stop_safely()


def attempts(server: SocketcandServer) -> list[list[tuple[float, can.Message]]]:
    """Return the driver's SDO frames to node 2, one list per attempt (each ends in an abort)."""
    groups: list[list] = [[]]
    for arrival, msg in server.sent_by_master(0x602):
        groups[-1].append((arrival, msg))
        if msg.data[0] == 0x80:
            groups.append([])
    return groups[:-1]


# -- malformed frames -----------------------------------------------------------------------------
def test_malformed_frames_fail_to_disturb_and_are_counted(ros):
    suite = Suite(ros, driver=LENIENT_WATCH, truth=False)
    probe = suite.wait_ready()
    with Stream(lambda: probe.setpoint(SPEED, SPEED)):
        wait_turning(suite_speeds(suite), probe)
        malformed_frames_at_a_running_robot(suite, probe)


def malformed_frames_at_a_running_robot(suite: Suite, probe: Probe) -> None:
    robot = suite.robot
    # Before: frames meant for no drive yet, e.g. the master heartbeat sent before the
    # drives were told to watch it.
    before = robot.rejected_frames()
    sent = frames_towards_master(robot.node_ids)
    robot.send_frames(frame.message for frame in sent)
    garbage = can.Bus(interface='virtual', channel=suite.driver.simulator.channel,
                      receive_own_messages=False)
    try:
        towards_drives = frames_towards_drives(robot.node_ids)
        for frame in towards_drives:
            garbage.send(frame.message)
    finally:
        garbage.shutdown()
    # The master's count: what the drives send wrongly by reason, and every frame meant for
    # the drives as an id it does not expect (remote requests for its TPDOs as remote).
    expected = {'frames ignored: wrong length': '12', 'frames ignored: remote frame': '4',
                'frames ignored: unknown id': '13', 'frames ignored: extended id': '2'}
    status = probe.wait_status('CAN bus', lambda v: all(v.get(k) == n
                                                        for k, n in expected.items())
                               and v.get('error frames') == '1', f'counts {expected}')
    assert status['_level'] == diagnostics.WARN
    assert status['_message'] == '31 frames ignored, 1 error frames'
    # The drives' count: each catalogue entry once more, by the reason it names.
    wanted = dict(before)
    for frame in towards_drives:
        wanted[frame.expected.value] = wanted.get(frame.expected.value, 0) + 1
    wait_for(lambda: robot.rejected_frames() == wanted, 5.0,
             f"drive counts {wanted}, have {robot.rejected_frames()}")
    # Still running, and new setpoints reach both drives intact: 8 rad/s → round(8 ×
    # 2607.59) = 20861 increments/s, 0.12 N·m → 1000 × 0.12 / 0.48 = 250 ‰ (RPDO1, RPDO2).
    wait_turning(suite_speeds(suite), probe)

    def taken() -> bool:
        probe.setpoint(8.0, 8.0)
        probe.torque(0.12, 0.12)
        with robot.locked():
            return all(robot.drive(n).value(0x60FF) == 20861 and
                       robot.drive(n).value(0x60B2) == 250 for n in (1, 2))
    wait_for(taken, 5.0, 'new setpoints and torques at both drives', probe.joint_states.arrived)
    assert robot.rejected_frames() == wanted            # nothing malformed from the master
    controller = suite.driver.controller.status()
    assert controller.enabled and controller.stop_reason is None
    assert all(drive.last_emcy == 'none' for drive in controller.drives)


# -- an interface without the settings it needs ---------------------------------------------------
def test_bus_without_its_settings_fails_to_open_and_the_node_stays_up(ros, monkeypatch):
    # socketcand needs a host and port (python-can's CAN_CONFIG); without them it raises
    # TypeError, which must be a reason to report, not a crash of the node.
    monkeypatch.delenv('CAN_CONFIG', raising=False)
    node = ros.add(DriverNode(context=ros.context,
                              parameter_overrides=overrides(SOCKETCAND_DRIVER)))
    try:
        probe = Probe(ros)
        status = probe.wait_status('CAN bus', lambda v: v.get('_level') == diagnostics.ERROR,
                                   'bus ERROR with the reason')
        assert status['_message'].startswith('disconnected: cannot open socketcand can0')
        assert "missing 2 required positional arguments: 'host' and 'port'" in \
            status['_message']
        assert node.simulator is None
    finally:
        node.stop_safely()
