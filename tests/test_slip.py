"""Slip measured over real DDS: the simulator's IMU against the rollers in dynamics_node.

The suite (cmd_vel_node, driver_node on its embedded simulator, dynamics_node with
``use_imu``) runs in the test's context; driver_node's embedded simulator publishes the
robot's IMU, as it does for a user who launches it. Figures of issue 22, each with the
reliability table's scheduling margin (0.5 s):

- blocked by an obstacle while the rollers push at 0.5 m/s for 3 s: slip reported within
  0.3 s + margin; the odometry advances ≤ 10 % of the rollers' 1.5 m during the block;
- on a low-friction patch (μ_T = 0.05: grip 0.05 × 0.5 × 11 kg × g = 2.70 N) the 2 m/s²
  of the default limit needs 22 N: the ball slips, and it is reported;
- no false slip with the default noise, a bias and a fixed seed, on a flat floor and on a
  10° slope;
- bad IMU input (non-finite, stamps going back, a frozen sensor, a silent one) is counted,
  refused, never reported as slip, and slip is then "cannot be measured".

Hand numbers: 0.5 m/s ahead is w1 = w2 = 0.5 / (√2 R) = 14.1421 rad/s (R = 25 mm); a
roller pair turned by (Δφ, Δφ) moves the platform (√2/2) R (Δφ + Δφ) ahead.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Log
from rclpy.parameter import Parameter
from rclpy.time import Time
from reliability_support import LENIENT_WATCH, TIMEOUT, Stream, Suite
from sensor_msgs.msg import Imu, JointState
from support import ROSOUT_QOS, Inbox, stamp_seconds, status_values, wait_for
from test_new_user_driver import load_launch, run_launch

from omniball_common.ros import diagnostics
from omniball_driver.bus.embedded_simulator import EmbeddedSimulator
from omniball_driver.ros import driver_node
from omniball_driver.ros.driver_node import DriverNode
from omniball_dynamics.ros.dynamics_node import DynamicsNode
from omniball_sim.physics.floor_features import FloorLayout
from omniball_sim.ros.sim_node import SimNode

G = 9.80665
R = 0.025
K = math.sqrt(2.0) / 2.0 * R
CRUISE = 0.5 / (math.sqrt(2.0) * R)      # 14.1421 rad/s
JOINTS = ['roller_1_joint', 'roller_2_joint']
#: The reliability table's scheduling margin [s].
MARGIN = 0.5
#: slip reported within this of the block (issue 22), plus MARGIN.
DETECTION_BOUND = 0.3
SLIP_WARN = 'slip: the ball slips at'
NODE = 'dynamics_node'


def traction(messages: list) -> dict:
    return status_values(messages, ': traction')


def warnings(logs: Inbox, text: str) -> list[Log]:
    return [m for m in list(logs.messages)
            if m.name == NODE and m.level == Log.WARN and text in m.msg]


def log_time(line: Log) -> float:
    return line.stamp.sec + 1e-9 * line.stamp.nanosec


class SlipSuite:
    """The suite with use_imu, the driver's simulated IMU seeded with ``seed``."""

    def __init__(self, ros, driver: dict | None = None, dynamics: dict | None = None,
                 cmd_vel: dict | None = None, seed: int = 0) -> None:
        self.suite = Suite(ros, driver={**LENIENT_WATCH, 'imu_seed': seed, **(driver or {})},
                           cmd_vel=cmd_vel or {},
                           dynamics={'use_imu': True, **(dynamics or {})})
        self.probe = self.suite.wait_ready()
        self.logs = Inbox(self.probe.node, Log, '/rosout', ROSOUT_QOS)
        self.imu_inbox = Inbox(self.probe.node, Imu, 'imu', 50)
        ros.wait_for_delivery('/imu')
        self.measuring()
        # At rest for 2 s, as a robot stands after start: the detector learns the
        # accelerometer's bias (σ_b ≈ √(3 σ_r² / (100 Hz T³)) = 1.2e-3 m/s² after T = 2 s,
        # from 0.2 m/s² at start), so a later slip dead-reckons on a known bias.
        inbox, count = self.probe.joint_states, len(self.probe.joint_states)
        inbox.wait_for(lambda m: len(m) >= count + 200, TIMEOUT, '2 s of joint_states at rest')

    def measuring(self) -> dict:
        return self.probe.wait_status(': traction', lambda v: v.get('slipping') == 'false',
                                      'slip measured (imu and rollers fused)')

    def status_after(self, since: float, what: str) -> dict:
        """Return the traction status of the messages that arrived after ``since`` (monotonic)."""
        return traction_after(self.probe.diagnostics, since, what)


def arrived_after(inbox: Inbox, since: float) -> list:
    """Inside an Inbox.wait_for condition (which holds the inbox's lock)."""
    return [m for m, t in zip(inbox.messages, inbox.times) if t >= since]


def traction_after(inbox: Inbox, since: float, what: str) -> dict:
    inbox.wait_for(lambda m: bool(traction(arrived_after(inbox, since))), TIMEOUT, what)
    return traction(inbox.since(since))


def truth_x(probe) -> list[tuple[float, float, float]]:
    """(stamp, x, vx) of every ground truth so far."""
    return [(stamp_seconds(m), m.pose.pose.position.x, m.twist.twist.linear.x)
            for m in list(probe.truth.messages)]


# -- the figures on the simulator -------------------------------------------------------------
def test_obstacle_succeeds_being_reported_as_slip_and_odometry_fails_to_run_away(
        ros, record_property):
    rig = SlipSuite(ros)
    probe = rig.probe
    # A wall 0.4 m ahead holding the platform 3 s, then giving way.
    rig.suite.robot.set_floor(FloorLayout(obstacle_x=0.4, obstacle_hold_time=3.0))
    with Stream(lambda: probe.twist(0.5)):
        probe.truth.wait_for(lambda m: any(x >= 0.4 for _, x, _ in truth_x(probe)), TIMEOUT,
                             'the platform at the wall')
        held = [t for t, x, _ in truth_x(probe) if x >= 0.4][0]
        logs = rig.logs
        logs.wait_for(lambda m: bool(warnings(logs, SLIP_WARN)), TIMEOUT, 'slip WARN')
        reported = log_time(warnings(logs, SLIP_WARN)[0])
        status = probe.wait_status(': traction', lambda v: v.get('slipping') == 'true',
                                   'traction status: slipping')
        assert status['_level'] == diagnostics.WARN
        assert status['_message'].startswith('slip: the ball slips at')
        # The wall gives way after 3 s; the platform rolls on, and grip is back.
        probe.truth.wait_for(lambda m: any(t > held + 3.0 and vx > 0.3
                                           for t, _, vx in truth_x(probe)),
                             TIMEOUT, 'past the obstacle')
        freed = [t for t, x, vx in truth_x(probe) if t > held + 2.9 and vx > 0.05][0]
        status = probe.wait_status(': traction', lambda v: v.get('slipping') == 'false' and
                                   v.get('slip events') == '1', 'grip again')
    latency = reported - held
    record_property('obstacle: slip reported after [s]', round(latency, 3))
    assert latency <= DETECTION_BOUND + MARGIN
    # The odometry during the block: its advance against the rollers' distance.
    odoms = sorted((stamp_seconds(m), m.pose.pose.position.x) for m in probe.odom.messages)
    joints = sorted((stamp_seconds(m), m.position[0] + m.position[1])
                    for m in probe.joint_states.messages if list(m.name) == JOINTS)

    def at(series, t):
        return next(value for stamp, value in series if stamp >= t)
    rollers = K * (at(joints, freed) - at(joints, held))
    advance = at(odoms, freed) - at(odoms, held)
    record_property('obstacle: roller distance during the block [m]', round(rollers, 3))
    record_property('obstacle: odometry advance during the block [m]', round(advance, 3))
    assert rollers == pytest.approx(1.5, rel=0.1)     # 0.5 m/s × 3 s
    assert advance <= 0.1 * rollers
    assert float(status['last slip duration [s]']) == pytest.approx(3.0, abs=0.5)


def test_low_friction_patch_succeeds_being_reported_as_slip(ros, record_property):
    rig = SlipSuite(ros)
    probe = rig.probe
    # The platform starts on the patch and leaves it at x = 0.3 m.
    rig.suite.robot.set_floor(FloorLayout(patch_start_x=-1.0, patch_end_x=0.3,
                                          patch_traction=0.05))
    logs = rig.logs
    with Stream(lambda: probe.twist(1.0)):
        started = time.time()
        logs.wait_for(lambda m: bool(warnings(logs, SLIP_WARN)), TIMEOUT, 'slip WARN')
        reported = log_time(warnings(logs, SLIP_WARN)[0])
        status = probe.wait_status(': traction', lambda v: v.get('slipping') == 'true',
                                   'traction status: slipping')
        assert float(status['slip speed [m/s]']) > 0.1
        # Off the patch the ball grips again.
        status = probe.wait_status(': traction', lambda v: v.get('slipping') == 'false' and
                                   int(v.get('slip events', 0)) >= 1, 'grip off the patch',
                                   timeout=2 * TIMEOUT)
    record_property('patch: slip reported after the command [s]', round(reported - started, 3))
    assert probe.truth.last().pose.pose.position.x > 0.3


def random_twists(seed: int, limit: float):
    rng = np.random.default_rng(seed)
    return [tuple(rng.uniform(-limit, limit, 2)) for _ in range(40)]


@pytest.mark.parametrize('slope', [0.0, math.radians(10.0)], ids=['flat', 'slope_10deg'])
def test_noisy_biased_imu_fails_to_report_slip_that_is_not_there(ros, slope, record_property):
    floor = {'slope_angle': slope}
    # 1 m/s² keeps uphill starts on the slope within the grip: 11 kg × (1 + g sin 10°) =
    # 29.7 N of 0.8 × 0.5 × 11 × g cos 10° = 42.5 N.
    rig = SlipSuite(ros, driver=floor, dynamics=floor, cmd_vel={'max_linear_accel': 1.0},
                    seed=11)
    probe = rig.probe
    # Until its drives are enabled the robot coasts down the slope (2.3 m in the 7 s of
    # simulated time before it, measured), and the enable brakes it at once: a true slip,
    # which may come. The run is what must not report any: its events are counted from here.
    before = int(rig.status_after(time.monotonic(), 'a traction status before the run')[
        'slip events'])
    run_started = time.time()
    twists = random_twists(5, 0.7)
    index = [0]
    with Stream(lambda: probe.twist(*twists[index[0] % len(twists)])):
        for step in range(20):
            index[0] = step
            # Pacing the scenario: each Twist held for 0.75 s of the robot's motion.
            probe.joint_states.wait_for(
                lambda m, n=len(probe.joint_states): len(m) >= n + 75, TIMEOUT,
                '0.75 s of joint_states')
    with Stream(lambda: probe.twist(0.0)):
        ended = time.monotonic()
        status = rig.status_after(ended + 1.0, 'a traction status after the run')
    record_property(f'false slip ({slope:.3f} rad): innovation at the end [sigma]',
                    status['slip innovation [sigma]'])
    assert int(status['slip events']) == before, status
    assert not [line for line in warnings(rig.logs, SLIP_WARN) if log_time(line) >= run_started]


# -- the simulators' IMU ----------------------------------------------------------------------
def imu_host(ros, host: str):
    """Start sim_node on a virtual channel of its own, or driver_node on its simulator.

    At rest (the driver's drives enabled at zero), each seeded with 4.
    :return: the node, and the robot under it.
    """
    if host == 'sim_node':
        node = ros.add(SimNode(context=ros.context, parameter_overrides=[
            Parameter('can_interface', value='virtual'),
            Parameter('can_channel', value=f'slip-imu-{time.monotonic_ns()}'),
            Parameter('imu_seed', value=4)]))
        wait_for(lambda: node.robot is not None, TIMEOUT, 'the emulated robot up')
        return node, node.robot
    node = ros.add(DriverNode(context=ros.context, parameter_overrides=[
        Parameter('can_interface', value='virtual'), Parameter('imu_seed', value=4)]))
    return node, node.simulator.robot


@pytest.mark.parametrize('host', ['sim_node', 'driver_node'])
def test_simulator_succeeds_publishing_the_imu_of_rep_145(ros, host):
    node, _ = imu_host(ros, host)
    assert [p.topic_name for p in node.publishers].count('/imu') == 1
    probe = ros.node('probe')
    inbox = Inbox(probe, Imu, 'imu', 400)
    inbox.wait_for(lambda m: len(m) >= 200, TIMEOUT, '200 imu samples')
    samples = list(inbox.messages)[-200:]
    first = samples[0]
    assert first.header.frame_id == 'imu_link'
    assert first.orientation_covariance[0] == -1.0
    # σ² per sample = N² × 200 Hz: (6.865e-4)² × 200 = 9.426e-5 (m/s²)²;
    # (4.887e-5)² × 200 = 4.777e-7 (rad/s)².
    assert first.linear_acceleration_covariance[0] == pytest.approx(9.426e-5, rel=1e-3)
    assert first.angular_velocity_covariance[8] == pytest.approx(4.777e-7, rel=1e-3)
    # At rest on the level floor: f = (0, 0, g), each axis within the ±0.1961 m/s² bias
    # bound (and the mean of 200 samples' noise, 7e-4 m/s²); the slope and the lever arm
    # are the unit tests' (src/omniball_sim/test/test_imu_sensor.py).
    mean = np.mean([(m.linear_acceleration.x, m.linear_acceleration.y,
                     m.linear_acceleration.z) for m in samples], axis=0)
    assert mean == pytest.approx((0.0, 0.0, G), abs=0.1961 + 0.005)
    stamps = [stamp_seconds(m) for m in samples]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))


def test_driver_on_a_bus_fails_to_publish_a_simulated_imu(ros, monkeypatch):
    # A bus the driver opens as it opens SocketCAN, emulated drives on it: to the driver a
    # real robot, whose IMU (if any) is not the driver's to publish.
    drives = EmbeddedSimulator((1, 2))
    monkeypatch.setattr(driver_node, 'open_bus', lambda settings: drives.open_bus())
    drives.start()
    node = ros.add(DriverNode(context=ros.context, parameter_overrides=[
        Parameter('can_interface', value='socketcan')]))
    try:
        wait_for(lambda: node.controller.status().enabled, TIMEOUT, 'drives enabled on the bus')
        assert node.simulator is None
        assert '/imu' not in [p.topic_name for p in node.publishers]
    finally:
        node.stop_safely()
        drives.stop()


def test_launch_slip_succeeds_putting_the_floor_features_on_and_use_imu(monkeypatch):
    module = load_launch(monkeypatch, 'omniball.launch.py')
    declared, nodes = run_launch(module, sim='true', slip='obstacle')
    assert declared['slip']['default_value'] == 'none'
    assert declared['slip']['choices'] == ['none', 'obstacle', 'patch']
    parameters = {n.kwargs['name']: n.kwargs['parameters'][1] for n in nodes}
    # The wall 1 m ahead on the path's 2 m first leg, held 3 s; dynamics_node measures.
    assert parameters['driver_node'] == {'can_channel': 'can0', 'can_interface': 'virtual',
                                         'use_imu': True, 'obstacle_x': 1.0,
                                         'obstacle_hold_time': 3.0}
    assert parameters['dynamics_node']['use_imu'] is True
    _, nodes = run_launch(module, sim='true', slip='patch')
    driver = next(n for n in nodes if n.kwargs['name'] == 'driver_node').kwargs['parameters'][1]
    assert (driver['patch_start_x'], driver['patch_end_x'], driver['patch_traction']) == \
        (-0.5, 0.5, 0.05)
    _, nodes = run_launch(module, sim='true')
    assert all('use_imu' not in n.kwargs['parameters'][1] for n in nodes)


# -- bad IMU input ----------------------------------------------------------------------------
class Feed:
    """dynamics_node alone, fed by the test: rollers and an IMU of a platform following them.

    Rollers at 0.5 m/s ahead (100 Hz) and an IMU (200 Hz) of a platform that follows them,
    until ``bad`` says otherwise.
    """

    def __init__(self, ros) -> None:
        self.node = ros.add(DynamicsNode(context=ros.context, parameter_overrides=[
            Parameter('use_imu', value=True)]))
        self.probe = ros.node('probe')
        self.joints = self.probe.create_publisher(JointState, 'joint_states', 50)
        self.imu = self.probe.create_publisher(Imu, 'imu', 50)
        self.diagnostics = Inbox(self.probe, DiagnosticArray, '/diagnostics', 50)
        self.logs = Inbox(self.probe, Log, '/rosout', ROSOUT_QOS)
        for publisher in (self.joints, self.imu):
            ros.wait_for_subscribers(publisher)
        ros.wait_for_delivery('/diagnostics')
        self.rng = np.random.default_rng(3)
        self.start = time.time()
        self.bad = 'none'
        self.frozen: Imu | None = None

    def now(self) -> tuple[int, float]:
        ns = self.probe.get_clock().now().nanoseconds
        return ns, ns * 1e-9 - self.start

    def send_joints(self) -> None:
        ns, t = self.now()
        msg = JointState(name=list(JOINTS), position=[CRUISE * t] * 2,
                         velocity=[CRUISE] * 2)
        msg.header.stamp = Time(nanoseconds=ns).to_msg()
        self.joints.publish(msg)

    def send_imu(self) -> None:
        if self.bad == 'silent':
            return
        ns, _ = self.now()
        msg = Imu()
        msg.orientation_covariance[0] = -1.0
        noise = self.rng.normal(0.0, 0.0097, 3)
        # A good sample: constant velocity, gravity on z. A bad one claims 5 m/s² ahead:
        # taken, it would drive the fused velocity away from the rollers' (a slip).
        ax = 5.0 if self.bad != 'none' else 0.0
        msg.linear_acceleration.x = float(ax + noise[0])
        msg.linear_acceleration.y = float(noise[1])
        msg.linear_acceleration.z = float(G + noise[2])
        msg.angular_velocity.z = float(self.rng.normal(0.0, 7e-4))
        for i in (0, 4, 8):
            msg.linear_acceleration_covariance[i] = 0.0097 ** 2
            msg.angular_velocity_covariance[i] = 7e-4 ** 2
        if self.bad == 'non_finite':
            msg.linear_acceleration.x = math.nan
        if self.bad == 'out_of_order':
            ns -= 2_000_000_000     # the sensor's clock jumped 2 s back
        msg.header.stamp = Time(nanoseconds=ns).to_msg()
        if self.bad == 'frozen':
            if self.frozen is None:
                self.frozen = msg
            msg = self.frozen
        self.imu.publish(msg)

    def traction(self, condition, what: str) -> dict:
        self.diagnostics.wait_for(lambda m: condition(traction(m)), TIMEOUT, what)
        return traction(self.diagnostics.messages)


@pytest.mark.parametrize('bad', ['non_finite', 'out_of_order', 'frozen', 'silent'])
def test_bad_imu_input_fails_to_be_reported_as_slip(ros, bad):
    feed = Feed(ros)
    with Stream(feed.send_joints, 100.0), Stream(feed.send_imu, 200.0):
        feed.traction(lambda v: v.get('slipping') == 'false', 'slip measured')
        feed.bad = bad
        status = feed.traction(lambda v: v.get('slipping') == 'cannot be measured',
                               'slip cannot be measured')
        assert status['_level'] == diagnostics.WARN
        assert status['_message'].startswith('slip cannot be measured')
        since = time.monotonic()
        # Four diagnostics periods of bad input: still no slip, and every refusal counted.
        inbox = feed.diagnostics
        inbox.wait_for(lambda m: len(arrived_after(inbox, since)) >= 4, TIMEOUT,
                       'four more diagnostics periods')
        status = traction(inbox.messages)
        odometry = status_values(feed.diagnostics.messages, ': odometry')
    assert status['slipping'] == 'cannot be measured'
    assert status['slip events'] == '0'
    assert not warnings(feed.logs, SLIP_WARN)
    assert [m for m in feed.logs.messages if 'slip cannot be measured' in m.msg]
    if bad == 'silent':
        assert int(status['imu silences']) >= 1
    else:
        assert int(odometry[f'imu rejected {bad}']) >= 1
