"""What a new user meets with the driver (issue 20).

A fallback to the simulator that cannot pass for a robot, `sim:=auto|true|false`, joint_states
stamps in SYNC order whatever delays the clock reads, and any number of simulated robots in the
multi-robot launch.

The launch files run here on stand-ins of launch and launch_ros (neither is on PyPI): each
action records what it was given, and the launch's own functions run on those records.
"""

from __future__ import annotations

import importlib.util
import sys
import threading
import time
import types
from pathlib import Path

import can
import pytest
from rcl_interfaces.msg import Log
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from support import REPO, ROSOUT_QOS, Inbox, stamp_seconds, wait_for
from test_driver_node import JOINTS, Probe, velocities_near, wait_enabled

from omniball_common.ros import diagnostics
from omniball_driver.bus.embedded_simulator import EmbeddedSimulator
from omniball_driver.errors import BusUnavailable
from omniball_driver.ros import driver_node
from omniball_driver.ros.driver_node import SIMULATED_WARN_PERIOD, DriverNode
from omniball_driver.ros.sync_stamps import CLOCK_JUMP_BACK, SyncStamps

TIMEOUT = 20.0
LAUNCH = REPO / 'src' / 'omniball_driver' / 'launch'
NO_CAN0 = pytest.mark.skipif(Path('/sys/class/net/can0').exists(), reason='this machine has can0')


# -- joint_states stamps -------------------------------------------------------------------------
class ScriptedClocks:
    """Monotonic and ROS time [s] read from scripts, one value per read."""

    def __init__(self, monotonic: list[float], ros: list[float]) -> None:
        self._monotonic = iter(monotonic)
        self._ros = iter(ros)

    def monotonic(self) -> float:
        return next(self._monotonic)

    def ros_now(self) -> int:
        return round(next(self._ros) * 1e9)


def test_stamps_succeed_following_the_sync_whatever_delays_the_reads():
    # ROS time = monotonic + 1000 s. Set 1 (SYNC at 5.000 s) is read tightly at 5.0101 /
    # 5.0103, ROS 1005.0102: offset 1005.0102 − 5.0102 = 1000 s, stamp 1005.000 s. Set 2
    # (SYNC 5.010 s) is read with the thread descheduled 40 ms between the reads: monotonic
    # 5.020, ROS 1005.040 (read 20 ms in), monotonic 5.060. Subtracting the reads taken
    # apart, as before, stamped it 1005.040 − (5.060 − 5.010) = 1004.990 s, before set 1.
    # The spread 40 ms > 0.5 ms: the offset is kept, stamp 5.010 + 1000 = 1005.010 s.
    clocks = ScriptedClocks([5.0101, 5.0103, 5.020, 5.060], [1005.0102, 1005.040])
    stamps = SyncStamps(clocks.ros_now, clocks.monotonic)
    assert stamps.stamp(1, 5.000) == pytest.approx(1005.000e9, abs=2)
    assert stamps.stamp(2, 5.010) == pytest.approx(1005.010e9, abs=2)


def test_stamps_succeed_increasing_through_a_small_step_back_and_following_a_jump():
    # Set 1 at SYNC 5.000 s, offset 1000 s: 1005.000 s. Set 2 at SYNC 5.010 s, ROS time
    # stepped back 0.2 s (< CLOCK_JUMP_BACK 1 s, e.g. a coarse /clock): 1004.810 s would go
    # back, so 1 ns after set 1. Set 3 at SYNC 5.020 s, ROS time back 5 s (the clock set
    # back): the stamps follow it, 5.020 + 995 = 1000.020 s.
    assert CLOCK_JUMP_BACK == 1.0
    clocks = ScriptedClocks([5.0001, 5.0003, 5.0101, 5.0103, 5.0201, 5.0203],
                            [1005.0002, 1004.8102, 1000.0202])
    stamps = SyncStamps(clocks.ros_now, clocks.monotonic)
    first = stamps.stamp(1, 5.000)
    assert first == pytest.approx(1005.000e9, abs=2)
    assert stamps.stamp(2, 5.010) == first + 1
    assert stamps.stamp(3, 5.020) == pytest.approx(1000.020e9, abs=2)


def test_stamps_fail_to_stamp_a_set_overtaken_by_a_newer_one():
    # SYNC 8's set (incomplete, handed over late) comes after SYNC 9's: no stamp, and no
    # clock read either; SYNC 10 goes on from SYNC 9 (offset 1000 s: 1005.020 s).
    clocks = ScriptedClocks([5.0101, 5.0103, 5.0201, 5.0203], [1005.0102, 1005.0202])
    stamps = SyncStamps(clocks.ros_now, clocks.monotonic)
    assert stamps.stamp(9, 5.010) == pytest.approx(1005.010e9, abs=2)
    assert stamps.stamp(8, 5.000) is None
    assert stamps.stamp(10, 5.020) == pytest.approx(1005.020e9, abs=2)


#: Every fourth ROS-time read made while a set is stamped is delayed by 40 ms, half before
#: the read and half after it: four SYNC periods at 100 Hz.
EVERY = 4
DELAY = 0.04


class DelayedClock:
    """A node's clock whose ``now()`` is delayed on every EVERY-th read."""

    def __init__(self, clock) -> None:
        self._clock = clock
        self.reads = 0
        self.delayed = 0

    def now(self):
        self.reads += 1
        if self.reads % EVERY:
            return self._clock.now()
        self.delayed += 1
        time.sleep(DELAY / 2)
        now = self._clock.now()
        time.sleep(DELAY / 2)
        return now

    def __getattr__(self, name: str):
        return getattr(self._clock, name)


class DelayedReadsDriver(DriverNode):
    """driver_node whose clock reads are delayed now and then while a set is stamped.

    It records (SYNC time, stamp) of each joint_states it publishes.
    """

    def __init__(self, **kwargs) -> None:
        self._stamping = threading.local()
        self.published: list[tuple[float, int]] = []
        self.delayed_clock: DelayedClock | None = None
        super().__init__(**kwargs)

    def get_clock(self):
        clock = super().get_clock()
        if not getattr(self._stamping, 'sync_time', None):
            return clock
        if self.delayed_clock is None:
            self.delayed_clock = DelayedClock(clock)
        return self.delayed_clock

    def setup_driver(self) -> None:
        super().setup_driver()
        publish = self._joint_states.publish

        def recorded(msg: JointState) -> None:
            stamp = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
            self.published.append((self._stamping.sync_time, stamp))
            publish(msg)
        self._joint_states.publish = recorded

    def _on_feedback(self, feedback) -> None:
        self._stamping.sync_time = feedback.sync_time
        try:
            super()._on_feedback(feedback)
        finally:
            self._stamping.sync_time = None


def test_joint_states_succeed_stamped_in_sync_order_with_delayed_clock_reads(ros):
    node = ros.add(DelayedReadsDriver(context=ros.context, parameter_overrides=[
        Parameter('can_interface', value='virtual')]))
    probe = Probe(ros)
    probe.joint_states.wait_for(lambda m: len(m) > 80, TIMEOUT, '80 joint_states')
    assert node.delayed_clock is not None and node.delayed_clock.delayed >= 10
    # Each stamp is its SYNC's monotonic time plus one offset: the same for every set, to
    # within the spread of a tight read (0.5 ms) — 40 ms delays between reads included.
    offsets = [stamp - round(sync * 1e9) for sync, stamp in list(node.published)]
    assert max(offsets) - min(offsets) < 1e6, (min(offsets), max(offsets))
    # And as dynamics_node receives them: each after the one before.
    received = [stamp_seconds(msg) for msg in list(probe.joint_states.messages)]
    assert all(later > earlier for earlier, later in zip(received, received[1:]))


# -- the fallback to the simulator ------------------------------------------------------------
def warnings_of(log: Inbox, text: str) -> list[Log]:
    return [entry for entry in list(log.messages)
            if entry.level == Log.WARN and text in entry.msg]


@NO_CAN0
def test_fallback_fails_to_pass_for_a_robot_warning_in_log_and_every_status(ros, monkeypatch):
    assert SIMULATED_WARN_PERIOD == 10.0
    monkeypatch.setattr(driver_node, 'SIMULATED_WARN_PERIOD', 1.0)   # repeats within the test
    probe_node = ros.node('log_probe')
    log = Inbox(probe_node, Log, '/rosout', ROSOUT_QOS)
    node = ros.add(DriverNode(context=ros.context, parameter_overrides=[
        Parameter('can_interface', value='socketcan'), Parameter('can_channel', value='can0')]))
    probe = Probe(ros)
    prefix = 'SIMULATED: no bus on can0 (cannot open socketcan can0'
    # Every status of the driver: WARN at least, the fallback first in its message.
    names = ('roller_1_joint drive', 'roller_2_joint drive', 'CAN bus', 'simulator')

    def all_marked(messages) -> bool:
        statuses = [probe.latest_status(name) for name in names]
        return all(s and s['_message'].startswith(prefix) and s['_level'] >= diagnostics.WARN
                   for s in statuses)
    probe.diagnostics.wait_for(all_marked, TIMEOUT, 'every driver status SIMULATED')
    # The WARN at start, then again each period (1 s here, 10 s as shipped).
    log.wait_for(lambda m: len(warnings_of(log, 'the embedded simulator runs in place of the '
                                           'robot')) >= 3, TIMEOUT, 'the WARN repeated twice')
    times = [entry.stamp.sec + 1e-9 * entry.stamp.nanosec
             for entry in warnings_of(log, prefix)]
    assert all(later - earlier >= 0.99 for earlier, later in zip(times, times[1:])), times
    assert node.simulator is not None


@NO_CAN0
def test_fallback_succeeds_saying_why_before_the_emulated_drives_boot(ros):
    probe_node = ros.node('log_probe')
    log = Inbox(probe_node, Log, '/rosout', ROSOUT_QOS)
    ros.add(DriverNode(context=ros.context, parameter_overrides=[
        Parameter('can_interface', value='socketcan'), Parameter('can_channel', value='can0')]))
    log.wait_for(lambda m: sum('booted' in entry.msg for entry in m) >= 2, TIMEOUT,
                 'both emulated drives booted')
    lines = [entry.msg for entry in list(log.messages)]
    booted = next(i for i, line in enumerate(lines) if 'booted' in line)
    why = next(i for i, line in enumerate(lines) if 'cannot open socketcan can0' in line)
    assert why < booted, lines[:booted + 1]
    assert '(virtual CAN channel omniball-sim-' in lines[why]


def test_simulator_on_purpose_succeeds_without_a_simulated_warning(ros):
    probe_node = ros.node('log_probe')
    log = Inbox(probe_node, Log, '/rosout', ROSOUT_QOS)
    node = ros.add(DriverNode(context=ros.context, parameter_overrides=[
        Parameter('can_interface', value='virtual')]))
    probe = Probe(ros)
    wait_enabled(node, probe)
    probe.diagnostics.wait_for(lambda m: bool(probe.latest_status('simulator')), TIMEOUT,
                               'the simulator status')
    bus = probe.latest_status('CAN bus')
    assert bus['_level'] == diagnostics.OK and bus['_message'] == 'connected'
    assert not [entry for entry in list(log.messages) if 'SIMULATED' in entry.msg]


class GatedBus:
    """``open_bus`` as it is when the bus comes up late.

    It fails until :meth:`up`, then opens a bus on the channel of emulated drives this test
    runs.
    """

    def __init__(self) -> None:
        self.drives = EmbeddedSimulator((1, 2))
        self.attempts = 0
        self._up = threading.Event()

    def up(self) -> None:
        self._up.set()

    def __call__(self, settings) -> can.BusABC:
        self.attempts += 1
        if not self._up.is_set():
            raise BusUnavailable(f'cannot open {settings}: [Errno 19] No such device')
        return self.drives.open_bus()


def test_no_fallback_fails_with_no_bus_then_drives_once_the_bus_comes_up(ros, monkeypatch):
    bus = GatedBus()
    monkeypatch.setattr(driver_node, 'open_bus', bus)
    bus.drives.start()
    node = ros.add(DriverNode(context=ros.context, parameter_overrides=[
        Parameter('can_interface', value='socketcan'), Parameter('can_channel', value='can0'),
        Parameter('fallback_to_sim', value=False)]))
    try:
        probe = Probe(ros)
        no_bus = 'no bus on can0 (cannot open socketcan can0 at 1000000 bit/s: [Errno 19]'

        def reported(messages) -> bool:
            drives = [probe.latest_status(f'{joint} drive') for joint in JOINTS]
            return all(d and d['_level'] == diagnostics.ERROR and d['_message'].startswith(
                no_bus) for d in drives)
        probe.diagnostics.wait_for(reported, TIMEOUT, 'ERROR no bus on can0 in each drive')
        assert probe.latest_status('CAN bus')['_level'] == diagnostics.ERROR
        wait_for(lambda: bus.attempts >= 3, TIMEOUT, 'the bus retried')   # start + 2 retries
        assert node.simulator is None
        bus.up()
        # Configured and enabled once it opens (enable_on_start), and driven.
        wait_for(lambda: node.controller.status().enabled, TIMEOUT, 'drives enabled')

        def keep_sending(messages) -> bool:
            probe.send(velocity=[4.0, 4.0])
            return velocities_near([4.0, 4.0])(messages)
        probe.joint_states.wait_for(keep_sending, TIMEOUT, 'rollers at 4 rad/s')
    finally:
        node.stop_safely()
        bus.drives.stop()


# -- launch files ---------------------------------------------------------------------------------
class Recorded:
    """A launch action or description: what it was given."""

    def __init__(self, *args, **kwargs) -> None:
        self.args, self.kwargs = args, kwargs


class LaunchConfiguration:
    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, context: dict[str, str]) -> str:
        return context[self.name]


class PackageNotFoundError(KeyError):
    pass


def share_directory(package: str) -> str:
    if package == 'robot_state_publisher':
        raise PackageNotFoundError(package)
    return f'/share/{package}'


def load_launch(monkeypatch, name: str):
    """Return the launch file ``name`` loaded on the stand-ins."""
    stand_ins = {
        'launch': {'LaunchDescription': Recorded},
        'launch.actions': {'DeclareLaunchArgument': type('DeclareLaunchArgument', (Recorded,), {}),
                           'OpaqueFunction': type('OpaqueFunction', (Recorded,), {}),
                           'IncludeLaunchDescription': Recorded},
        'launch.substitutions': {'LaunchConfiguration': LaunchConfiguration},
        'launch.launch_description_sources': {'PythonLaunchDescriptionSource': Recorded},
        'launch_ros': {}, 'launch_ros.actions': {'Node': Recorded},
        'ament_index_python.packages': {'get_package_share_directory': share_directory,
                                        'PackageNotFoundError': PackageNotFoundError},
    }
    for module, names in stand_ins.items():
        monkeypatch.setitem(sys.modules, module, types.SimpleNamespace(**names))
    spec = importlib.util.spec_from_file_location(name.replace('.', '_'), LAUNCH / name)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run_launch(module, **arguments: str) -> list[Recorded]:
    """Return the actions the launch's OpaqueFunction returns for ``arguments``.

    ``arguments`` are over the defaults. First the declared arguments, by name, as the
    launch declared them.
    """
    actions = module.generate_launch_description().args[0]
    declared = {a.args[0]: a.kwargs for a in actions if type(a).__name__ ==
                'DeclareLaunchArgument'}
    context = {name: kwargs['default_value'] for name, kwargs in declared.items()} | arguments
    opaque = next(a for a in actions if type(a).__name__ == 'OpaqueFunction')
    return declared, opaque.kwargs['function'](context)


def test_launch_sim_succeeds_choosing_bus_simulator_or_fallback(monkeypatch):
    module = load_launch(monkeypatch, 'omniball.launch.py')

    def driver_overrides(**arguments: str) -> dict[str, object]:
        _, nodes = run_launch(module, **arguments)
        driver = next(n for n in nodes if n.kwargs['name'] == 'driver_node')
        return driver.kwargs['parameters'][1]
    declared, _ = run_launch(module)
    assert declared['sim']['default_value'] == 'auto'
    assert declared['sim']['choices'] == ['auto', 'true', 'false']
    # auto: the bus, falling back loudly; true: the simulator's interface; false: the bus
    # only. The channel is the launch's in each; on a bus the controller is a process of
    # its own, its control thread SCHED_FIFO 50 where allowed.
    on_a_bus = {'control_process': True, 'control_thread_priority': 50}
    assert driver_overrides() == {'can_channel': 'can0', 'fallback_to_sim': True, **on_a_bus}
    assert driver_overrides(sim='true') == {'can_channel': 'can0', 'can_interface': 'virtual'}
    assert driver_overrides(sim='false', can_channel='can1') == {
        'can_channel': 'can1', 'fallback_to_sim': False, **on_a_bus}


def test_multi_launch_succeeds_with_three_simulated_robots_and_no_channel(monkeypatch):
    module = load_launch(monkeypatch, 'omniball_multi.launch.py')
    declared, includes = run_launch(module, robots='r1,r2,r3', sim='true')
    assert declared['sim']['default_value'] == 'auto'
    arguments = [dict(include.kwargs['launch_arguments']) for include in includes]
    assert [a['namespace'] for a in arguments] == ['r1', 'r2', 'r3']
    assert all(a['sim'] == 'true' for a in arguments)
    # On the bus, each robot needs its channel: two for three robots is refused.
    with pytest.raises(ValueError, match='names 2 channels for 3 robots'):
        run_launch(module, robots='r1,r2,r3', sim='false')
    _, includes = run_launch(module, robots='left,right', sim='false')
    assert [dict(i.kwargs['launch_arguments'])['can_channel'] for i in includes] == \
        ['can0', 'can1']
