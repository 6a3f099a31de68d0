"""One DDS hop in one process.

``publish`` → the subscription's callback, the floor of every latency in the table.

A Twist publisher and a subscription on one node of a private context, its executor on a
thread of its own (as the nodes' executors are); each message carries its number in
``linear.z``, and the time from just before ``publish`` to the callback is one sample.
"""

from __future__ import annotations

import threading
import time

import rclpy
from geometry_msgs.msg import Twist
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from benchmarks import stats
from benchmarks.ros_probe import DomainLease, wait_until

RATE = 200.0


def run(messages: int) -> dict[str, object]:
    lease = DomainLease()
    context = Context()
    rclpy.init(args=[], context=context, domain_id=lease.domain_id)
    node = Node('omniball_dds_hop', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    sent: dict[int, float] = {}
    latencies: list[float] = []
    arrived = threading.Event()

    def received(msg: Twist) -> None:
        latencies.append(time.perf_counter() - sent[int(msg.linear.z)])
        arrived.set()
    node.create_subscription(Twist, 'omniball_hop', received, 10)
    publisher = node.create_publisher(Twist, 'omniball_hop', 10)
    spinner = threading.Thread(target=executor.spin, name='hop-executor', daemon=True)
    spinner.start()
    try:
        wait_until(lambda: publisher.get_subscription_count() > 0, 10.0, 'the subscription')
        message = Twist()
        due = time.monotonic()
        for number in range(messages):
            message.linear.z = float(number)
            sent[number] = time.perf_counter()
            publisher.publish(message)
            due += 1.0 / RATE
            time.sleep(max(0.0, due - time.monotonic()))   # pacing the stream
        wait_until(lambda: len(latencies) >= messages, 10.0, 'every message', arrived)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        lease.release()
    samples = [1e3 * latency for latency in latencies]
    return {'hop_ms': stats.summary(samples), 'samples_ms': samples}
