"""Intra-process delivery (omniball_common.ros.intra_process) over real DDS.

Nodes of one context are handed each other's messages, once each, while the topic stays
published for other participants, and a publisher from elsewhere is heard again.
"""

from __future__ import annotations

import math
import threading

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

from omniball_common.ros.cached_wait_set_executor import CachedWaitSetExecutor
from omniball_common.ros.intra_process import (PUBLISHER_CHECK_PERIOD, IntraProcessPublisher,
                                               IntraProcessSubscription)
from support import SpunContext, wait_for

SPIN_THREAD = 'spin-intra-process'
QOS = QoSProfile(depth=10)


def stamped(seconds: int) -> JointState:
    # NaN as the driver reports an effort it cannot measure: a copy is still known as one.
    msg = JointState(name=['roller_1_joint'], velocity=[float(seconds)], effort=[math.nan])
    msg.header.stamp.sec = seconds
    return msg


def node(process: SpunContext, name: str, namespace: str = '') -> Node:
    return process.add(Node(name, namespace=namespace, context=process.context))


@pytest.fixture
def processes(domain_id):
    made: list[SpunContext] = []

    def make(executor_class: type = CachedWaitSetExecutor) -> SpunContext:
        made.append(SpunContext(domain_id, SPIN_THREAD, executor_class))
        return made[-1]
    yield make
    for process in reversed(made):
        process.close()


class Received:
    """What a callback was given, and in which thread."""

    def __init__(self) -> None:
        self.messages: list[JointState] = []
        self.threads: set[str] = set()
        self.arrived = threading.Event()

    def __call__(self, msg: JointState) -> None:
        self.messages.append(msg)
        self.threads.add(threading.current_thread().name)
        self.arrived.set()

    def stamps(self) -> list[int]:
        return [m.header.stamp.sec for m in self.messages]

    def wait_for_count(self, count: int, what: str) -> None:
        wait_for(lambda: len(self.messages) >= count, 10.0, what, self.arrived)


def publish_from_a_timer(node: Node, publisher, messages: list[JointState],
                         delivered_at_once: list[bool], received: Received) -> None:
    """Publish one message per 10 ms tick from the executor thread.

    Note whether the subscription's callback had run before publish() returned.
    """
    pending = iter(messages)

    def tick() -> None:
        msg = next(pending, None)
        if msg is None:
            timer.cancel()
            return
        before = len(received.messages)
        publisher.publish(msg)
        delivered_at_once.append(len(received.messages) == before + 1)
    timer = node.create_timer(0.01, tick)


def test_intra_process_succeeds_handing_over_each_message_once_while_dds_carries_it_out(
        processes):
    suite, outside = processes(), processes(SingleThreadedExecutor)
    publisher_node, subscriber_node = node(suite, 'talker'), node(suite, 'listener')
    received, seen_outside = Received(), Received()
    subscription = IntraProcessSubscription(subscriber_node, JointState, 'rollers', received,
                                            QOS)
    publisher = IntraProcessPublisher(publisher_node, JointState, 'rollers', QOS)
    echo = node(outside, 'echo').create_subscription(JointState, '/rollers', seen_outside, QOS)
    # Matched both ways: discovery runs in each direction on its own.
    wait_for(lambda: publisher.get_subscription_count() == 2 and echo.get_publisher_count() == 1,
             10.0, 'both readers matched')
    # Only the suite's own publisher: the reader is left out of the executor's waits.
    wait_for(lambda: suite.executor.leaves_out(subscription.subscription), 10.0,
             'the subscription left out of the waits')
    sent = [stamped(seconds) for seconds in range(1, 41)]
    at_once: list[bool] = []
    publish_from_a_timer(publisher_node, publisher, sent, at_once, received)
    received.wait_for_count(40, 'forty messages handed over')
    seen_outside.wait_for_count(40, 'forty messages over DDS in the other participant')
    # A last message after a few check periods: nothing more than the forty came meanwhile.
    wait_for(lambda: len(at_once) == 40, 10.0, 'the timer to publish all forty')
    threading.Event().wait(3 * PUBLISHER_CHECK_PERIOD)
    assert len(received.messages) == 40                        # no DDS copy taken as well
    assert all(got is put for got, put in zip(received.messages, sent))  # the very objects
    assert all(at_once)                                        # inside publish(), no wait
    assert received.threads == {SPIN_THREAD}
    assert seen_outside.stamps() == list(range(1, 41))         # still published for others


def test_intra_process_succeeds_delivering_on_the_executor_from_another_thread(processes):
    # The driver publishes joint_states from its CAN receive thread: the subscription's
    # callback must still run on its own executor's thread, each message once.
    suite = processes()
    publisher = IntraProcessPublisher(node(suite, 'talker'), JointState, 'rollers', QOS)
    received = Received()
    IntraProcessSubscription(node(suite, 'listener'), JointState, 'rollers', received, QOS)
    sent = [stamped(seconds) for seconds in range(1, 31)]

    def publish_all() -> None:
        for msg in sent:
            publisher.publish(msg)
            # One at a time: at most `depth` wait, as the reader's history would keep.
            wait_for(lambda: received.messages and received.messages[-1] is msg, 10.0,
                     'the message delivered', received.arrived)
    worker = threading.Thread(target=publish_all, name='can-receive-like')
    worker.start()
    worker.join(timeout=30.0)
    assert not worker.is_alive()
    threading.Event().wait(3 * PUBLISHER_CHECK_PERIOD)   # a DDS copy would have come by now
    assert [id(m) for m in received.messages] == [id(m) for m in sent]
    assert received.threads == {SPIN_THREAD}


def test_intra_process_succeeds_delivering_from_another_thread_when_rmw_loses_the_trigger(
        processes):
    # rmw_fastrtps (Jazzy) can reset a guard condition's trigger in a wait that returns for
    # something else without reporting it (rmw_wait reads it untriggered, then clears it), when
    # the trigger lands in between. The same state, made at will: the executor busy in a
    # callback, a message handed over from this thread, then its guard condition's trigger
    # taken by a wait set of the test's own, so that no wait of the executor reports it.
    suite = processes()
    talker, listener = node(suite, 'talker'), node(suite, 'listener')
    publisher = IntraProcessPublisher(talker, JointState, 'rollers', QOS)
    received = Received()
    IntraProcessSubscription(listener, JointState, 'rollers', received, QOS)
    [guard] = listener.guards
    busy, release = threading.Event(), threading.Event()

    def hold_the_executor() -> None:
        if not busy.is_set():
            busy.set()
            release.wait(10.0)
    talker.create_timer(0.01, hold_the_executor)
    try:
        assert busy.wait(10.0), 'the executor never ran the holding callback'
        msg = stamped(1)
        publisher.publish(msg)
        with guard.handle, suite.context.handle:
            wait_set = _rclpy.WaitSet(0, 1, 0, 0, 0, 0, suite.context.handle)
            wait_set.add_guard_condition(guard.handle)
            wait_set.wait(0)
            assert guard.handle.pointer in wait_set.get_ready_entities('guard_condition')
    finally:
        release.set()
    received.wait_for_count(1, 'the message whose trigger was lost')
    assert len(received.messages) == 1 and received.messages[0] is msg
    assert received.threads == {SPIN_THREAD}


def test_intra_process_succeeds_hearing_a_publisher_of_another_participant(processes):
    suite, other = processes(), processes(SingleThreadedExecutor)
    publisher_node = node(suite, 'talker')
    publisher = IntraProcessPublisher(publisher_node, JointState, 'rollers', QOS)
    received = Received()
    subscription = IntraProcessSubscription(node(suite, 'listener'), JointState, 'rollers',
                                            received, QOS)
    wait_for(lambda: suite.executor.leaves_out(subscription.subscription), 10.0,
             'the subscription left out of the waits')
    foreign_node = node(other, 'teleop_like')
    foreign = foreign_node.create_publisher(JointState, '/rollers', QOS)
    wait_for(lambda: not suite.executor.leaves_out(subscription.subscription), 10.0,
             'the subscription back in the waits')
    wait_for(lambda: foreign.get_subscription_count() == 1, 10.0, 'the foreign writer matched')
    # Both publish, interleaved: the suite's from its executor, the other from the test.
    local = [stamped(seconds) for seconds in range(1, 21)]
    at_once: list[bool] = []
    publish_from_a_timer(publisher_node, publisher, local, at_once, received)
    for seconds in range(101, 121):
        foreign.publish(stamped(seconds))
        threading.Event().wait(0.01)
    wait_for(lambda: sorted(received.stamps()) == [*range(1, 21), *range(101, 121)], 10.0,
             'every message of both publishers', received.arrived)
    threading.Event().wait(3 * PUBLISHER_CHECK_PERIOD)   # DDS copies of the suite's too
    assert sorted(received.stamps()) == [*range(1, 21), *range(101, 121)]   # each once
    handed = [m for m in received.messages if m.header.stamp.sec < 100]
    assert all(got is put for got, put in zip(handed, local))
    # An exact copy of a message handed over (a replayed bag, an echo) is taken for its DDS
    # copy; the next message of that publisher, arriving after it, is not.
    foreign.publish(local[0])
    foreign.publish(stamped(121))
    received.wait_for_count(41, 'the message after the copy')
    assert received.stamps()[-1] == 121 and len(received.messages) == 41
    # The other publisher gone, the DDS copies are left untaken again.
    foreign_node.destroy_publisher(foreign)
    wait_for(lambda: suite.executor.leaves_out(subscription.subscription), 10.0,
             'the subscription left out again')


def test_intra_process_succeeds_once_per_message_on_rclpys_own_executor(processes):
    # Where the cached executor does not run, nothing is left out of the waits: the DDS
    # copies are taken and recognised, and every callback still runs on the executor.
    suite = processes(SingleThreadedExecutor)
    publisher_node = node(suite, 'talker')
    publisher = IntraProcessPublisher(publisher_node, JointState, 'rollers', QOS)
    received = Received()
    IntraProcessSubscription(node(suite, 'listener'), JointState, 'rollers', received, QOS)
    wait_for(lambda: publisher.get_subscription_count() == 1, 10.0, 'the reader matched')
    sent = [stamped(seconds) for seconds in range(1, 31)]
    at_once: list[bool] = []
    publish_from_a_timer(publisher_node, publisher, sent, at_once, received)
    received.wait_for_count(30, 'thirty messages')
    wait_for(lambda: len(at_once) == 30, 10.0, 'the timer to publish all thirty')
    threading.Event().wait(3 * PUBLISHER_CHECK_PERIOD)
    assert received.stamps() == list(range(1, 31))
    assert all(got is put for got, put in zip(received.messages, sent))
    assert received.threads == {SPIN_THREAD}


def test_intra_process_succeeds_keeping_to_resolved_names_and_the_parameter(processes):
    suite = processes()
    robot1 = IntraProcessPublisher(node(suite, 'talker', '/robot1'), JointState, 'rollers', QOS)
    same_robot, other_robot, not_intra = Received(), Received(), Received()
    IntraProcessSubscription(node(suite, 'listener', '/robot1'), JointState, 'rollers',
                             same_robot, QOS)
    IntraProcessSubscription(node(suite, 'listener', '/robot2'), JointState, 'rollers',
                             other_robot, QOS)
    IntraProcessSubscription(node(suite, 'plain', '/robot1'), JointState, 'rollers', not_intra,
                             QOS, enabled=False)
    wait_for(lambda: robot1.get_subscription_count() == 2, 10.0, 'both /robot1 readers')
    msg = stamped(7)
    robot1.publish(msg)
    same_robot.wait_for_count(1, 'the /robot1 listener handed the message')
    not_intra.wait_for_count(1, 'the plain listener given it over DDS')
    threading.Event().wait(3 * PUBLISHER_CHECK_PERIOD)
    assert len(same_robot.messages) == 1 and same_robot.messages[0] is msg
    assert other_robot.messages == []
    # use_intra_process_comms false: the message, but DDS's own copy of it.
    assert not_intra.stamps() == [7] and not_intra.messages[0] is not msg


def test_intra_process_succeeds_forgetting_a_destroyed_subscriber(processes):
    suite = processes()
    publisher = IntraProcessPublisher(node(suite, 'talker'), JointState, 'rollers', QOS)
    listener = node(suite, 'listener')
    received = Received()
    IntraProcessSubscription(listener, JointState, 'rollers', received, QOS)
    publisher.publish(stamped(1))
    received.wait_for_count(1, 'the first message')
    suite.executor.remove_node(listener)
    suite.nodes.remove(listener)
    listener.destroy_node()
    publisher.publish(stamped(2))                # no callback of a destroyed node, no error
    threading.Event().wait(3 * PUBLISHER_CHECK_PERIOD)
    assert received.stamps() == [1]
