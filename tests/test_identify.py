"""identify (issue 21, DESIGN §3a) as a user runs it.

The executable on bags written by rosbags itself, the parameter file it writes loaded into
dynamics_node, and the excitation recorded from the running suite.

The plant is the simulator's own (omniball_sim.physics.platform_simulator: DC motors, velocity
loops, platform) with the shipped plant file, Table 1's robot with friction. Its true
identifiable values, combined by hand (DESIGN §3 with R = 25 mm, r = 75 mm, gear 4, rotor
1.4e-5 kg·m² reflected as 4² · 1.4e-5 = 2.24e-4 kg·m² at the roller):
    H_ii = (15 + 0.0125 / 0.075²) · 0.025² + 0.0125 + 2.24e-4 = 0.0234879 kg·m²
    C_rr M g = 0.02 · 15 · 9.80665 = 2.941995 N,  b = 0.001 N·m·s/rad,  c = 0.04 N·m.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState

from omniball_dynamics.identification.excitation import Excitation, Limits
from omniball_dynamics.identification.parameter_file import write_parameter_file
from omniball_dynamics.platform_model import PlatformModel, PlatformParameters
from omniball_kinematics.roller_kinematics import RollerKinematics
from omniball_sim.physics.platform_simulator import PlatformSimulator
from omniball_sim.robot.parameters import plant_overrides, simulator_config_from
from support import REPO, Inbox, start_executable, stop_process, wait_for

PLANT_FILE = REPO / 'src/omniball_sim/config/plant_table1_friction.yaml'
SHARED_CONFIG = REPO / 'src/omniball_driver/config/omniball.yaml'
TRUE = {'roller_inertia': 0.0234879, 'rolling_force': 2.941995, 'viscous_friction': 0.001,
        'coulomb_friction': 0.04}
QUARTER = RollerKinematics(0.025, math.pi / 4)
RATE = 100.0
STORE = get_typestore(Stores.ROS2_JAZZY)
JOINT_STATE = STORE.types['sensor_msgs/msg/JointState']
HEADER = STORE.types['std_msgs/msg/Header']
TIME = STORE.types['builtin_interfaces/msg/Time']
T0 = 1_700_000_000_000_000_000


def identify(*arguments: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'omniball_dynamics.ros.identify',
                           *arguments], capture_output=True, text=True, timeout=120)


def write_bag(path: Path, t: np.ndarray, speeds: np.ndarray, torques: np.ndarray,
              storage: str = 'mcap', topic: str = '/joint_states',
              names: tuple[str, str] = ('roller_1_joint', 'roller_2_joint')) -> Path:
    """Return a rosbag2 written by rosbags' own Writer, as another program would write one."""
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    positions = np.cumsum(speeds, axis=0) / RATE
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        connection = writer.add_connection(topic, JOINT_STATE.__msgtype__, typestore=STORE)
        for k in range(len(t)):
            ns = T0 + int(round(t[k] * 1e9))
            msg = JOINT_STATE(header=HEADER(stamp=TIME(sec=ns // 10**9, nanosec=ns % 10**9),
                                            frame_id=''), name=list(names),
                              position=positions[k], velocity=speeds[k], effort=torques[k])
            writer.write(connection, ns, STORE.serialize_cdr(msg, JOINT_STATE.__msgtype__))
    return path


def simulated_plant_run(duration: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, w, τ) at 100 Hz of the simulator's plant following the excitation.

    The velocity setpoint moves at every 1 ms step, as a drive's own profile would move it, so
    that no setpoint step puts torque between two samples that no sample sees.
    """
    config = simulator_config_from(plant_overrides(str(PLANT_FILE)))
    simulator = PlatformSimulator(config)
    excitation = Excitation(duration, Limits(3.0, 2.0, 150.0, 0.3), PlatformParameters(),
                            simulator.kinematics)
    steps = int(round(1.0 / RATE / 1e-3))
    rows = []
    for n in range(int(duration * RATE)):
        for k in range(steps):
            w = simulator.kinematics.roller_speeds(excitation.velocity(n / RATE + k * 1e-3))
            simulator.set_roller_speed_targets(float(w[0]), float(w[1]))
            simulator.step(1e-3)
        # The drives' torque actual is the motor's k_t ī; at the roller, gear times that.
        torques = [config.gear_ratio * simulator.motor_state(axis).torque for axis in (0, 1)]
        rows.append((simulator.time, *simulator.roller_speeds, *torques))
    data = np.array(rows)
    return data[:, 0], data[:, 1:3], data[:, 3:5]


def model_run(duration: float, velocity: np.ndarray | None = None):
    """(t, w, τ).

    The plant by the model's inverse dynamics (a quick stand-in for the simulator where only the
    input's shape matters), with 0.01 N·m of noise.
    """
    plant = PlatformModel(QUARTER, PlatformParameters.table1(roller_viscous_friction=0.001,
                                                             roller_coulomb_friction=0.04))
    t = np.arange(int(duration * RATE)) / RATE
    if velocity is None:
        velocity = Excitation(duration, Limits(3.0, 2.0, 150.0, 0.3), PlatformParameters(),
                              QUARTER).velocity(t)
    w = QUARTER.roller_speeds(velocity)
    dw = np.gradient(w, 1.0 / RATE, axis=0)
    tau = np.array([plant.inverse_dynamics(a, b) for a, b in zip(w, dw)])
    return t, w, tau + np.random.default_rng(2).normal(0.0, 0.01, tau.shape)


def table_values(output: str) -> dict[str, tuple[float, float]]:
    """Return name → (value, standard error) from the printed table."""
    values = {}
    for line in output.splitlines():
        parts = line.split()
        if parts and parts[0] in TRUE:
            values[parts[0]] = (float(parts[1]), float(parts[2]))
    return values


@pytest.fixture(scope='module')
def plant_bag(tmp_path_factory) -> Path:
    t, w, tau = simulated_plant_run(40.0)
    return write_bag(tmp_path_factory.mktemp('plant') / 'plant_run', t, w, tau)


def test_fit_succeeds_recovering_the_simulators_plant(plant_bag, tmp_path):
    output, report = tmp_path / 'identified.yaml', tmp_path / 'report'
    result = identify('fit', str(plant_bag), '--mass', '15', '--output', str(output),
                      '--report', str(report), '--params-file', str(SHARED_CONFIG))
    assert result.returncode == 0, result.stderr
    values = table_values(result.stdout)
    # Tolerances: 1 % of H_ii, 3 % of C_rr M g and c, 10 % of b. The plant is not the
    # model's continuous-time equations: it integrates in 1 ms steps (friction implicitly),
    # and its torque is the mean current of the last step against the speed at its end.
    # Such small differences land on a quantity in inverse proportion to how much of its
    # column is its own (the fit's independence): 1.0 for H_ii, 0.29-0.43 for the friction
    # and rolling terms, which all grow with speed; b, the least separable of those in
    # magnitude, came out 5 % high here, the others within 1 %. The configured model
    # (H_ii 0.0212, 10 % low; no friction) fails every one of them.
    assert values['roller_inertia'][0] == pytest.approx(TRUE['roller_inertia'], rel=0.01)
    for name, tolerance in (('rolling_force', 0.03), ('viscous_friction', 0.1),
                            ('coulomb_friction', 0.03)):
        assert values[name][0] == pytest.approx(TRUE[name], rel=tolerance), name
    # Said in the output: the combination, and what splits it.
    assert '(M + I_M/r²) R² + I_W' in result.stdout and '--mass' in result.stdout
    assert 'condition number' in result.stdout and 'held-out' in result.stdout
    written = yaml.safe_load(output.read_text())['/**']['ros__parameters']
    assert written['mass_platform'] + written['mass_active_wheel'] + \
        written['mass_passive_wheels'] == pytest.approx(15.0)
    # I_W = H_ii − 17.2222 · 6.25e-4 = 0.0234879 − 0.0107639 = 0.012724 (rotor included).
    assert written['inertia_roller'] == pytest.approx(0.012724, rel=0.04)
    assert written['rolling_resistance'] == pytest.approx(0.02, rel=0.05)
    assert (report / 'identification.png').stat().st_size > 10_000


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_fit_succeeds_on_bags_rosbags_wrote(tmp_path, storage):
    t, w, tau = model_run(60.0)
    bag = write_bag(tmp_path / 'bag', t, w, tau, storage=storage)
    result = identify('fit', str(bag))
    assert result.returncode == 0, result.stderr
    assert f'{len(t)} /joint_states messages' in result.stdout
    assert 'mass configured: 11 kg' in result.stdout


def bad_bags(root: Path) -> dict[str, tuple[Path, int, str]]:
    """Return name → (bag, exit status, what the reason must say)."""
    t, w, tau = model_run(30.0)
    broken = root / 'broken'
    broken.mkdir()
    (broken / 'metadata.yaml').write_text('rosbag2_bagfile_information: [')
    still = np.zeros((3000, 2))
    line = 0.5 * np.sin(2 * math.pi * 0.1 * np.arange(3000) / RATE)
    return {
        'unreadable': (broken, 2, 'cannot be read'),
        'absent': (root / 'absent', 2, 'no such file'),
        'no joint_states': (write_bag(root / 'other', t, w, tau, topic='/other'), 1,
                            'has no /joint_states'),
        'efforts NaN': (write_bag(root / 'nan', t, w, np.full_like(tau, np.nan)), 1,
                        '0x6077'),
        'unknown joints': (write_bag(root / 'names', t, w, tau, names=('left', 'right')), 1,
                           'left, right'),
        'never moved': (write_bag(root / 'still', *model_run(30.0, still)), 1,
                        'never moved'),
        # Along one roller's axis only: rolling resistance and Coulomb friction coincide.
        'too little excitation': (write_bag(root / 'line', *model_run(
            30.0, np.column_stack((line, -line)))), 1, 'rolling_force'),
    }


def test_fit_fails_on_each_bad_input_with_its_reason_and_no_file(tmp_path):
    for name, (bag, status, reason) in bad_bags(tmp_path).items():
        output = tmp_path / f'{name}.yaml'
        result = identify('fit', str(bag), '--output', str(output))
        assert result.returncode == status, (name, result.stdout, result.stderr)
        assert reason in result.stderr, (name, result.stderr)
        assert not output.exists(), name


def test_parameter_file_succeeds_changing_dynamics_node_feedforward(ros, tmp_path):
    identified = tmp_path / 'identified.yaml'
    write_parameter_file(identified, QUARTER, PlatformParameters.table1(
        rolling_resistance=0.03, roller_viscous_friction=0.002, roller_coulomb_friction=0.05),
        ['a test file'])
    config = REPO / 'src/omniball_dynamics/config/dynamics_node.yaml'
    # Steady w = (20, 10) rad/s (ẇ = 0): τ_i = C_rr M g R w_i / |w| + b w_i + c tanh(w_i / 0.5)
    # with |w| = 22.3607. Identified: C_rr M g = 0.03 · 15 · 9.80665 = 4.412993 N, so
    # τ1 = 4.412993 · 0.025 · 0.894427 + 0.002 · 20 + 0.05 = 0.0986776 + 0.04 + 0.05 = 0.188678,
    # τ2 = 4.412993 · 0.025 · 0.447214 + 0.02 + 0.05 = 0.0493388 + 0.07 = 0.119339.
    # Configured (11 kg, C_rr 0.02, no friction): 2.157463 N → 0.0482423 and 0.0241211.
    for files, expected in (((config, identified), (0.188678, 0.119339)),
                            ((config,), (0.0482423, 0.0241211))):
        arguments = ['--ros-args']
        for path in files:
            arguments += ['--params-file', str(path)]
        node = ros.node(f'probe_{len(files)}')
        torque = Inbox(node, JointState, 'feedforward_torque')
        setpoints = node.create_publisher(JointState, 'roller_setpoints', 10)
        process = start_executable('dynamics_node', arguments, ros.env())
        try:
            ros.wait_for_subscribers(setpoints, timeout=30.0)
            clock = node.get_clock()
            sent = []

            def steady() -> bool:
                # A setpoint every 20 ms, each stamped now, until three torques came back.
                now = clock.now()
                if not sent or (now - sent[-1]).nanoseconds > 20_000_000:
                    msg = JointState(name=['roller_1_joint', 'roller_2_joint'],
                                     velocity=[20.0, 10.0])
                    msg.header.stamp = now.to_msg()
                    setpoints.publish(msg)
                    sent.append(now)
                return len(torque) >= 3
            wait_for(steady, 20.0, 'feedforward for steady setpoints')
            assert list(torque.last().effort) == pytest.approx(expected, abs=1e-5)
        finally:
            stop_process(process)


def test_excite_succeeds_recording_the_running_suite(ros, tmp_path):
    bringup = start_executable('bringup', ['--ros-args', '--params-file', str(SHARED_CONFIG),
                                           '-p', 'can_interface:=virtual', '-p',
                                           f'plant_params_file:={PLANT_FILE}'], ros.env())
    bag = tmp_path / 'excited'
    try:
        result = subprocess.run(
            [sys.executable, '-m', 'omniball_dynamics.ros.identify', 'excite',
             '--duration', '8', '--output', str(bag), '--storage', 'sqlite3', '--ros-args',
             '--params-file', str(SHARED_CONFIG), '-p', 'excite_start_timeout:=120.0'],
            env=ros.env(), capture_output=True, text=True, timeout=240)
    finally:
        stop_process(bringup)
    assert result.returncode == 0, result.stdout + result.stderr
    metadata = yaml.safe_load((bag / 'metadata.yaml').read_text())
    info = metadata['rosbag2_bagfile_information']
    assert info['storage_identifier'] == 'sqlite3'
    counts = {entry['topic_metadata']['name']: entry['message_count']
              for entry in info['topics_with_message_count']}
    for topic in ('/joint_states', '/roller_setpoints', '/feedforward_torque', '/cmd_vel',
                  '/odom'):
        assert counts.get(topic, 0) > 50, (topic, counts)


def test_excite_succeeds_commanding_once_per_sync_on_the_grid_of_the_stamps(ros, tmp_path):
    # joint_states stamped every 10 ms (the SYNC period) on the ROS clock. Excite commands
    # once per SYNC, the excitation at that SYNC's time: each command is exc(m·T) for an
    # integer m counted from the first SYNC after its start, which the command's value
    # tells. It goes on through SYNCs whose joint_states are late or lost, and stops once
    # they have been missing for STALE_PERIODS periods.
    from geometry_msgs.msg import Twist

    from omniball_dynamics.identification.bag_io import JOINT_NAMES
    from omniball_dynamics.ros.excite_node import STALE_PERIODS, ExciteNode
    excite = ros.add(ExciteNode(8.0, tmp_path / 'grid', context=ros.context))
    probe = ros.node('joint_states_on_a_grid')
    commands = Inbox(probe, Twist, 'cmd_vel')
    joint_states = probe.create_publisher(JointState, 'joint_states', 10)
    ros.wait_for_subscribers(joint_states)
    ros.wait_for_publishers(commands.subscription)
    period = 10_000_000
    origin = probe.get_clock().now().nanoseconds + 50_000_000
    withheld = range(60, 65)                           # five SYNCs without joint_states
    last = 90                                          # then none after SYNC 90

    def send(k: int) -> None:
        stamp = origin + k * period
        # Each 1 ms after its SYNC, as the driver sends them (the probe's own pace).
        time.sleep(max(0.0, (stamp + 1_000_000 - probe.get_clock().now().nanoseconds) * 1e-9))
        msg = JointState(name=list(JOINT_NAMES), position=[0.0, 0.0], velocity=[0.0, 0.0],
                         effort=[0.0, 0.0])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        joint_states.publish(msg)
    try:
        for k in range(last + 1):
            if k not in withheld:
                send(k)
        # SYNC 90 + STALE_PERIODS is the last the stamps can still vouch for.
        time.sleep((STALE_PERIODS + 10) * period * 1e-9)
    finally:
        excite.stop_safely()
    velocities = [(msg.linear.x, msg.linear.y) for msg in commands.messages[:-1]]
    # Which SYNC each command was for, by its value (exc(m·T) for m up to 3 s, none alike).
    by_value = {tuple(excite.excitation.velocity(m * period * 1e-9)): m for m in range(300)}
    assert len(by_value) == 300
    start = (excite.started_at - origin) // period    # the SYNC the excitation began at
    assert 0 <= start < withheld[0] and excite.started_at == origin + start * period
    syncs = [start + by_value[velocity] for velocity in velocities]
    assert syncs == sorted(set(syncs)) and syncs[0] == start, syncs   # each once, in order
    # The withheld SYNCs were commanded (one may be skipped by a late wake-up of excite).
    assert sum(1 for k in syncs if k in withheld) >= 4, syncs
    # None beyond what the last stamps vouch for; most SYNCs in between commanded.
    assert syncs[-1] <= last + STALE_PERIODS, syncs
    assert len(syncs) >= 0.9 * (last - start), syncs
    assert velocities and commands.messages[-1].linear.x == 0.0  # stop_safely's zero
