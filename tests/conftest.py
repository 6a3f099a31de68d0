"""Fixtures shared by the whole suite; see support.py for the helpers themselves."""

from __future__ import annotations

import os
import threading
import time

import pytest

# Before rclpy creates any context: DDS discovery stays on loopback (DESIGN §5).
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)

from support import DomainLease, RosHarness  # noqa: E402


@pytest.fixture
def domain_id():
    """A ROS_DOMAIN_ID no other test run on this machine is using."""
    lease = DomainLease()
    yield lease.domain_id
    lease.release()


@pytest.fixture
def ros(domain_id):
    """A running rclpy context on the test's own domain; nodes added to it are spun."""
    harness = RosHarness(domain_id)
    yield harness
    harness.close()


@pytest.fixture(autouse=True)
def no_leftover_threads():
    """Fail a test that leaves a thread of its own running (a node, bus or notifier)."""
    before = set(threading.enumerate())
    yield
    deadline = time.monotonic() + 5.0
    while True:
        left = [t for t in threading.enumerate() if t not in before and t.is_alive()]
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.01)
    assert not left, f'threads left running: {[t.name for t in left]}'
