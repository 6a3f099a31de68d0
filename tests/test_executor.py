"""CachedWaitSetExecutor: what rclpy's SingleThreadedExecutor does, the wait set kept.

CachedWaitSetExecutor (omniball_common.ros.cached_wait_set_executor) does what rclpy's
SingleThreadedExecutor does, with the wait set kept between waits. Each test runs with both
executors: the cached one must behave as rclpy's does. make_executor
(omniball_common.ros.executor) runs it only on the rclpy it was verified on, and the
suite runs on rclpy's own executor anywhere else.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from types import SimpleNamespace

import pytest
import rclpy
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import Int32
from std_srvs.srv import Trigger

from omniball_common.ros import executor as executor_choice
from omniball_common.ros.cached_wait_set_executor import CachedWaitSetExecutor
from omniball_common.ros.executor import (make_executor, reason_internals_differ,
                                          reason_unverified_version)
from support import Inbox, stop_process, wait_for

#: bringup as its executable runs it, but with no rclpy verified for the cached executor.
BRINGUP_ON_THE_STOCK_EXECUTOR = (
    'from omniball_common.ros import executor\n'
    'executor.VERIFIED_RCLPY = (0, 0)\n'
    'from omniball_driver.ros.bringup import main\n'
    'main()\n')


class Spun:
    """A context on the test's domain, one node, and the executor under test spinning it."""

    def __init__(self, domain_id: int, name: str, executor_class: type) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context)
        self.executor = executor_class(context=self.context)
        self.executor.add_node(self.node)
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._spin, name=f'spin-{name}', daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except BaseException as error:  # noqa: BLE001 - reported by the test
            if self.context.ok():
                self.error = error

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5.0)
        self.thread.join(timeout=5.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
        assert self.error is None, self.error


EXECUTORS = pytest.mark.parametrize('executor_class',
                                    [CachedWaitSetExecutor, SingleThreadedExecutor])


@pytest.fixture
def spun(domain_id, executor_class):
    made: list[Spun] = []

    def make(name: str) -> Spun:
        made.append(Spun(domain_id, name, executor_class))
        return made[-1]
    yield make
    for item in reversed(made):
        item.close()


@EXECUTORS
def test_executor_succeeds_dispatching_timers_subscriptions_and_services(spun):
    a = spun('dispatch')
    node = a.node
    received: list[int] = []
    node.create_subscription(Int32, 'numbers', lambda m: received.append(m.data),
                             QoSProfile(depth=50))
    publisher = node.create_publisher(Int32, 'numbers', QoSProfile(depth=50))
    ticks: list[float] = []
    node.create_timer(0.01, lambda: ticks.append(time.monotonic()))

    def answer(request, response):
        response.success, response.message = True, 'served'
        return response
    node.create_service(Trigger, 'serve', answer)
    client = node.create_client(Trigger, 'serve')
    wait_for(lambda: publisher.get_subscription_count() == 1, 10.0, 'the subscription')
    for number in range(20):
        publisher.publish(Int32(data=number))
    wait_for(lambda: len(received) == 20, 10.0, 'twenty messages')
    assert received == list(range(20))                # every one, in order, none twice
    wait_for(lambda: len(ticks) >= 10, 10.0, 'ten timer ticks')
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(Trigger.Request())
    wait_for(future.done, 10.0, 'the service response')
    assert future.result().message == 'served'


@EXECUTORS
def test_executor_succeeds_replacing_a_subscription_with_another_type(spun):
    # cmd_vel_node's switch from Twist to TwistStamped: one DDS participant cannot hold the
    # topic with both types, so the old subscription must really be gone when the new one
    # is created in the same callback.
    a = spun('replacing')
    node = a.node
    stamped: list[TwistStamped] = []
    old = node.create_subscription(Twist, 'cmd_vel', lambda m: None, QoSProfile(depth=10))
    swapped = threading.Event()

    def swap() -> None:
        if swapped.is_set():
            return
        node.destroy_subscription(old)
        node.create_subscription(TwistStamped, 'cmd_vel', stamped.append, QoSProfile(depth=10))
        swapped.set()
    node.create_timer(0.05, swap)
    b = spun('sender')
    publisher = b.node.create_publisher(TwistStamped, 'cmd_vel', QoSProfile(depth=10))
    wait_for(swapped.is_set, 10.0, 'the swap')
    wait_for(lambda: publisher.get_subscription_count() == 1, 10.0, 'the new subscription')
    msg = TwistStamped()
    msg.twist.linear.x = 0.25
    publisher.publish(msg)
    wait_for(lambda: len(stamped) == 1, 10.0, 'the TwistStamped')
    assert stamped[0].twist.linear.x == 0.25


@EXECUTORS
def test_executor_succeeds_running_a_coroutine_that_awaits_a_service(spun):
    # A coroutine callback stays a task in progress while it awaits; its group is busy
    # meanwhile, so its timer must not run again until it is done. The service and the
    # client's response run in another group, free to run while the timer's awaits.
    a = spun('coroutine')
    node = a.node
    other = ReentrantCallbackGroup()

    def answer(request, response):
        response.message = 'ok'
        return response
    node.create_service(Trigger, 'serve', answer, callback_group=other)
    client = node.create_client(Trigger, 'serve', callback_group=other)
    results: list[str] = []
    overlapping = []
    running = threading.Event()

    async def tick() -> None:
        if running.is_set():
            overlapping.append(True)
        running.set()
        response = await client.call_async(Trigger.Request())
        results.append(response.message)
        running.clear()
    assert client.wait_for_service(timeout_sec=10.0)
    node.create_timer(0.01, tick)
    wait_for(lambda: len(results) >= 5, 10.0, 'five awaited responses')
    assert set(results) == {'ok'} and not overlapping


@EXECUTORS
def test_executor_succeeds_alternating_an_exclusive_group_waiting_once_a_message(
        spun, executor_class):
    # Two subscriptions in one mutually exclusive group, fed in turn, one message at a time:
    # each callback runs once the group is free again. rclpy's executor triggers its guard
    # condition after every callback so that a wait gathers again, which makes its next
    # wait return with nothing to do; the cached one gathers before every wait anyway and
    # waits once a message (20 here; 40 with the guard's empty waits).
    a = spun('exclusive')
    group = MutuallyExclusiveCallbackGroup()
    received: list[int] = []
    for topic in ('left', 'right'):
        a.node.create_subscription(Int32, topic, lambda m: received.append(m.data),
                                   QoSProfile(depth=10), callback_group=group)
    b = spun('feeder')
    publishers = [b.node.create_publisher(Int32, topic, QoSProfile(depth=10))
                  for topic in ('left', 'right')]
    for publisher in publishers:
        wait_for(lambda: publisher.get_subscription_count() == 1, 10.0, 'the subscriptions')
    waits = []
    if executor_class is CachedWaitSetExecutor:
        uncounted = a.executor._wait

        def counted(*args):
            waits.append(time.monotonic())
            return uncounted(*args)
        a.executor._wait = counted
    for number in range(20):
        publishers[number % 2].publish(Int32(data=number))
        wait_for(lambda: len(received) == number + 1, 10.0, f'message {number}')
    assert received == list(range(20))
    if executor_class is CachedWaitSetExecutor:
        # A DDS reader may wake a wait twice for one message: 5 waits of margin.
        assert len(waits) <= 25, len(waits)


@EXECUTORS
def test_executor_succeeds_shutting_down_from_another_thread(domain_id, executor_class):
    a = Spun(domain_id, 'stopping', executor_class)
    counted: list[int] = []
    a.node.create_timer(0.01, lambda: counted.append(1))
    wait_for(lambda: len(counted) >= 3, 10.0, 'the timer running')
    assert a.executor.shutdown(timeout_sec=5.0)
    a.thread.join(timeout=5.0)
    assert not a.thread.is_alive()                 # spin returned
    a.node.destroy_node()
    rclpy.shutdown(context=a.context)
    assert a.error is None


@EXECUTORS
def test_executor_succeeds_spinning_once_with_a_timeout(domain_id, executor_class):
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        node = Node('once', context=context)
        executor = executor_class(context=context)
        executor.add_node(node)
        start = time.monotonic()
        executor.spin_once(timeout_sec=0.2)           # nothing to do: waits, returns
        assert time.monotonic() - start >= 0.15
        fired: list[int] = []
        node.create_timer(0.01, lambda: fired.append(1))
        deadline = time.monotonic() + 5.0
        while not fired and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert fired
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_make_executor_succeeds_choosing_the_cached_executor_on_this_rclpy(domain_id):
    rclpy.init(domain_id=domain_id)
    try:
        executor = make_executor()
        assert isinstance(executor, CachedWaitSetExecutor)   # rclpy 7.1 has the internals
        executor.shutdown()
    finally:
        rclpy.shutdown()


def test_version_check_fails_for_any_release_but_the_verified_one():
    assert reason_unverified_version(('7.1.5', '7.1.6')) is None     # the PyPI build's two
    assert reason_unverified_version(('8.0.0',)) == 'rclpy 8.0.0 is not the verified 7.1.x'
    assert reason_unverified_version(('7.1.6', '7.2.0')) == \
        'rclpy 7.2.0 is not the verified 7.1.x'
    assert 'unknown' in reason_unverified_version(())


def test_self_test_fails_for_a_missing_or_reshaped_internal(domain_id, monkeypatch):
    rclpy.init(domain_id=domain_id)
    executor = CachedWaitSetExecutor()
    try:
        assert reason_internals_differ(executor) is None
        with monkeypatch.context() as patch:
            patch.delattr(Executor, '_take_waitable')
            assert reason_internals_differ(executor) == \
                "rclpy's Executor has no method _take_waitable"
        with monkeypatch.context() as patch:
            patch.setattr(Executor, '_make_handler', lambda self, entity, node: None)
            assert reason_internals_differ(executor) == \
                "Executor._make_handler takes ('entity', 'node'), not " \
                "('entity', 'node', 'take_from_wait_list')"
        with monkeypatch.context() as patch:
            patch.setattr(executor, '_tasks', {})
            assert reason_internals_differ(executor) == 'Executor._tasks is dict, not list'
        with monkeypatch.context() as patch:
            patch.setattr(executor, '_work_tracker', None)
            assert reason_internals_differ(executor) == \
                'Executor._work_tracker is no context manager'
        with monkeypatch.context() as patch:
            patch.setattr(executor_choice, 'rclpy_implementation',
                          SimpleNamespace(WaitSet=object))
            assert reason_internals_differ(executor).startswith(
                "rclpy's WaitSet lacks clear_entities, add_subscription")
    finally:
        executor.shutdown()
        rclpy.shutdown()


def test_make_executor_succeeds_falling_back_with_one_info_line(domain_id, monkeypatch,
                                                                capfd):
    monkeypatch.setattr(executor_choice, 'installed_rclpy_versions', lambda: ('8.0.0',))
    rclpy.init(domain_id=domain_id)
    try:
        executor = make_executor()
        assert type(executor) is SingleThreadedExecutor
        executor.shutdown()
        monkeypatch.setattr(executor_choice, 'installed_rclpy_versions', lambda: ('7.1.6',))
        monkeypatch.delattr(Executor, '_take_waitable')
        executor = make_executor()
        assert type(executor) is SingleThreadedExecutor
        executor.shutdown()
    finally:
        rclpy.shutdown()
    lines = [line for line in capfd.readouterr().err.splitlines() if 'omniball.executor' in line]
    assert len(lines) == 2, lines
    assert '[INFO]' in lines[0] and "rclpy 8.0.0 is not the verified 7.1.x: running rclpy's " \
        'SingleThreadedExecutor' in lines[0]
    assert "rclpy's Executor has no method _take_waitable: running rclpy's " \
        'SingleThreadedExecutor' in lines[1]


#: A process as every omniball executable runs (run_nodes), reporting its switch interval.
SWITCH_INTERVAL_REPORTER = (
    'import sys\n'
    'from rclpy.node import Node\n'
    'from rclpy.task import Future\n'
    'from omniball_common.ros.process import run_nodes\n'
    'class Reporter(Node):\n'
    '    def __init__(self):\n'
    '        super().__init__("reporter")\n'
    '        self.finished = Future()\n'
    '        self.create_timer(0.01, self.report)\n'
    '    def report(self):\n'
    '        if not self.finished.done():\n'
    '            print(f"switch interval {sys.getswitchinterval()}", flush=True)\n'
    '            self.finished.set_result(True)\n'
    'run_nodes([Reporter])\n')


def test_run_nodes_succeeds_giving_its_process_a_half_millisecond_switch_interval(ros):
    # CPython's default is 5 ms; doc/benchmarks.md's Twist → RPDO1 figures are with 0.5 ms.
    result = subprocess.run([sys.executable, '-c', SWITCH_INTERVAL_REPORTER], env=ros.env(),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'switch interval 0.0005' in result.stdout, result.stdout + result.stderr


def test_bringup_succeeds_driving_on_the_stock_executor(ros):
    process = subprocess.Popen([sys.executable, '-c', BRINGUP_ON_THE_STOCK_EXECUTOR],
                               env=ros.env(), stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    try:
        probe = ros.node('probe')
        cmd_vel = probe.create_publisher(Twist, 'cmd_vel', 10)
        odom = Inbox(probe, Odometry, 'odom')
        forward = Twist()
        forward.linear.x = 0.2

        def moved(messages: list) -> bool:
            cmd_vel.publish(forward)        # kept fresh until the drives are enabled
            return bool(messages) and messages[-1].pose.pose.position.x > 0.05
        # Twist → cmd_vel_node → driver_node → the simulator → joint_states →
        # dynamics_node → odom: every node of the suite on rclpy's own executor.
        odom.wait_for(moved, 60.0, 'odometry 5 cm ahead')
    finally:
        output = stop_process(process)
    assert process.returncode == 0, output
    assert "running rclpy's SingleThreadedExecutor" in output, output
    assert 'SWITCH ON DISABLED, node 0x02 SWITCH ON DISABLED; bus closed' in output
