"""Messages between nodes of one process handed over directly, DDS kept for everyone else.

As rclcpp's intra-process delivery does, while every topic stays published over DDS for
everyone else.

Without it, a message that bringup's nodes pass to one another (roller_setpoints,
joint_states, feedforward_torque, odom) is serialised, carried by DDS, found by the
executor in a wait of its own and deserialised again: a second DDS hop on the way from a
Twist to the bus, and the executor's bookkeeping around each take was the largest cost of
the suite at rest (doc/benchmarks.md, "where the time goes").

An :class:`IntraProcessPublisher` publishes each message over DDS, then hands the same
object to every :class:`IntraProcessSubscription` of its topic (the resolved name, so
namespaces and remapping decide as they do in DDS) and type in its context:

- in the thread that spins the subscription's executor, by calling the callback at once
  (the executor runs one callback at a time, and the one running is the publisher's);
- from any other thread (the driver publishes joint_states from its CAN receive thread),
  through a guard condition in the subscription's callback group, so the callback still
  runs on its executor; at most ``depth`` messages wait, the oldest dropped first, as the
  DDS reader's KEEP_LAST history would. The guard condition is marked triggered for the
  executor too, as rmw can lose its trigger (:meth:`IntraProcessSubscription.hand_over`).

No message is taken twice. While every publisher of the topic is an intra-process one of
the same context, an executor that can
(:class:`~omniball_common.ros.cached_wait_set_executor.CachedWaitSetExecutor`) leaves
the subscription and its QoS events out of its wait set, and the DDS copies are never
taken. Each node checks its subscriptions every :data:`PUBLISHER_CHECK_PERIOD` (the events
cannot tell: Fast DDS wakes the wait for every event of a reader holding untaken data, so
they must be left out too); the first other publisher (``ros2 topic pub``, a node of
another process) brings the subscription back within that period, its messages kept
meanwhile in the reader's history. From then on, the DDS copies of messages already handed
over are recognised (same stamp, same fields) and dropped, and every other message is
delivered. (So are they when a wait with a timeout, ``spin_once(t)``, takes rclpy's own
path, which leaves nothing out.)

What it asks of the code around it: a publisher does not change a message after publishing
it (the subscriptions hold that object), a callback does not change what it is given, the
messages have a header, and the QoS is the default reliable, volatile KEEP_LAST.
"""

from __future__ import annotations

import array
import math
import threading
import weakref
from collections import deque
from typing import Any, Callable, Generic, TypeVar

import numpy as np

from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.qos import QoSProfile

Message = TypeVar('Message')

#: Messages handed over that each subscription remembers, to know their DDS copies. A copy
#: can still be on its way while DDS lags behind the publisher; 100 is a second of
#: joint_states, far more than any reader history (10) holds.
HANDED_OVER_MEMORY = 100
#: How often a node checks whether its intra-process subscriptions have other publishers [s].
PUBLISHER_CHECK_PERIOD = 0.1


def _same_message(a: Any, b: Any) -> bool:
    """Check field by field equality in which NaN equals NaN.

    NaN equals NaN because the driver reports an effort it cannot measure as NaN. Not by
    serialised bytes: rclpy's serialize_message returns its whole buffer, whose tail past
    the message is not cleared.
    """
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):   # fixed-size arrays
        return np.array_equal(a, b, equal_nan=True)
    if a == b:
        return True
    if hasattr(a, 'get_fields_and_field_types'):
        return type(a) is type(b) and all(_same_message(getattr(a, name), getattr(b, name))
                                          for name in a.get_fields_and_field_types())
    if isinstance(a, float) and isinstance(b, float):
        return math.isnan(a) and math.isnan(b)
    if isinstance(a, (list, tuple, array.array)):
        return len(a) == len(b) and all(_same_message(x, y) for x, y in zip(a, b))
    return False


def _alive(entity: Any) -> bool:
    """Whether a publisher or subscription has not been destroyed."""
    try:
        with entity.handle:
            return True
    except InvalidHandle:
        return False


class _Topics:
    """The intra-process publishers and subscriptions of one context, by (topic, type).

    The lists are replaced, never changed in place, so a publisher in another thread
    iterates over one consistent tuple without a lock.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._publishers: dict[tuple, tuple[IntraProcessPublisher, ...]] = {}
        self._subscriptions: dict[tuple, tuple[IntraProcessSubscription, ...]] = {}

    def add_publisher(self, key: tuple, publisher: IntraProcessPublisher) -> None:
        with self._lock:
            self._publishers[key] = (*self._live_publishers(key), publisher)

    def add_subscription(self, key: tuple, subscription: IntraProcessSubscription) -> None:
        with self._lock:
            self._subscriptions[key] = (*self._subscriptions.get(key, ()), subscription)

    def remove_subscription(self, key: tuple, subscription: IntraProcessSubscription) -> None:
        with self._lock:
            self._subscriptions[key] = tuple(
                s for s in self._subscriptions.get(key, ()) if s is not subscription)

    def subscriptions(self, key: tuple) -> tuple[IntraProcessSubscription, ...]:
        return self._subscriptions.get(key, ())

    def live_publisher_count(self, key: tuple) -> int:
        with self._lock:
            live = self._publishers[key] = self._live_publishers(key)
            return len(live)

    def _live_publishers(self, key: tuple) -> tuple[IntraProcessPublisher, ...]:
        return tuple(p for p in self._publishers.get(key, ()) if _alive(p.publisher))


_TOPICS_ATTRIBUTE = '_omniball_intra_process_topics'
_TOPICS_LOCK = threading.Lock()


def _topics_of(context: Context) -> _Topics:
    """Return the context's registry, kept on the context itself.

    A table keyed by context would keep every context alive, since its entries refer back to
    their nodes.
    """
    with _TOPICS_LOCK:
        topics = getattr(context, _TOPICS_ATTRIBUTE, None)
        if topics is None:
            topics = _Topics()
            setattr(context, _TOPICS_ATTRIBUTE, topics)
        return topics


class IntraProcessPublisher(Generic[Message]):
    """A publisher whose messages also go straight to the intra-process subscriptions.

    :param enabled: False makes it an ordinary publisher (``use_intra_process_comms``).
    """

    def __init__(self, node: Node, msg_type: type, topic: str, qos: QoSProfile,
                 enabled: bool = True) -> None:
        self.publisher = node.create_publisher(msg_type, topic, qos)
        self.topic_name = self.publisher.topic_name
        self._key = (self.topic_name, msg_type)
        self._topics = _topics_of(node.context) if enabled else None
        if self._topics is not None:
            self._topics.add_publisher(self._key, self)

    def publish(self, msg: Message) -> None:
        """Publish over DDS, then hand ``msg`` to the subscriptions in this process.

        The caller gives ``msg`` away: it must not change it afterwards.
        """
        if self._topics is None:
            self.publisher.publish(msg)
            return
        subscriptions = self._topics.subscriptions(self._key)
        for subscription in subscriptions:
            # Before DDS has it: its copy may be taken in another thread at once.
            subscription.remember(msg)
        self.publisher.publish(msg)
        for subscription in subscriptions:
            subscription.hand_over(msg)

    def get_subscription_count(self) -> int:
        return self.publisher.get_subscription_count()

    def wait_for_all_acked(self, *args: Any) -> bool:
        return self.publisher.wait_for_all_acked(*args)


class IntraProcessSubscription(Generic[Message]):
    """A subscription taking messages handed over in this process, over DDS only others'.

    Over DDS it takes only the messages of other publishers.

    :param enabled: False makes it an ordinary subscription (``use_intra_process_comms``).
    """

    def __init__(self, node: Node, msg_type: type, topic: str,
                 callback: Callable[[Message], None], qos: QoSProfile,
                 enabled: bool = True) -> None:
        if not enabled:
            self.subscription = node.create_subscription(msg_type, topic, callback, qos)
            return
        self._node = node
        self._callback = callback
        self._handed_over: deque = deque(maxlen=HANDED_OVER_MEMORY)
        self._waiting: deque = deque(maxlen=qos.depth)
        self.subscription = node.create_subscription(msg_type, topic, self._on_dds_message,
                                                     qos)
        self._key = (self.subscription.topic_name, msg_type)
        self._topics = _topics_of(node.context)
        self._guard = node.create_guard_condition(
            self._on_waiting, callback_group=self.subscription.callback_group)
        self._topics.add_subscription(self._key, self)
        _watch_of(node).subscriptions.append(self)

    def remember(self, msg: Message) -> None:
        """From the publisher's thread, before it publishes ``msg`` over DDS.

        The copy that DDS brings is to be dropped.
        """
        self._handed_over.append(msg)

    def hand_over(self, msg: Message) -> None:
        """From the publisher's thread, after :meth:`remember`.

        Deliver now or, from another thread, through the executor.
        """
        executor = self._node.executor
        if threading.get_ident() == getattr(executor, 'spinning_thread', None):
            self._deliver(msg)
        else:
            self._waiting.append(msg)
            # Marked as an executor marks a guard condition its wait found triggered, before
            # the trigger: rmw_fastrtps (Jazzy) loses a trigger that lands while a wait returns
            # (rmw_wait reads the guard condition untriggered, then clears it), and no next
            # message may come to trigger it again. Both executors run a marked guard
            # condition's callback after every wait, and trigger it again before the next.
            self._guard._executor_triggered = True
            try:
                self._guard.trigger()
            except InvalidHandle:
                self._forget()

    def _forget(self) -> None:
        """Destroyed with its node: nothing is delivered to it any more."""
        self._waiting.clear()
        self._topics.remove_subscription(self._key, self)

    def _on_waiting(self) -> None:
        while self._waiting:
            self._deliver(self._waiting.popleft())

    def _deliver(self, msg: Message) -> None:
        handle = self.subscription.handle
        try:
            handle.__enter__()
        except InvalidHandle:
            self._forget()
            return
        try:
            self._callback(msg)
        finally:
            handle.__exit__(None, None, None)

    def _on_dds_message(self, msg: Message) -> None:
        if not self._is_handed_over(msg):
            self._callback(msg)

    def _is_handed_over(self, msg: Message) -> bool:
        """Whether ``msg`` is the DDS copy of a message this subscription was handed."""
        stamp = msg.header.stamp
        return any(m.header.stamp == stamp and _same_message(m, msg)
                   for m in tuple(self._handed_over))

    def only_intra_process_publishers(self) -> bool:
        """Check whether every publisher of the topic is an intra-process one of this context.

        Every publisher: matched or only known to the graph (one of incompatible QoS too).

        :raises InvalidHandle: the subscription was destroyed.
        """
        ours = self._topics.live_publisher_count(self._key)
        return (self.subscription.get_publisher_count() == ours
                and self._node.count_publishers(self._key[0]) == ours)


class _PublisherWatch:
    """One node's check of its intra-process subscriptions.

    Each is left out of the executor's waits while only intra-process publishers publish its
    topic.
    """

    def __init__(self, node: Node) -> None:
        self.subscriptions: list[IntraProcessSubscription] = []
        self._node = weakref.ref(node)   # the node holds this
        node.create_timer(PUBLISHER_CHECK_PERIOD, self._check)

    def _check(self) -> None:
        node = self._node()
        leave_out = getattr(node.executor, 'leave_out', None) if node else None
        if leave_out is None:
            return
        for subscription in tuple(self.subscriptions):
            try:
                only_ours = subscription.only_intra_process_publishers()
            except InvalidHandle:
                self.subscriptions.remove(subscription)
                continue
            leave_out(subscription.subscription, only_ours)


_WATCH_ATTRIBUTE = '_omniball_publisher_watch'


def _watch_of(node: Node) -> _PublisherWatch:
    """Return the node's watch, made with its first intra-process subscription.

    It is made in the thread that creates the node's entities, like every entity, and kept on
    the node, as long as it.
    """
    watch = getattr(node, _WATCH_ATTRIBUTE, None)
    if watch is None:
        watch = _PublisherWatch(node)
        setattr(node, _WATCH_ATTRIBUTE, watch)
    return watch
