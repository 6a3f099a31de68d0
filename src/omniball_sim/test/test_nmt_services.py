"""NmtServices on its own.

Boot-up, heartbeat producer and consumers, node and life guarding, with canopen's NMT slave on a
virtual bus and a clock passed by hand.
"""

from __future__ import annotations

import struct
from collections import Counter

import pytest

from omniball_sim.firmware.nmt_services import NmtServices

HEARTBEAT = 0x700 + 1
MASTER = 0x05                      # the watched producer's node id
MASTER_HEARTBEAT = 0x700 + MASTER
HEARTBEAT_LOST = 0x8130


class Watch:
    """NmtServices on booted objects, recording what it reports."""

    def __init__(self, objects, bus) -> None:
        self.objects = objects
        self.rejected: Counter[str] = Counter()
        self.lost: list[int] = []
        self.heard: list[int] = []
        self.nmt = NmtServices(objects, bus.network, self.rejected,
                               master_lost=self.lost.append, master_heard=self.heard.append)

    def write(self, index: int, subindex: int, fmt: str, value: int) -> None:
        """Store a configuration value as an SDO download would, then configure."""
        self.objects.store(index, subindex, struct.pack('<' + fmt, value))
        self.nmt.configure()


@pytest.fixture
def watch(make_objects, bus):
    """Return generic objects with the producer heartbeat off (0x1017 = 0), PRE-OPERATIONAL."""
    watch = Watch(make_objects('generic'), bus)
    watch.write(0x1017, 0, 'H', 0)
    watch.nmt.announce_boot()
    bus.sent()
    return watch


def test_announce_boot_succeeds_with_bootup_then_heartbeat(make_objects, bus):
    watch = Watch(make_objects('generic'), bus)
    watch.nmt.configure()
    watch.nmt.announce_boot()
    try:
        # CiA 301: the boot-up message is the heartbeat COB-ID with one byte 0x00.
        assert bus.sent()[0] == (HEARTBEAT, b'\x00')
        assert watch.objects.nmt_state == 'PRE-OPERATIONAL'
        assert bus.other_end.recv(1.0).data == b'\x7f'   # 0x1017 = 100 ms: PRE-OPERATIONAL
    finally:
        watch.nmt.stop_heartbeat()
        watch.nmt.join_threads()


def test_announce_boot_succeeds_without_heartbeat_where_the_eds_lacks_0x1017(make_objects,
                                                                             bus):
    watch = Watch(make_objects('minimal'), bus)
    watch.nmt.announce_boot()
    assert bus.sent() == [(HEARTBEAT, b'\x00')]
    assert watch.objects.nmt_state == 'PRE-OPERATIONAL'


def test_heartbeat_consumer_succeeds_armed_by_the_first_heartbeat(watch):
    # Node 5 within 125 ms (times in binary fractions, so that "exactly" is exact).
    watch.write(0x1016, 1, 'I', MASTER << 16 | 125)
    assert watch.nmt.heartbeat_ids == {MASTER_HEARTBEAT}
    assert watch.nmt.consumes(MASTER_HEARTBEAT) and not watch.nmt.consumes(0x706)
    watch.nmt.service(100.0)
    assert watch.lost == []                               # never heard: not armed
    watch.nmt.on_heartbeat(MASTER_HEARTBEAT, b'\x05', 10.0)
    watch.nmt.service(10.125)                             # exactly 125 ms: not yet lost
    assert watch.lost == []
    watch.nmt.service(10.126)
    watch.nmt.service(10.5)
    assert watch.lost == [HEARTBEAT_LOST]                 # once
    watch.nmt.on_heartbeat(MASTER_HEARTBEAT, b'\x05', 10.6)
    assert watch.heard == [HEARTBEAT_LOST]


def test_heartbeat_consumer_fails_counting_a_wrong_length(watch):
    watch.write(0x1016, 1, 'I', MASTER << 16 | 100)
    watch.nmt.on_heartbeat(MASTER_HEARTBEAT, b'\x05\x00', 10.0)
    watch.nmt.service(20.0)
    assert watch.rejected == {'wrong length': 1} and watch.lost == []   # not armed


def test_heartbeat_consumer_succeeds_discounting_unobserved_time(watch):
    watch.write(0x1016, 1, 'I', MASTER << 16 | 100)
    watch.nmt.on_heartbeat(MASTER_HEARTBEAT, b'\x05', 10.0)
    watch.nmt.skip_unobserved(1.0, 11.05)    # stalled: heard as if at 11.0
    watch.nmt.service(11.09)                 # 90 ms since 11.0
    assert watch.lost == []
    watch.nmt.service(11.11)                 # 110 ms
    assert watch.lost == [HEARTBEAT_LOST]


def test_node_guarding_succeeds_answering_with_state_and_toggle(watch, bus):
    for now in (1.0, 1.1):
        watch.nmt.on_guard_request(0, now)                # canopen's master sends DLC 0
    watch.nmt.on_guard_request(1, 1.2)
    # PRE-OPERATIONAL 0x7F, the toggle bit 7 starting at 0 and alternating.
    assert bus.sent() == [(HEARTBEAT, b'\x7f'), (HEARTBEAT, b'\xff'), (HEARTBEAT, b'\x7f')]


def test_node_guarding_fails_counting_a_wrong_length(watch, bus):
    watch.nmt.on_guard_request(8, 1.0)
    assert bus.sent() == [] and watch.rejected == {'wrong length': 1}


def test_node_guarding_fails_silently_while_producing_a_heartbeat(watch, bus):
    watch.write(0x100C, 0, 'H', 50)
    watch.write(0x100D, 0, 'B', 3)
    watch.objects.store(0x1017, 0, struct.pack('<H', 100))
    try:
        watch.nmt.configure()
        watch.nmt.on_guard_request(0, 1.0)
        watch.nmt.service(10.0)
        assert [frame for frame in bus.sent() if frame != (HEARTBEAT, b'\x7f')] == []
        assert watch.lost == []                           # and no life guarding either
    finally:
        watch.nmt.stop_heartbeat()
        watch.nmt.join_threads()


def test_life_guarding_succeeds_armed_by_the_first_request(watch):
    watch.write(0x100C, 0, 'H', 125)                      # life time 125 ms × 2 = 250 ms
    watch.write(0x100D, 0, 'B', 2)
    watch.nmt.service(100.0)
    assert watch.lost == []                               # no request yet: not armed
    watch.nmt.on_guard_request(0, 5.0)
    watch.nmt.service(5.25)                               # exactly the life time: alive
    assert watch.lost == []
    watch.nmt.service(5.251)
    assert watch.lost == [HEARTBEAT_LOST]
    watch.nmt.on_guard_request(0, 5.2)
    assert watch.heard == [HEARTBEAT_LOST]


def test_master_heard_succeeds_once_neither_watch_misses_it(watch):
    watch.write(0x1016, 1, 'I', MASTER << 16 | 100)
    watch.write(0x100C, 0, 'H', 50)
    watch.write(0x100D, 0, 'B', 3)
    watch.nmt.on_heartbeat(MASTER_HEARTBEAT, b'\x05', 5.0)
    watch.nmt.on_guard_request(0, 5.0)
    watch.nmt.service(6.0)
    assert watch.lost == [HEARTBEAT_LOST, HEARTBEAT_LOST]   # both watches
    watch.nmt.on_heartbeat(MASTER_HEARTBEAT, b'\x05', 6.1)
    assert watch.heard == []                              # life guarding still misses it
    watch.nmt.on_guard_request(0, 6.2)
    assert watch.heard == [HEARTBEAT_LOST]


def test_change_state_succeeds_with_the_state_in_the_guarding_answer(watch, bus):
    watch.nmt.change_state(0x01)                          # NMT start
    watch.nmt.on_guard_request(0, 1.0)
    watch.nmt.change_state(0x02)                          # NMT stop
    watch.nmt.on_guard_request(0, 1.1)
    # OPERATIONAL 0x05 with toggle 0, then STOPPED 0x04 with toggle 1.
    assert bus.sent() == [(HEARTBEAT, b'\x05'), (HEARTBEAT, b'\x84')]
    assert watch.objects.nmt_state == 'STOPPED'


def test_restart_guarding_succeeds_restarting_the_toggle(watch, bus):
    watch.nmt.on_guard_request(0, 1.0)
    watch.nmt.restart_guarding()                          # reset communication
    watch.nmt.on_guard_request(0, 1.1)
    assert bus.sent() == [(HEARTBEAT, b'\x7f'), (HEARTBEAT, b'\x7f')]
