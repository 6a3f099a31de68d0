"""The real DriveController against the strict emulated drives of each shipped dictionary.

Each drive runs on its own EDS (generic, minimal, vendor; omniball_sim/data), the master on
the EDS it is given (the same one, or the generic dictionary where a test misconfigures it on
purpose). Hand-derived units: 4096 increments per motor turn, gear ratio 4, so one roller
radian is 16384/2π = 2607.5946 increments and 10 rad/s is 0x60FF = 26076; torques are per
mille of the drive's own 0x6076 at the motor, times the gear ratio at the roller.
"""

from __future__ import annotations

import math
import re
import struct
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import can
import canopen
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.parameter import Parameter
from reliability_cases import bound
from sensor_msgs.msg import JointState
from support import FrameRecorder, Inbox, status_values, wait_for

from omniball_common.cia402 import State
from omniball_driver.controller.drive_controller import DriveController
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.controller.status import Feedback, LinkState
from omniball_driver.drive.dictionary import drive_dictionary
from omniball_driver.drive.link import DriveNode
from omniball_driver.drive.units import DriveUnits
from omniball_driver.ros.driver_node import DriverNode
from omniball_driver.tools.compatibility_report import check_drive
from omniball_sim.firmware.eds_files import eds_path
from omniball_sim.robot.virtual_robot import VirtualRobot

UNITS = DriveUnits(encoder_increments_per_rev=4096, gear_ratio=4.0, rated_torque=0.12)
TIMEOUT = 10.0
NMT_RESET_COMMUNICATION = 0x82


class LossyBus(can.BusABC):
    """A virtual bus that loses every frame from the ids in ``deaf_to``.

    A stuck SDO server, say: what the driver on it does not hear, it must survive.
    """

    def __init__(self, channel: str, deaf_to: frozenset[int]) -> None:
        self._bus = can.Bus(interface='virtual', channel=channel)
        self._deaf_to = deaf_to
        super().__init__(channel=channel)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._bus.send(msg, timeout)

    def _recv_internal(self, timeout: float | None):
        msg = self._bus.recv(timeout)
        if msg is not None and msg.arbitration_id in self._deaf_to:
            return None, False
        return msg, False

    def shutdown(self) -> None:
        super().shutdown()
        self._bus.shutdown()


class Rig:
    """Emulated drives on their EDS, the controller on its dictionaries, a recorder."""

    def __init__(self, name: str, drives: str | tuple[str, ...], master: tuple[str, ...],
                 deaf_to: frozenset[int] = frozenset(), **settings: object) -> None:
        settings.setdefault('enable_on_start', False)
        self.channel = f'dictionaries-{name}-{uuid.uuid4().hex[:8]}'
        self.robot_bus = can.Bus(interface='virtual', channel=self.channel)
        self.robot = VirtualRobot(self.robot_bus, (1, 2), drive_eds=drives)
        self.recorder = FrameRecorder(self.channel)
        self.driver_bus = LossyBus(self.channel, deaf_to)
        self.feedback: list[Feedback] = []
        self.arrived = threading.Event()
        self.controller = DriveController(
            self.driver_bus, self._no_reopen,
            ControllerSettings(UNITS, can_channel=self.channel, drive_eds=master, **settings),
            self._on_feedback)
        self.robot.start()
        self.controller.start()

    @staticmethod
    def _no_reopen() -> can.BusABC:
        raise can.CanInitializationError('these tests keep their one bus')

    def _on_feedback(self, feedback: Feedback) -> None:
        self.feedback.append(feedback)
        self.arrived.set()

    def close(self) -> None:
        self.controller.stop()
        self.robot.stop()
        self.robot_bus.shutdown()
        self.recorder.close()

    def drive(self, index: int):
        return self.controller.status().drives[index]

    def features(self, index: int) -> dict[str, str]:
        return dict(self.drive(index).features)

    def wait(self, condition, what: str, timeout: float = TIMEOUT) -> None:
        wait_for(condition, timeout, what, self.arrived)

    def enable(self) -> None:
        self.wait(lambda: all(self.drive(i).link is LinkState.OPERATIONAL for i in (0, 1)),
                  'both drives configured')
        accepted, message = self.controller.request_enable(True)
        assert accepted, message
        self.wait(lambda: self.controller.status().enabled, 'both drives enabled')

    def run(self, speeds: tuple[float, float]) -> None:
        def reached() -> bool:
            self.controller.set_velocity_setpoints(list(speeds))
            joints = self.feedback[-1].joints if self.feedback else ()
            return len(joints) == 2 and all(
                joint is not None and abs(joint.velocity - speed) < 0.05
                for joint, speed in zip(joints, speeds))
        self.wait(reached, f'roller speeds {speeds}')

    def resets(self, node_id: int) -> list[float]:
        """Arrival times of the NMT reset communication frames sent to ``node_id``."""
        return [t for t, m in self.recorder.since(0.0) if m.arbitration_id == 0
                and bytes(m.data) == bytes([NMT_RESET_COMMUNICATION, node_id])]

    def sent(self, can_id: int) -> list[bytes]:
        return [bytes(m.data) for m in self.recorder.matching(can_id)]

    def sdo_writes(self, node_id: int, index: int, subindex: int) -> int:
        """Download requests (client command specifier 1) the master sent for one object."""
        key = bytes([index & 0xFF, index >> 8, subindex])
        return sum(1 for data in self.sent(0x600 + node_id)
                   if data[0] >> 5 == 1 and data[1:4] == key)


@pytest.fixture
def rig(request):
    made: list[Rig] = []

    def make(drives, master, **options) -> Rig:
        made.append(Rig(request.node.name[:30], drives, master, **options))
        return made[-1]
    yield make
    for r in made:
        r.close()


def shipped(name: str) -> tuple[str]:
    """Return the master's dictionary: the same shipped EDS the emulated drive runs on."""
    return (eds_path(name),)


# -- each shipped dictionary, given to the master as well ---------------------------------
def test_generic_drive_succeeds_with_every_feature(rig):
    r = rig('generic', shipped('generic'))
    r.enable()
    r.run((10.0, -10.0))
    # 10 rad/s → 26076 increments/s in RPDO1 (controlword 0x000F, int32).
    assert struct.pack('<Hi', 0x0F, 26076) in r.sent(0x201)
    features = r.features(0)
    assert features['feedforward'] == 'torque offset 0x60B2 in RPDO2 (16 bits, at the next SYNC)'
    assert features['position'] == 'position actual 0x6064 in TPDO2'
    assert features['effort'] == 'torque actual 0x6077 in TPDO2'
    assert features['master watch'] == ('heartbeat consumer 0x1016: master 0x7F, 300 ms')
    assert features['velocity mode'].startswith('cyclic synchronous velocity (9)')
    assert r.drive(0).warnings == ()
    with r.robot.locked():
        # The SYNC period 10 ms (control_rate 100 Hz) as 100 × 10⁻⁴ s in 0x60C2.
        assert r.robot.drive(1).value(0x6061) == 9
        assert (r.robot.drive(1).value(0x60C2, 1), r.robot.drive(1).value(0x60C2, 2)) == \
            (100, -4)


def test_minimal_drive_succeeds_degrading_what_it_lacks(rig):
    r = rig('minimal', shipped('minimal'))
    r.enable()
    r.run((10.0, 10.0))
    assert struct.pack('<Hi', 0x0F, 26076) in r.sent(0x201)
    features = r.features(1)
    assert features['feedforward'].startswith('unavailable (torque offset 0x60B2: no 0x60B2')
    assert features['effort'].startswith('unknown (NaN in joint_states)')
    assert features['position'] == 'position actual 0x6064 in TPDO2'
    # Life guarding: guard time = heartbeat period 100 ms, × ⌈300 / 100⌉ = 3 → 300 ms.
    assert features['master watch'] == ('life guarding 0x100C/0x100D: guard time 100 ms × '
                                        'life time factor 3')
    assert features['lost master reaction'] == "the drive's own (no 0x6007)"
    # No 0x60C2, no cyclic synchronous velocity: the drive refuses mode 9, and runs mode 3.
    assert features['velocity mode'].startswith(
        'profile velocity (3), each target a step: cyclic synchronous velocity refused'), \
        features['velocity mode']
    with r.robot.locked():
        assert r.robot.drive(2).value(0x6061) == 3
        assert r.robot.drive(2).value(0x100C) == 100
        assert r.robot.drive(2).value(0x100D) == 3
    # No feedforward frame is ever sent to it; effort is unknown, not zero (REP 103).
    r.controller.set_torque_offsets([0.1, 0.1])
    r.run((10.0, 10.0))
    assert r.sent(0x301) == [] and r.sent(0x302) == []
    assert all(math.isnan(joint.effort) for joint in r.feedback[-1].joints)
    # Warned once each, and kept in the status while it runs.
    assert any('feedforward' in warning for warning in r.drive(0).warnings)


def test_vendor_drive_succeeds_with_its_32_bit_torque_offset_and_rated_torque(rig):
    r = rig('vendor', shipped('vendor'))
    r.enable()
    r.run((5.0, 5.0))
    features = r.features(0)
    # In profile velocity each target is a step taken at once: so is its torque.
    assert features['feedforward'] == 'torque offset 0x60B2 in RPDO2 (32 bits, on reception)'
    assert features['torque unit'].startswith("150 mN·m, the drive's read-only 0x6076")
    # 0.12 N·m at the roller = 0.03 N·m at the motor = 200 ‰ of the drive's 0.150 N·m
    # (it would be 250 ‰ of the parameter's 0.12): int32 in RPDO2.
    r.controller.set_torque_offsets([0.12, 0.12])
    r.wait(lambda: struct.pack('<i', 200) in r.sent(0x301), 'RPDO2 with 200 ‰ (int32)')
    # TPDO COB-IDs keep the drive's read-only bit 30 (RTR not allowed).
    with r.robot.locked():
        assert r.robot.drive(1).value(0x1800, 1) == 0x40000181
        assert r.robot.drive(1).value(0x1801, 1) == 0x40000281


# -- the master given the wrong dictionary ------------------------------------------------
def test_drive_refusing_a_synchronous_rpdo2_succeeds_taking_it_on_reception(rig, tmp_path):
    # A drive whose RPDO2 transmission type 0x1401:02 takes 254-255 only (its EDS says so,
    # as it enforces): the feedforward goes on, asynchronous, and the driver says what that
    # costs.
    text = Path(eds_path('generic')).read_text()
    section = re.search(r'\[1401sub2\][^\[]*', text).group(0)
    eds = tmp_path / 'asynchronous_rpdo2.eds'
    eds.write_text(text.replace(section, section.rstrip() + '\nLowLimit=254\n\n'))
    r = rig(str(eds), (str(eds),))
    r.enable()
    r.run((5.0, 5.0))
    features = r.features(0)
    assert features['feedforward'] == 'torque offset 0x60B2 in RPDO2 (16 bits, on reception)'
    assert any('synchronous RPDO2 refused' in warning and '0x06090032' in warning
               for warning in r.drive(0).warnings), r.drive(0).warnings
    assert 'feedforward' in r.drive(0).degraded
    with r.robot.locked():
        assert r.robot.drive(1).value(0x1401, 2) == 255
    r.controller.set_torque_offsets([0.12, 0.12])      # 0.12 / 0.48 N·m → 250 ‰ (int16)
    r.wait(lambda: struct.pack('<h', 250) in r.sent(0x301), 'RPDO2 with 250 ‰')


def test_generic_dictionary_fails_to_map_the_vendor_32_bit_object_and_still_drives(rig):
    r = rig('vendor', ())
    r.enable()
    r.run((5.0, -5.0))
    # A 16-bit mapping of the drive's INTEGER32 0x60B2 (0x60B20010) is refused.
    feedforward = r.features(0)['feedforward']
    assert feedforward.startswith('unavailable (node 0x01: SDO write 0x1601:01 aborted: '
                                  '0x06040041'), feedforward


def test_generic_dictionary_succeeds_on_the_minimal_drive_with_life_guarding(rig):
    r = rig('minimal', ())
    r.enable()
    r.run((5.0, 5.0))
    features = r.features(0)
    assert features['master watch'].startswith('life guarding')
    assert features['effort'].startswith('unknown (NaN in joint_states)')
    assert 'unavailable' in features['feedforward']


# -- the master killed: each watch stops its drive -----------------------------------------
@pytest.mark.parametrize('name', ['generic', 'minimal'])
def test_master_silent_fails_to_keep_either_drive_running(rig, name, record_property):
    r = rig(name, shipped(name))
    r.enable()
    r.run((20.0, 20.0))
    # The master dies without a word (no NMT, no disable): its bus is gone. A killed driver
    # process is tested over socketcand (test_reliability_bus.py), which carries no remote
    # frames, so node guarding is tested here, on the virtual bus.
    silent = time.time()
    r.driver_bus.shutdown()
    # Heartbeat consumer 300 ms and RPDO deadline = master_timeout, or guard time 100 ms × life
    # time factor 3 = 300 ms; then a quick stop (0x6007, or the minimal drive's own) to
    # SWITCH ON DISABLED.
    wait_for(lambda: all(r.robot.cia402_state(n) is State.SWITCH_ON_DISABLED for n in (1, 2)),
             TIMEOUT, 'both drives stopped by their master watch')
    losses = {n: [m for m in r.recorder.matching(0x80 + n) if m.timestamp >= silent and
                  struct.unpack_from('<H', m.data)[0] in (0x8130, 0x8250)] for n in (1, 2)}
    assert all(losses.values()), losses
    if name == 'minimal':
        # Life guarding alone (no RPDO deadline, no heartbeat): EMCY 0x8130 life guard error.
        assert all(struct.unpack_from('<H', m.data)[0] == 0x8130 for m in losses[1] + losses[2])
    stop = max(min(m.timestamp for m in frames) for frames in losses.values()) - silent
    record_property(f'{name}: master silent → both drives stopping [s]', round(stop, 3))
    assert stop <= bound('life_guarding' if name == 'minimal' else 'driver_dies'), stop


# -- boot that ends -------------------------------------------------------------------------
def refusing_dictionary(tmp_path: Path) -> str:
    """Return the vendor EDS with target velocity 0x60FF typed INTEGER16.

    The drive (INTEGER32) refuses its 16-bit mapping, which motion needs.
    """
    text = Path(eds_path('vendor')).read_text()
    section = re.search(r'\[60FF\][^\[]*', text).group(0)
    text = text.replace(section, section.replace('DataType=0x0004', 'DataType=0x0003'))
    path = tmp_path / 'wrong_target_velocity.eds'
    path.write_text(text)
    return str(path)


def test_refused_required_mapping_fails_once_without_a_retry_loop(rig, tmp_path):
    r = rig('vendor', (eds_path('vendor'), refusing_dictionary(tmp_path)))
    r.wait(lambda: r.drive(1).link is LinkState.INCOMPATIBLE, 'node 2 incompatible')
    problem = r.drive(1).problem
    assert problem.startswith('node 0x02: SDO write 0x1600:02 aborted: 0x06040041'), problem
    assert 'not retried until it boots again' in problem
    accepted, message = r.controller.request_enable(True)
    assert not accepted and 'node 0x02 incompatible' in message
    # Two seconds more: the reset at connection is the only one (the old retry loop sent
    # one every 0.2 s), and the refused write went out once.
    first = r.resets(2)
    wait_for(lambda: r.recorder.since(first[0] + 2.0), TIMEOUT, 'two more seconds of bus')
    assert len(r.resets(2)) == 1 and r.sdo_writes(2, 0x1600, 2) == 1
    # Its own boot-up (power cycled) is one more attempt, with no reset of ours.
    r.robot.power_off(2)
    r.robot.power_on(2)
    r.wait(lambda: r.sdo_writes(2, 0x1600, 2) == 2 and r.drive(1).link is
           LinkState.INCOMPATIBLE, 'node 2 tried again after its boot-up')
    assert len(r.resets(2)) == 1
    # ~/reset_faults asks for one more, with one reset communication.
    accepted, message = r.controller.reset_faults()
    assert accepted and 'configuring node 0x02 again' in message
    r.wait(lambda: r.sdo_writes(2, 0x1600, 2) == 3 and r.drive(1).link is
           LinkState.INCOMPATIBLE, 'node 2 refused again after reset_faults')
    assert len(r.resets(2)) == 2


def test_silent_sdo_server_fails_with_a_growing_back_off(rig):
    # Node 2 answers NMT (its boot-up after each reset) but its SDO answers are lost.
    r = rig('generic', shipped('generic'), deaf_to=frozenset({0x582}), sdo_timeout=0.1,
            sdo_tries=1)
    r.wait(lambda: len(r.resets(2)) >= 4, 'four attempts', timeout=30.0)
    times = r.resets(2)
    gaps = [later - earlier for earlier, later in zip(times, times[1:])]
    # Back-off 0.2, 0.4, 0.8 s, each plus the failed attempt (load only lengthens them);
    # the boot-up our reset causes restarting it would keep every gap near the first.
    assert all(gap >= 0.9 * 0.2 * 2 ** n for n, gap in enumerate(gaps)), gaps
    assert r.drive(0).link is LinkState.OPERATIONAL


# -- driver_node: the degradations in /diagnostics ----------------------------------------
def test_driver_node_succeeds_showing_what_the_minimal_drives_lack(ros):
    node = DriverNode(context=ros.context, parameter_overrides=[
        Parameter('can_interface', value='virtual'), Parameter('drive_eds', value=['minimal'])])
    ros.add(node)
    probe = ros.node('dictionary_probe')
    diagnostics = Inbox(probe, DiagnosticArray, '/diagnostics', 50)
    joint_states = Inbox(probe, JointState, 'joint_states', 50)
    try:
        def degraded(messages) -> bool:
            values = status_values(messages, 'roller_2_joint drive')
            return values.get('CiA 402 state') == 'OPERATION ENABLED'
        diagnostics.wait_for(degraded, TIMEOUT, 'node 0x02 enabled, in /diagnostics')
        values = status_values(diagnostics.messages, 'roller_2_joint drive')
        # Running, but told: WARN while degraded, each feature with what replaces it.
        assert values['_level'] == DiagnosticStatus.WARN, values
        assert values['_message'] == \
            'operation enabled; degraded: velocity mode, feedforward, effort', values
        assert values['feedforward'].startswith('unavailable (torque offset 0x60B2'), values
        assert values['effort'].startswith('unknown (NaN in joint_states)'), values
        assert values['master watch'].startswith('life guarding'), values
        joint_states.wait_for(lambda m: bool(m) and len(m[-1].effort) == 2, TIMEOUT,
                              'joint_states')
        assert all(math.isnan(effort) for effort in joint_states.last().effort)
    finally:
        node.stop_safely()


# -- check_drives ---------------------------------------------------------------------------
def check_drives(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'omniball_driver.tools.check_drives', *args],
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize('name, expected', [
    ('generic', ['feedforward: torque offset 0x60B2 in RPDO2 (16 bits, at the next SYNC)',
                 'master watch: heartbeat consumer 0x1016: master 0x7F, 300 ms']),
    ('minimal', ['feedforward: unavailable (torque offset 0x60B2: no 0x60B2 in the dictionary)',
                 'master watch: life guarding 0x100C/0x100D: guard time 100 ms × life time '
                 'factor 3',
                 '0x6077 torque actual: not in the dictionary; drive: absent → effort is NaN']),
    ('vendor', ['feedforward: torque offset 0x60B2 in RPDO2 (32 bits, on reception)',
                "torque unit: 150 mN·m, the drive's read-only 0x6076"]),
])
def test_check_drives_succeeds_on_each_shipped_drive(name, expected):
    result = check_drives('--sim', name, '--eds', name)
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.count('verdict: can be driven') == 2, result.stdout
    assert '2 of 2 drives can be driven' in result.stdout
    for line in expected:
        assert line in result.stdout, (line, result.stdout)
    offline = check_drives('--offline', '--eds', name)
    assert offline.returncode == 0 and 'identity' not in offline.stdout, offline.stdout


def test_check_drives_fails_naming_what_the_drive_refuses(tmp_path):
    # The generic dictionary on the vendor drive: its 16-bit mapping of 0x60B2 is refused,
    # which costs the feedforward only.
    wrong_length = check_drives('--sim', 'vendor')
    assert wrong_length.returncode == 0, wrong_length.stdout
    assert '0x60B2 torque offset: in the dictionary (16 bits); drive: 32 bits on the drive, ' \
           '16 in the dictionary' in wrong_length.stdout
    assert 'feedforward: unavailable (node 0x01: SDO write 0x1601:01 aborted: 0x06040041' in \
        wrong_length.stdout
    # A target velocity typed INTEGER16: not the driver's type, and the drive answers 4 bytes,
    # so it cannot be driven on that dictionary (it would refuse the 16-bit mapping), and the
    # exit says so.
    refused = check_drives('--sim', 'vendor', '--eds', 'vendor', refusing_dictionary(tmp_path))
    assert refused.returncode == 1, refused.stdout
    assert 'CANNOT BE DRIVEN: 0x60FF target velocity: data type INTEGER16; the driver needs ' \
        'INTEGER32; 0x60FF target velocity: 32 bits on the drive, 16 in the dictionary\n' \
        in refused.stdout
    assert '1 of 2 drives can be driven' in refused.stdout
    missing = check_drives('--offline', '--eds', str(tmp_path / 'absent.eds'))
    assert missing.returncode == 2 and 'no such file' in missing.stderr


def test_check_drive_succeeds_leaving_the_drive_disabled():
    # The same check in process, against drives a recorder watches: nothing is enabled.
    channel = f'check-{uuid.uuid4().hex[:8]}'
    robot_bus = can.Bus(interface='virtual', channel=channel)
    robot = VirtualRobot(robot_bus, (1, 2), drive_eds='minimal')
    recorder = FrameRecorder(channel)
    robot.start()
    network = canopen.Network(can.Bus(interface='virtual', channel=channel))
    network.connect()
    try:
        node = DriveNode(1, drive_dictionary(eds_path('minimal'), 1))
        network.add_node(node)
        node.sdo.RESPONSE_TIMEOUT = 5.0
        report = check_drive(node, 'minimal',
                             ControllerSettings(UNITS).link_settings().configuration)
        assert report.drivable, report.problems
        assert report.identity['device type'] == '0x00020192'
        assert robot.cia402_state(1) is State.SWITCH_ON_DISABLED
        # No RPDO ever went out, and the check reset the drive's communication at the end.
        recorder.wait_for(0x000, lambda m: bytes(m.data) == b'\x82\x01', timeout=TIMEOUT,
                          what='reset communication of node 1')
        assert recorder.matching(0x201) == []
    finally:
        network.disconnect()
        robot.stop()
        robot_bus.shutdown()
        recorder.close()
