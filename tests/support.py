"""Helpers for tests that talk to real rclpy nodes over DDS on loopback, or to CAN buses.

Every ROS test gets its own ROS_DOMAIN_ID, reserved with an exclusive lock file so that
concurrent test runs on one machine (two checkouts, CI beside a developer) never share a
domain. Waits are bounded and driven by events (a message arriving, a condition turning
true), never by sleeping for a guessed time: :func:`wait_for` is the one wait, and
:class:`Inbox` (ROS messages) and :class:`FrameRecorder` (CAN frames) the one recorder of
each kind.
"""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable

import can
import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

LOCK_DIR = Path('/tmp/omniball-ros-domains')
#: Domain 0 is left to interactive use (`make run`); ids above 101 collide with ephemeral
#: ports in Fast DDS's default port mapping.
DOMAIN_IDS = range(1, 101)
REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent


class DomainLease:
    """An exclusive ROS_DOMAIN_ID for the lifetime of the object."""

    def __init__(self) -> None:
        LOCK_DIR.mkdir(exist_ok=True)
        start = os.getpid() % len(DOMAIN_IDS)
        for offset in range(len(DOMAIN_IDS)):
            domain = DOMAIN_IDS[(start + offset) % len(DOMAIN_IDS)]
            handle = open(LOCK_DIR / f'{domain}.lock', 'w')
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                handle.close()
                continue
            self.domain_id = domain
            self._handle = handle
            return
        raise RuntimeError('every ROS domain id in 1..100 is taken by another test run')

    def release(self) -> None:
        fcntl.flock(self._handle, fcntl.LOCK_UN)
        self._handle.close()


def wait_for(condition: Callable[[], bool], timeout: float, what: str,
             poll: threading.Event | None = None) -> None:
    """Wait until ``condition()`` holds; fail with ``what`` after ``timeout`` seconds.

    ``poll`` is an event set whenever the inputs of the condition change (a message came
    in); without one the condition is re-checked every millisecond.
    """
    deadline = time.monotonic() + timeout
    while not condition():
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise AssertionError(f'timed out after {timeout} s waiting for {what}')
        if poll is not None:
            poll.wait(min(remaining, 0.05))
            poll.clear()
        else:
            time.sleep(0.001)


def status_values(messages: list, suffix: str) -> dict[str, object]:
    """Return the newest /diagnostics status whose name ends in ``suffix`` among ``messages``.

    ``messages`` are DiagnosticArray. Returned: its values, and '_level' and '_message';
    {} when there is none.
    """
    for array in reversed(messages):
        for status in array.status:
            if status.name.endswith(suffix):
                return {kv.key: kv.value for kv in status.values} | {
                    '_level': status.level, '_message': status.message}
    return {}


class FrameRecorder(can.Listener):
    """Every CAN frame heard, with its monotonic arrival time.

    Given a virtual ``channel``, it listens on a bus of its own (:meth:`close` ends it);
    without one, it is a listener to hand to a notifier or to a canopen Network.
    """

    def __init__(self, channel: str | None = None) -> None:
        self.frames: list[tuple[float, can.Message]] = []
        self.arrived = threading.Event()
        self._lock = threading.Lock()
        self._notifier: can.Notifier | None = None
        if channel is not None:
            bus = can.Bus(interface='virtual', channel=channel, receive_own_messages=False)
            self._notifier = can.Notifier(bus, [self], timeout=0.1)

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            self.frames.append((time.monotonic(), msg))
        self.arrived.set()

    def count(self) -> int:
        with self._lock:
            return len(self.frames)

    def since(self, start: float) -> list[tuple[float, can.Message]]:
        """(arrival, frame) of every frame from monotonic time ``start`` on, in bus order."""
        with self._lock:
            return [(t, m) for t, m in self.frames if t >= start]

    def matching(self, can_id: int, since: float = 0.0) -> list[can.Message]:
        """Return the frames with ``can_id`` that arrived from monotonic time ``since`` on."""
        with self._lock:
            return [m for t, m in self.frames if m.arbitration_id == can_id and t >= since]

    def sent(self, can_id: int, since: float = 0.0) -> list[tuple[float, can.Message]]:
        """Return (when it was sent, frame) of every frame with ``can_id`` sent from ``since`` on.

        ``since`` is monotonic. By the stamp the virtual bus gives a frame as it is sent, not
        by when this recorder's thread got to it, which a loaded machine can delay.
        """
        offset = time.monotonic() - time.time()
        with self._lock:
            frames = [(m.timestamp + offset, m) for _, m in self.frames
                      if m.arbitration_id == can_id]
        return [(sent, m) for sent, m in frames if sent >= since]

    def wait_for(self, can_id: int, predicate: Callable[[can.Message], bool] = lambda m: True,
                 since: float = 0.0, timeout: float = 10.0, what: str = '') -> can.Message:
        """Return the first frame with ``can_id`` matching ``predicate``, at or after ``since``.

        The first frame arrived at or after ``since``.
        """
        found: list[can.Message] = []

        def arrived() -> bool:
            with self._lock:
                first = next((m for t, m in self.frames if t >= since and
                              m.arbitration_id == can_id and predicate(m)), None)
            if first is not None:
                found.append(first)
            return first is not None
        wait_for(arrived, timeout, f'frame 0x{can_id:03X} {what}', self.arrived)
        return found[0]

    def close(self) -> None:
        """Stop listening on the recorder's own bus, if it has one."""
        if self._notifier is not None:
            self._notifier.stop(timeout=5.0)
            self._notifier.bus.shutdown()


def stamp_seconds(msg) -> float:
    """Return a message's header stamp [s] (ROS time: the system clock here)."""
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


# What every node's /rosout publisher offers (rcl's rosout default): reliable, and the last
# 1000 entries kept for late subscribers. A probe subscribing with it gets a line a node
# logged before discovery matched the two, which a volatile subscription silently misses.
ROSOUT_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


class Inbox:
    """Every message received on one topic, with its monotonic arrival time."""

    def __init__(self, node: Node, msg_type: type, topic: str,
                 qos: QoSProfile | int = 10) -> None:
        self.messages: list = []
        self.times: list[float] = []
        self._lock = threading.Lock()
        self.arrived = threading.Event()
        self.subscription = node.create_subscription(msg_type, topic, self._store, qos)

    def _store(self, msg: object) -> None:
        with self._lock:
            self.messages.append(msg)
            self.times.append(time.monotonic())
        self.arrived.set()

    def __len__(self) -> int:
        with self._lock:
            return len(self.messages)

    def last(self):
        with self._lock:
            return self.messages[-1] if self.messages else None

    def since(self, start: float) -> list:
        """Messages that arrived at or after monotonic time ``start``."""
        with self._lock:
            return [m for m, t in zip(self.messages, self.times) if t >= start]

    def wait_for(self, condition: Callable[[list], bool], timeout: float, what: str) -> None:
        """Wait until ``condition(messages)`` holds."""
        def check() -> bool:
            with self._lock:
                return condition(list(self.messages))
        wait_for(check, timeout, what, self.arrived)


class SpunContext:
    """One rclpy context and the thread spinning its nodes on an executor.

    The context is one DDS participant, as one process has; the thread is named ``name``,
    and the executor is of ``executor_class``.
    """

    def __init__(self, domain_id: int, name: str,
                 executor_class: type = SingleThreadedExecutor) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.executor = executor_class(context=self.context)
        self.nodes: list[Node] = []
        self._thread = threading.Thread(target=self._spin, name=name, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 - the executor ends when the context shuts down
            if self.context.ok():
                raise

    def add(self, node: Node) -> Node:
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def close(self) -> None:
        # The spinning thread ends first: a callback it is still running must not meet a
        # node destroyed under it (InvalidHandle in a publish).
        self.executor.shutdown(timeout_sec=5.0)
        self._thread.join(timeout=5.0)
        for node in self.nodes:
            node.destroy_node()
        rclpy.shutdown(context=self.context)


class RosHarness:
    """Private rclpy contexts on a leased domain, each spun by a background thread.

    Nodes under test live in ``context``; the test's own publishers and subscriptions
    (``node()``) live in a second context, a separate DDS participant as a separate
    process would be. That matters: one participant cannot hold one topic name with two
    message types, which a Twist-vs-TwistStamped test needs.

    :param executor_class: what spins the nodes under test; the probe's is rclpy's own.
    """

    def __init__(self, domain_id: int, executor_class: type = SingleThreadedExecutor) -> None:
        self.domain_id = domain_id
        self._system = SpunContext(domain_id, 'test-system-executor', executor_class)
        self._probe = SpunContext(domain_id, 'test-probe-executor')
        self.context = self._system.context

    def add(self, node: Node) -> Node:
        """Spin ``node`` (created with ``context=harness.context``)."""
        return self._system.add(node)

    def node(self, name: str) -> Node:
        """Return a plain node for the test's publishers and subscriptions.

        The node is in its own participant.
        """
        return self._probe.add(Node(name, context=self._probe.context))

    def env(self) -> dict[str, str]:
        """Environment for a node started as a separate process on this harness's domain."""
        env = dict(os.environ)
        env['ROS_DOMAIN_ID'] = str(self.domain_id)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env['PYTHONUNBUFFERED'] = '1'
        return env

    def wait_for_subscribers(self, publisher, count: int = 1, timeout: float = 10.0) -> None:
        wait_for(lambda: publisher.get_subscription_count() >= count, timeout,
                 f'{count} subscriber(s) on {publisher.topic_name}')

    def wait_for_delivery(self, topic: str, timeout: float = 10.0) -> None:
        """Wait until every publisher the nodes under test have on ``topic`` has matched a reader.

        Seeing a node's publisher from the probe is not enough: discovery runs both ways
        independently, and a message sent before the writer matched is lost.
        """
        def matched() -> bool:
            writers = [publisher for node in self._system.nodes for publisher in node.publishers
                       if publisher.topic_name == topic]
            return bool(writers) and all(w.get_subscription_count() > 0 for w in writers)
        wait_for(matched, timeout, f'the nodes\' publishers on {topic} to match a reader')

    def wait_for_publishers(self, subscription, count: int = 1, timeout: float = 10.0) -> None:
        wait_for(lambda: subscription.get_publisher_count() >= count, timeout,
                 f'{count} publisher(s) on {subscription.topic_name}')

    def close(self) -> None:
        for node in self._system.nodes:
            stop = getattr(node, 'stop_safely', None)
            if stop is not None:
                stop()
        self._probe.close()
        self._system.close()


def set_parameter_over_dds(probe: Node, node_name: str, name: str, value: ParameterValue):
    """One ``ros2 param set``: the SetParameters service of ``node_name``, its result."""
    client = probe.create_client(SetParameters, f'{node_name}/set_parameters')
    try:
        assert client.wait_for_service(timeout_sec=10.0), f'no {node_name}/set_parameters'
        future = client.call_async(SetParameters.Request(
            parameters=[ParameterMsg(name=name, value=value)]))
        wait_for(future.done, 10.0, f'set_parameters {name} on {node_name}')
        return future.result().results[0]
    finally:
        probe.destroy_client(client)


def start_executable(name: str, args: list[str], env: dict[str, str]) -> subprocess.Popen:
    """Start one of the package executables from the venv, its output captured."""
    return subprocess.Popen([str(VENV_BIN / name), *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def stop_process(process: subprocess.Popen, timeout: float = 10.0) -> str:
    """SIGINT (as Ctrl-C and ros2 launch do), then the output; kill if it hangs."""
    if process.poll() is None:
        process.send_signal(2)
    try:
        output, _ = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        output, _ = process.communicate()
        raise AssertionError(f'{process.args[0]} ignored SIGINT for {timeout} s:\n{output}')
    return output
