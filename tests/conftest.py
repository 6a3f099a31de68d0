"""Fixtures shared by the whole suite; see support.py for the helpers themselves."""

from __future__ import annotations

import gc
import os
import threading

import pytest
from hypothesis import HealthCheck, settings

# Before rclpy creates any context: DDS discovery stays on loopback (DESIGN §5).
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)

from support import DomainLease, RosHarness, wait_for  # noqa: E402
# The controller rig's fixture, for the modules that drive a DriveController on emulated drives.
from controller_rig import rig  # noqa: E402,F401

# Hypothesis times each example (200 ms deadline) and its data generation: on a loaded machine
# both measure the machine, not the code, and fail as DeadlineExceeded, Flaky or too_slow.
settings.register_profile('omniball', deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile('omniball')


@pytest.fixture
def domain_id():
    """Yield a ROS_DOMAIN_ID no other test run on this machine is using."""
    lease = DomainLease()
    yield lease.domain_id
    lease.release()


@pytest.fixture
def ros(domain_id):
    """Yield a running rclpy context on the test's own domain; nodes added to it are spun."""
    harness = RosHarness(domain_id)
    yield harness
    harness.close()


@pytest.fixture(autouse=True)
def no_leftover_threads():
    """Fail a test that leaves a thread of its own running (a node, bus or notifier)."""
    before = set(threading.enumerate())
    yield

    def left() -> list[threading.Thread]:
        return [t for t in threading.enumerate() if t not in before and t.is_alive()]
    try:
        wait_for(lambda: not left(), 5.0, "the test's threads to end")
    except AssertionError:
        pytest.fail(f'threads left running: {[t.name for t in left()]}')


@pytest.fixture(autouse=True)
def short_gc_pauses():
    """Collect between tests, not during them, and keep what is alive out of the way.

    The emulated drives, the socketcand relay and the probes live in this process. Late in
    the full suite a generation-2 collection here took over 100 ms (gc.callbacks), longer
    on a loaded machine, and all threads stop for it: the drives then miss their master
    and the driver across the relay misses a drive, faults no real bus would show. A
    collection before each test, then gc.freeze(), leaves the collector only the test's own
    objects to scan; unfreezing after it lets the next collection free what died.
    """
    gc.collect()
    gc.freeze()
    yield
    gc.unfreeze()
