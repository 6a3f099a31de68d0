"""CachedWaitSetExecutor (omniball_kinematics.ros.executor): what rclpy's
SingleThreadedExecutor does, with the wait set kept between waits. Each test runs with both
executors: the cached one must behave as rclpy's does."""

from __future__ import annotations

import threading
import time

import pytest
import rclpy
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import Int32
from std_srvs.srv import Trigger

from omniball_kinematics.ros.executor import CachedWaitSetExecutor, make_executor
from support import wait_for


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
